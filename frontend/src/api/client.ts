// The typed API client: openapi-fetch over the types that `make client` generates from the
// backend's OpenAPI schema (schema.d.ts; a test fails when it is stale).
import createClient, { type Middleware } from "openapi-fetch";
import type { components, paths } from "./schema";

export type Schemas = components["schemas"];
export type Patient = Schemas["PatientPublic"];
export type Session = Schemas["SessionPublic"];
export type Trial = Schemas["ExoskeletonTrialPublic"] | Schemas["EndEffectorTrialPublic"];
export type Device = Schemas["DevicePublic"];
export type Measure = Schemas["MeasurePublic"];
export type ProtocolOption = Schemas["ProtocolOption"];
export type ParamField = Schemas["ParamField"];
export type Assessment = Schemas["AssessmentPublic"];
export type SessionChange = Schemas["SessionChangePublic"];
/** A virtual patient's id (the cohort's, as the API declares them). */
export type CohortId = Schemas["ProfileOption"]["id"];

const TOKEN_KEY = "reachassist.token";

// The token lives in sessionStorage (gone when the tab closes), never in a URL.
export const tokenStore = {
  get: (): string | null => sessionStorage.getItem(TOKEN_KEY),
  set: (t: string) => sessionStorage.setItem(TOKEN_KEY, t),
  clear: () => sessionStorage.removeItem(TOKEN_KEY),
};

type ExpiredListener = () => void;
let onExpired: ExpiredListener = () => {};
export function setExpiredListener(fn: ExpiredListener) {
  onExpired = fn;
}

const auth: Middleware = {
  onRequest({ request }) {
    const t = tokenStore.get();
    if (t) request.headers.set("Authorization", `Bearer ${t}`);
    return request;
  },
  onResponse({ response, request }) {
    // a 401 to a token that is no longer the one held (replaced by a password change while
    // the request was under way) says nothing about the current one
    const sent = request.headers.get("Authorization");
    const current = tokenStore.get();
    if (response.status === 401 && !request.url.endsWith("/auth/token") && (!current || sent === `Bearer ${current}`)) {
      tokenStore.clear();
      onExpired();
    }
    return response;
  },
};

// every body the pages read is JSON (files are fetched by `download`): the types say so
export const api = createClient<paths, "application/json">({ baseUrl: "" });
api.use(auth);

/** A readable sentence from an API error body ({"detail": "..."} or pydantic's list). */
export function errorMessage(body: unknown, fallback = "The request failed"): string {
  const detail = (body as { detail?: unknown } | undefined)?.detail;
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    return detail
      .map((d: { loc?: unknown[]; msg?: string }) => {
        const loc = (d.loc ?? []).filter((x) => x !== "body").join(".");
        return loc ? `${loc}: ${d.msg}` : String(d.msg);
      })
      .join("; ");
  }
  return fallback;
}

/** An authenticated download (exports need the token, which never goes into a URL). */
export async function download(path: string, filename: string): Promise<void> {
  const t = tokenStore.get();
  const r = await fetch(path, { headers: t ? { Authorization: `Bearer ${t}` } : {} });
  if (r.status === 401) {
    tokenStore.clear();
    onExpired();
    return;
  }
  if (!r.ok) throw new Error(errorMessage(await r.json().catch(() => undefined), r.statusText));
  // the server's name for the file (Content-Disposition), else the one given
  const named = /filename="([^"]+)"/.exec(r.headers.get("Content-Disposition") ?? "");
  const url = URL.createObjectURL(await r.blob());
  const a = document.createElement("a");
  a.href = url;
  a.download = named ? named[1] : filename;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}
