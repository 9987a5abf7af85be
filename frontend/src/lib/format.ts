// Numbers with units, states in words.
export function num(x: number | null | undefined, digits = 2, unit = ""): string {
  if (x == null || !Number.isFinite(x)) return "—";
  const s = x.toFixed(digits);
  return unit ? `${s} ${unit}` : s;
}

export const STATE_WORDS: Record<string, string> = {
  Q0: "Rest",
  Q1: "Reaching to the bottle (partial shoulder adduction)",
  Q2: "Carrying the bottle (full shoulder abduction)",
  Q3: "Returning (full shoulder adduction)",
  Q4: "Bringing the bottle to the mouth (elbow flexion)",
  Q5: "Back to the table (elbow extension)",
  Q6: "End of therapy",
};

export function stateInWords(state: string, name?: string | null): string {
  return STATE_WORDS[state] ?? name ?? state;
}

export const STATUS_WORDS: Record<string, string> = {
  configured: "Ready to start",
  running: "Running",
  paused: "Paused",
  completed: "Completed",
  stopped: "Stopped",
  e_stopped: "Emergency-stopped",
  failed: "Failed",
  interrupted: "Interrupted",
};

/** a patient's severity as the dashboard says it (derived: services/glance.py) */
export const SEVERITY_WORDS: Record<string, string> = { severe: "Severe", moderate: "Moderate", mild: "Mild" };

export const TERMINAL = new Set(["completed", "stopped", "e_stopped", "failed", "interrupted"]);

/** The clinic's time zone (the service's CLINIC_TIME_ZONE, as its reports print times):
 * every time shown is in it, whatever the zone of the computer showing it. */
let clinicZone: string | undefined;
/** Its short name's formatter ("CET"), when this computer is in another zone (else none). */
let zoneLabel: Intl.DateTimeFormat | null = null;

/** Set the clinic's time zone (an IANA name); one the browser does not know is ignored. The
 * page calls it at each render: the formatters are made only when the zone changes. */
export function setClinicTimeZone(zone: string | null | undefined): void {
  if (!zone || zone === clinicZone) return;
  try {
    zoneLabel = new Intl.DateTimeFormat(undefined, { timeZone: zone, timeZoneName: "short" });
    clinicZone = zone;
    if (zone === Intl.DateTimeFormat().resolvedOptions().timeZone) zoneLabel = null;
  } catch {
    clinicZone = undefined;
    zoneLabel = null;
  }
}

/** Today's date in the clinic (YYYY-MM-DD; toISOString's is Greenwich's). */
export function clinicToday(): string {
  // en-CA writes a date as YYYY-MM-DD
  return new Intl.DateTimeFormat("en-CA", {
    timeZone: clinicZone,
    year: "numeric",
    month: "2-digit",
    day: "2-digit",
  }).format(new Date());
}

/** The zone times are shown in (the clinic's, else this computer's). */
export const timeZone = (): string | undefined => clinicZone;

/** The clinic's zone's short name ("CET"), shown beside a time when this computer is elsewhere. */
function zoneName(d: Date): string {
  const part = zoneLabel?.formatToParts(d).find((p) => p.type === "timeZoneName");
  return part ? ` ${part.value}` : "";
}

export function dateTime(iso: string | null | undefined): string {
  if (!iso) return "—";
  const d = new Date(iso);
  // a date and a time to the minute, as people write them ("17 Dec 2026, 22:59"), the clinic's
  if (Number.isNaN(d.getTime())) return iso;
  return d.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short", timeZone: clinicZone }) + zoneName(d);
}

/** A range bound as people read it: 4 significant digits (pi -> 3.142). */
export const bound = (x: number): string => String(Number(x.toPrecision(4)));

export const TASK_WORDS: Record<string, string> = {
  pick_and_place: "Pick and place (shoulder)",
  table_to_mouth: "Table to mouth (elbow)",
  circle_tracking: "Circle tracking (end effector)",
};

type SessionNames = {
  id: number;
  task: string;
  patient_display_name: string;
  patient_mrn: string;
  sim_profile?: string | null;
  patient_sim_profile?: string | null;
};

/** Whose session it is, first: the patient's name and MRN, then the task. */
export function sessionTitle(s: SessionNames): string {
  return `${s.patient_display_name} (MRN ${s.patient_mrn}) — ${TASK_WORDS[s.task] ?? s.task}`;
}

/** The simulated profile as a detail, and whether it is the patient's own. */
export function profileDetail(s: SessionNames): string {
  if (!s.sim_profile) return "no simulated profile";
  if (s.patient_sim_profile && s.patient_sim_profile !== s.sim_profile) {
    return `simulated profile ${s.sim_profile} (not the patient's own, ${s.patient_sim_profile})`;
  }
  return `simulated profile ${s.sim_profile}`;
}

/** A date as a date (no invented time of day): "2 Nov 2026". */
export function day(iso: string | null | undefined): string {
  if (!iso) return "—";
  // a calendar date (2026-11-02) is that day anywhere; an instant is the clinic's day of it
  const dateOnly = iso.length === 10;
  const d = new Date(dateOnly ? `${iso}T12:00:00Z` : iso);
  return Number.isNaN(d.getTime())
    ? iso
    : d.toLocaleDateString(undefined, {
        day: "numeric",
        month: "short",
        year: "numeric",
        timeZone: dateOnly ? "UTC" : clinicZone,
      });
}

/** A virtual patient's ARAT-adapted rating (0-3) in words. */
const RATING_WORDS: Record<number, string> = {
  0: "cannot do the task",
  1: "does the task partly",
  2: "does the task, slowly or poorly",
  3: "does the task normally",
};

/** A virtual patient as a choice reads: "P12 — right hemiplegia after a stroke; cannot do the task". */
export function profileWords(p: { id: string; description: string; clinical_rating?: number | null }): string {
  const rating =
    p.clinical_rating != null ? `; ${RATING_WORDS[p.clinical_rating] ?? `level ${p.clinical_rating}`}` : "";
  return `${p.description}${rating}`;
}

/** What a session's trials count, as the progress by date gives it. */
export interface TrialCounts {
  trials_done: number;
  trials_completed: number;
  trials_cut_short: number;
}

/** A session's trials as a therapist reads them: how many finished and completed, of how many
 * planned; while it runs, so far; a trial a stop cut short, said so (not "0 of 1"). */
export function trialsInWords(p: TrialCounts | undefined, planned: number, active: boolean): string {
  const done = p?.trials_done ?? 0;
  const completed = p?.trials_completed ?? 0;
  const cut = p?.trials_cut_short ? `, ${p.trials_cut_short} cut short by the stop` : "";
  if (active)
    return done
      ? `${done} of ${planned} finished so far, ${completed} completed`
      : `none finished yet, ${planned} planned`;
  if (!done) return `none finished${cut} (${planned} planned)`;
  return `${completed} of ${done} completed${cut}${done < planned ? ` (${planned} planned)` : ""}`;
}
