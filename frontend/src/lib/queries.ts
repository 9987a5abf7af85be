// The dashboard's server state, through one query library (TanStack Query): each resource is
// fetched once, cached, shared by the pages that show it and refetched after a change.
import { keepPreviousData, QueryClient, useQuery } from "@tanstack/react-query";
import {
  type Assessment,
  api,
  type Device,
  errorMessage,
  type Patient,
  type ProtocolOption,
  type Schemas,
  type Session,
  type SessionChange,
  type Trial,
} from "../api/client";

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
  devices: ["devices"] as const,
  therapists: ["therapists"] as const,
  sessions: (patientId: number | null) => ["sessions", patientId] as const,
  session: (id: number) => ["session", id] as const,
  trials: (sessionId: number) => ["session", sessionId, "trials"] as const,
  viewer: (sessionId: number) => ["session", sessionId, "viewer"] as const,
  changes: (sessionId: number) => ["session", sessionId, "changes"] as const,
  signals: (trialId: number) => ["trial", trialId, "signals"] as const,
  assessments: (patientId: number) => ["patient", patientId, "assessments"] as const,
};

const isId = (id: number) => Number.isInteger(id) && id > 0;

/** The devices of the registry (GET /devices): fixed while the server runs. */
/** The service's facts for the dashboard: where its viewer is, the clinic's time zone. */
export const healthQuery = {
  queryKey: ["health"] as const,
  queryFn: () => data(api.GET("/api/v1/health"), "The service's status"),
  staleTime: Number.POSITIVE_INFINITY,
};

export function useHealth() {
  return useQuery<Schemas["HealthPublic"], ApiError>(healthQuery);
}

export const devicesQuery = {
  queryKey: keys.devices,
  queryFn: () => data(api.GET("/api/v1/devices"), "The devices"),
  staleTime: Number.POSITIVE_INFINITY,
};

export function useDevices() {
  return useQuery<Device[], ApiError>(devicesQuery);
}

/** A device's registry entry (its measures, signals and words), once the session names it. */
export function useDevice(kind: string | undefined): Device | null {
  return useDevices().data?.find((d) => d.id === kind) ?? null;
}

/** Who a patient may be assigned to (an admin: every active therapist; a therapist: themself). */
export function useTherapists() {
  return useQuery<Schemas["UserPublic"][], ApiError>({
    queryKey: keys.therapists,
    queryFn: () => data(api.GET("/api/v1/auth/therapists"), "The therapists"),
  });
}

/** The sessions of one patient (or of all one's patients), newest first. */
export function useSessions(patientId: number | null) {
  return useQuery<Session[], ApiError>({
    queryKey: keys.sessions(patientId),
    queryFn: () =>
      data(api.GET("/api/v1/sessions", { params: { query: { patient_id: patientId ?? undefined } } }), "The sessions"),
    enabled: patientId === null || isId(patientId),
  });
}

export function useSession(id: number) {
  return useQuery<Session, ApiError>({
    queryKey: keys.session(id),
    queryFn: () =>
      data(api.GET("/api/v1/sessions/{session_id}", { params: { path: { session_id: id } } }), "The session"),
    enabled: isId(id),
  });
}

/** How the session's Rerun view is reached: live, its recording, or why neither. */
export function useSessionViewer(id: number) {
  return useQuery<Schemas["ViewerInfo"], ApiError>({
    queryKey: keys.viewer(id),
    queryFn: () =>
      data(api.GET("/api/v1/sessions/{session_id}/viewer", { params: { path: { session_id: id } } }), "The live view"),
    enabled: isId(id),
  });
}

export function useSessionTrials(id: number) {
  return useQuery<Trial[], ApiError>({
    queryKey: keys.trials(id),
    queryFn: () =>
      data(api.GET("/api/v1/sessions/{session_id}/trials", { params: { path: { session_id: id } } }), "The trials"),
    enabled: isId(id),
  });
}

/** The settings the therapist changed during the session; read again every second while one
 * waits for the trial under way to end. */
export function useSessionChanges(id: number) {
  return useQuery<SessionChange[], ApiError>({
    queryKey: keys.changes(id),
    queryFn: () =>
      data(
        api.GET("/api/v1/sessions/{session_id}/changes", { params: { path: { session_id: id } } }),
        "The changes of the session",
      ),
    enabled: isId(id),
    refetchInterval: (q) => (q.state.data?.some((c) => c.status === "asked") ? 1000 : false),
  });
}

export type TrialSignals = Schemas["TrialSignalsPublic"];

/** A trial's signals for its plots: every 10th sample (100 Hz of the 1 kHz loop). */
export function useTrialSignals(trialId: number) {
  return useQuery<TrialSignals, ApiError>({
    queryKey: keys.signals(trialId),
    queryFn: () =>
      data(
        api.GET("/api/v1/trials/{trial_id}/signals", {
          params: { path: { trial_id: trialId }, query: { format: "json", every: 10 } },
        }),
        "The signals",
      ),
    staleTime: Number.POSITIVE_INFINITY, // a finished trial's signals never change
  });
}

export function useAssessments(patientId: number) {
  return useQuery<Assessment[], ApiError>({
    queryKey: keys.assessments(patientId),
    queryFn: () =>
      data(
        api.GET("/api/v1/patients/{patient_id}/assessments", { params: { path: { patient_id: patientId } } }),
        "The assessments",
      ),
    enabled: isId(patientId),
  });
}

export type PatientPage = Schemas["PatientList"];
export type PatientProgress = Schemas["PatientProgressPublic"];

/** A page of the patients list, each with its glance; the last page stays shown while the next
 * loads (no flicker while typing a search). */
export function usePatients(q: string, offset: number, limit: number) {
  return useQuery<PatientPage, ApiError>({
    queryKey: keys.patients(q, offset, limit),
    queryFn: () =>
      data(api.GET("/api/v1/patients", { params: { query: { q: q || undefined, limit, offset } } }), "The patients"),
    placeholderData: keepPreviousData,
  });
}

/** The patient's progress by session date. */
export function usePatientProgress(id: number) {
  return useQuery<PatientProgress, ApiError>({
    queryKey: keys.progress(id),
    queryFn: () =>
      data(api.GET("/api/v1/patients/{patient_id}/progress", { params: { path: { patient_id: id } } }), "The progress"),
  });
}

/** The tasks, their devices, controllers, parameters and virtual patients (GET /protocols). */
export function useProtocols() {
  return useQuery<ProtocolOption[], ApiError>({
    queryKey: keys.protocols,
    queryFn: () => data(api.GET("/api/v1/protocols"), "The session options"),
    staleTime: Infinity, // declared by the server's registry: fixed while it runs
  });
}

/** A controller as a therapist reads it: (its short name, its full label), from the registry. */
export function useControllerWords(): (task: string, controller: string) => { short: string; label: string } {
  const options = useProtocols().data;
  return (task, controller) => {
    const label = options?.find((o) => o.task === task)?.controllers.find((c) => c.name === controller)?.label;
    return label ? { short: label.replace(/ \(.*\)$/, ""), label } : { short: controller, label: controller };
  };
}

export function usePatient(id: number) {
  return useQuery<Patient, ApiError>({
    queryKey: keys.patient(id),
    queryFn: () =>
      data(api.GET("/api/v1/patients/{patient_id}", { params: { path: { patient_id: id } } }), "The patient"),
    enabled: Number.isInteger(id) && id > 0,
  });
}

export type SessionSummary = Schemas["SessionSummaryPublic"];

/** The session summed up in words (the PDF report's summary). */
export function useSessionSummary(sessionId: number, enabled = true) {
  return useQuery<SessionSummary, ApiError>({
    queryKey: keys.summary(sessionId),
    queryFn: () =>
      data(
        api.GET("/api/v1/sessions/{session_id}/summary", { params: { path: { session_id: sessionId } } }),
        "The summary",
      ),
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
