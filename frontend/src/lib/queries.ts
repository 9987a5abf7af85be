// The dashboard's server state, through one query library (TanStack Query): each resource is
// fetched once, cached, shared by the pages that show it and refetched after a change.
import { keepPreviousData, QueryClient, useQuery } from "@tanstack/react-query";
import { api, errorMessage, type Patient, type ProtocolOption, type Schemas } from "../api/client";

export const queryClient = new QueryClient({
  defaultOptions: {
    // fetched again whenever a page shows it (a patient's record changes during a session);
    // a clinic's network is local: one retry is enough, then the error is shown
    queries: { retry: 1, staleTime: 0, refetchOnWindowFocus: false },
  },
});

/** The error of a failed API call, as the query's error (its sentence shown to the user). */
export class ApiError extends Error {}

async function data<T>(call: Promise<{ data?: T; error?: unknown }>, what: string): Promise<T> {
  const r = await call;
  if (r.data === undefined) throw new ApiError(errorMessage(r.error, `${what} could not be loaded`));
  return r.data;
}

export const keys = {
  protocols: ["protocols"] as const,
  patient: (id: number) => ["patient", id] as const,
  summary: (sessionId: number) => ["session", sessionId, "summary"] as const,
  patients: (q: string, offset: number, limit: number) => ["patients", q, offset, limit] as const,
  progress: (id: number) => ["patient", id, "progress"] as const,
  users: ["users"] as const,
};

export type PatientPage = Schemas["PatientList"];
export type PatientProgress = Schemas["PatientProgressPublic"];

/** A page of the patients list, each with its glance; the last page stays shown while the next
 * loads (no flicker while typing a search). */
export function usePatients(q: string, offset: number, limit: number) {
  return useQuery<PatientPage, ApiError>({
    queryKey: keys.patients(q, offset, limit),
    queryFn: () => data(api.GET("/api/v1/patients", { params: { query: { q: q || undefined, limit, offset } } }), "The patients"),
    placeholderData: keepPreviousData,
  });
}

/** The patient's progress by session date. */
export function usePatientProgress(id: number) {
  return useQuery<PatientProgress, ApiError>({
    queryKey: keys.progress(id),
    queryFn: () => data(api.GET("/api/v1/patients/{patient_id}/progress", { params: { path: { patient_id: id } } }), "The progress"),
  });
}

/** The tasks, their devices, controllers, parameters and virtual patients (GET /protocols). */
export function useProtocols() {
  return useQuery<ProtocolOption[], ApiError>({
    queryKey: keys.protocols,
    queryFn: () => data(api.GET("/api/v1/protocols"), "The session options"),
    staleTime: Infinity,  // declared by the server's registry: fixed while it runs
  });
}

export function usePatient(id: number) {
  return useQuery<Patient, ApiError>({
    queryKey: keys.patient(id),
    queryFn: () => data(api.GET("/api/v1/patients/{patient_id}", { params: { path: { patient_id: id } } }), "The patient"),
    enabled: Number.isInteger(id) && id > 0,
  });
}

export type SessionSummary = Schemas["SessionSummaryPublic"];

/** The session summed up in words (the PDF report's summary). */
export function useSessionSummary(sessionId: number, enabled = true) {
  return useQuery<SessionSummary, ApiError>({
    queryKey: keys.summary(sessionId),
    queryFn: () => data(api.GET("/api/v1/sessions/{session_id}/summary", { params: { path: { session_id: sessionId } } }), "The summary"),
    enabled,
  });
}

export type Profile = ProtocolOption["profiles"][number];

/** Every virtual patient any task offers, once each, in the order offered. */
export function allProfiles(options: ProtocolOption[]): Profile[] {
  const seen = new Map<string, Profile>();
  for (const o of options) for (const p of o.profiles) if (!seen.has(p.id)) seen.set(p.id, p);
  return [...seen.values()];
}
