// What the therapist reads during a live session: state in words, trial (or lap) i of N, time in
// state, assistance and its torque or force, and the last result in the device's own measures
// (its headline, FA or a lap's distance from the path, and what went into it).
import type { Device } from "../api/client";
import { num, STATUS_WORDS, stateInWords, TERMINAL } from "../lib/format";
import { formatted, measure, noun } from "../lib/measures";

export type LiveMessage = {
  session_id?: number;
  status: string;
  state: string;
  state_name?: string | null;
  time_in_state_s: number;
  t_s?: number;
  trial: number;
  trials: number;
  assist: boolean;
  assistance?: "off" | "on" | "resisting" | null;
  latest_torque_nm: number;
  latest_force_n?: number | null;
  tau_aan_nm?: number | null;
  /** while a phase waits for its assistance onset (seed 1: its time limit), the seconds left */
  assist_starts_in_s?: number | null;
  last_fa?: number | null;
  last_trial?: Record<string, number | boolean | string | null> | null;
  reason?: string | null;
  live?: boolean;
  /** a finished session's last message: the trial it ended in was cut short (not scored) */
  cut_short?: boolean;
  /** trials finished (scored) so far */
  trials_done?: number;
  /** the last finished trial, whose result `last_trial` is */
  last_trial_index?: number | null;
  /** the loop has ended so (completed, stopped...) and its end is being stored: `status` is
   * still the stored one (running or paused) until it is */
  ending?: string | null;
};

// What the device gives now, as the device does: Off while paused or ended or with no assistance
// engaged; else the size of the torque (N·m) or force (N), "Resisting" when the torque opposes
// the movement (a negative tau_AAN, k > 1). Older messages without `assistance` are read the same.
export function assistanceText(msg: LiveMessage): string {
  const endEffector = msg.latest_force_n != null; // a force field reports newtons, joints N·m
  const mode =
    msg.assistance ??
    (msg.status !== "running" || !msg.assist
      ? "off"
      : !endEffector && msg.tau_aan_nm != null && msg.tau_aan_nm < 0
        ? "resisting"
        : "on");
  if (mode === "off" || msg.status !== "running") return "Off";
  const size = endEffector
    ? num(Math.abs(msg.latest_force_n ?? NaN), 1, "N")
    : num(Math.abs(msg.latest_torque_nm), 2, "N·m");
  return `${mode === "resisting" ? "Resisting" : "On"}, ${size}`;
}

/** The last result's measures a therapist reads: the device's clinical ones, headline first. */
function lastResult(spec: Device, last: Record<string, unknown>): { head: string; rest: string } {
  const head = measure(spec, spec.summary_measure);
  const skip = new Set(["index", "kind", "completed", head?.name]);
  // two measures of one label (a torque and its share of the maximum) are said once:
  // "assistance given 0.47 N·m (13.3 % of max)"
  const said = new Map<string, string[]>();
  for (const m of spec.measures) {
    if (m.level !== "clinical" || skip.has(m.name) || last[m.name] == null) continue;
    const text = `${formatted(last[m.name], m)}${m.unit ? ` ${m.unit}` : ""}`;
    said.set(m.label.toLowerCase(), [...(said.get(m.label.toLowerCase()) ?? []), text]);
  }
  const rest = [...said].map(([label, [first, ...more]]) =>
    more.length ? `${label} ${first} (${more.join(", ")})` : `${label} ${first}`,
  );
  const hv = head ? last[head.name] : null;
  const scale = head && /^\d+-(\d+)$/.exec(head.unit);
  const headText =
    head == null || hv == null
      ? "—"
      : scale
        ? `${formatted(hv, head)} / ${scale[1]}`
        : `${formatted(hv, head)}${head.unit ? ` ${head.unit}` : ""}`;
  return { head: headText, rest: rest.join(", ") };
}

export function StatusPanel({ msg, spec }: { msg: LiveMessage | null; spec: Device | null }) {
  if (!msg)
    return (
      <section className="status-panel" aria-live="polite">
        <p className="muted">Waiting for the session's status…</p>
      </section>
    );
  const lt = msg.last_trial ?? null;
  const word = noun(spec);
  const trialText = msg.trials ? `${word} ${Math.max(1, msg.trial || 1)} of ${msg.trials}` : "—";
  const lastIndex = msg.last_trial_index ?? (typeof lt?.index === "number" ? lt.index : null);
  const head = spec ? measure(spec, spec.summary_measure) : null;
  const last = spec && lt ? lastResult(spec, lt) : null;
  // a device whose task runs an automaton records its state (the exoskeleton's Q0-Q6); a lap of
  // the circle has none to show
  // (once the session has ended it is in no state: none is shown)
  const states = (spec ? spec.signals.some((sig) => sig.name === "state") : true) && !TERMINAL.has(msg.status);
  return (
    <section className="status-panel" aria-live="polite" aria-label="Session status">
      <dl>
        <div>
          <dt>Status</dt>
          <dd data-testid="status">{STATUS_WORDS[msg.status] ?? msg.status}</dd>
        </div>
        {msg.reason ? (
          <div className="warn">
            <dt>Reason</dt>
            <dd data-testid="reason">{msg.reason}</dd>
          </div>
        ) : null}
        {states ? (
          <div>
            <dt>State</dt>
            {/* the words a therapist reads; the automaton's code (Q0-Q6) is research detail */}
            <dd data-testid="state" data-state={msg.state} title={`state ${msg.state} of the task's automaton`}>
              {stateInWords(msg.state, msg.state_name)}
            </dd>
          </div>
        ) : null}
        <div>
          <dt>{word}</dt>
          <dd data-testid="trial">
            {trialText}
            {msg.cut_short ? (
              <span className="warn-text" data-testid="cut-short">
                {" "}
                — cut short by the stop, not scored
              </span>
            ) : null}
          </dd>
        </div>
        {states ? (
          <div>
            <dt>Time in state</dt>
            <dd>{num(msg.time_in_state_s, 1, "s")}</dd>
          </div>
        ) : null}
        <div>
          <dt>Assistance</dt>
          <dd data-testid="assist">
            {assistanceText(msg)}
            {msg.assist_starts_in_s != null && msg.status === "running" ? (
              // a timer: read when asked, not announced at every tick
              <span role="timer" className="countdown" data-testid="assist-countdown">
                {" "}
                — starts in {Math.ceil(msg.assist_starts_in_s)} s unless the movement is done first
              </span>
            ) : null}
          </dd>
        </div>
        {msg.tau_aan_nm != null && !TERMINAL.has(msg.status) ? (
          <div>
            <dt>Assistance set for this trial</dt>
            <dd>{num(msg.tau_aan_nm, 2, "N·m")}</dd>
          </div>
        ) : null}
        <div>
          <dt>
            Last finished {word.toLowerCase()}
            {lastIndex != null ? ` (${word.charAt(0)}${lastIndex})` : ""}: {head ? head.label.toLowerCase() : "result"}
          </dt>
          <dd data-testid="last-fa">{last ? last.head : "—"}</dd>
        </div>
        {last?.rest ? (
          <div>
            <dt>Its measures</dt>
            <dd data-testid="fa-inputs">{last.rest}</dd>
          </div>
        ) : null}
      </dl>
    </section>
  );
}
