// What the therapist reads during a live session: state in words, trial i of N, time in state,
// assistance and its torque, the last FA and its inputs.
import { num, stateInWords, STATUS_WORDS } from "../lib/format";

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
  last_fa?: number | null;
  last_trial?: Record<string, number | boolean | string | null> | null;
  reason?: string | null;
  live?: boolean;
};

// What the device gives now, as the device does: Off while paused or ended or with no assistance
// engaged; else the size of the torque (N·m) or force (N), "Resisting" when the torque opposes
// the movement (a negative tau_AAN, k > 1). Older messages without `assistance` are read the same.
export function assistanceText(msg: LiveMessage, endEffector: boolean): string {
  const mode = msg.assistance ?? (
    msg.status !== "running" || !msg.assist ? "off"
      : !endEffector && msg.tau_aan_nm != null && msg.tau_aan_nm < 0 ? "resisting" : "on"
  );
  if (mode === "off" || msg.status !== "running") return "Off";
  const size = endEffector ? num(Math.abs(msg.latest_force_n ?? NaN), 1, "N") : num(Math.abs(msg.latest_torque_nm), 2, "N·m");
  return `${mode === "resisting" ? "Resisting" : "On"}, ${size}`;
}

export function StatusPanel({ msg, device }: { msg: LiveMessage | null; device: string }) {
  if (!msg) return <section className="status-panel" aria-live="polite"><p className="muted">Waiting for the session's status…</p></section>;
  const ee = device === "end_effector";
  const lt = msg.last_trial ?? null;
  const trialText = msg.trials ? `Trial ${Math.max(1, msg.trial || 1)} of ${msg.trials}` : "—";
  return (
    <section className="status-panel" aria-live="polite" aria-label="Session status">
      <dl>
        <div><dt>Status</dt><dd data-testid="status">{STATUS_WORDS[msg.status] ?? msg.status}</dd></div>
        {msg.reason ? <div className="warn"><dt>Reason</dt><dd data-testid="reason">{msg.reason}</dd></div> : null}
        <div><dt>State</dt><dd data-testid="state">{msg.state} — {stateInWords(msg.state, msg.state_name)}</dd></div>
        <div><dt>Trial</dt><dd data-testid="trial">{trialText}</dd></div>
        <div><dt>Time in state</dt><dd>{num(msg.time_in_state_s, 1, "s")}</dd></div>
        <div>
          <dt>Assistance</dt>
          <dd data-testid="assist">{assistanceText(msg, ee)}</dd>
        </div>
        {!ee ? <div><dt>Assistance level tau_AAN</dt><dd>{num(msg.tau_aan_nm, 2, "N·m")}</dd></div> : null}
        <div><dt>Last FA</dt><dd data-testid="last-fa">{num(msg.last_fa, 2)}{msg.last_fa != null ? " / 4" : ""}</dd></div>
        {lt ? (
          <div>
            <dt>Its inputs</dt>
            <dd data-testid="fa-inputs">
              time {num(lt.completion_time_s as number, 1, "s")}, q_rms {num(lt.q_rms as number, 3)}, theta_t {num(lt.theta_t as number, 2)}, theta_p {num(lt.theta_p as number, 2)}
            </dd>
          </div>
        ) : null}
      </dl>
    </section>
  );
}
