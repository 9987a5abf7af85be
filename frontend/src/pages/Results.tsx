import { useEffect, useMemo, useState } from "react";
import { Link, useParams } from "react-router-dom";
import { api, download, errorMessage, type Session, type Trial } from "../api/client";
import { Chart, type Series } from "../components/Chart";
import { dateTime, num, STATUS_WORDS } from "../lib/format";

type Signals = { columns: Record<string, number[]>; units: Record<string, string> };

function TrialSignals({ trial, device }: { trial: Trial; device: string }) {
  const [sig, setSig] = useState<Signals | null>(null);
  const [error, setError] = useState<string | null>(null);
  useEffect(() => {
    setSig(null);
    api.GET("/api/v1/trials/{trial_id}/signals", { params: { path: { trial_id: trial.id }, query: { format: "json", every: 10 } } }).then(({ data, error }) => {
      if (data) setSig(data as unknown as Signals);
      else setError(errorMessage(error, "The signals could not be loaded"));
    });
  }, [trial.id]);
  if (error) return <p className="error" role="alert">{error}</p>;
  if (!sig) return <p role="status" className="muted">Loading trial {trial.index}'s signals…</p>;
  const c = sig.columns;
  const t = c.t ?? [];
  if (device === "end_effector") {
    return (
      <div className="charts">
        <Chart testId="trial-distance-chart" title={`Lap ${trial.index}: distance from the circle`} x={t} xLabel="time (s)" yLabel="d (mm)"
          series={[{ label: "d", values: (c.d ?? []).map((v) => v * 1000), color: "#1565c0", unit: "mm" }]} />
        <Chart testId="trial-force-chart" title={`Lap ${trial.index}: assistance forces`} x={t} xLabel="time (s)" yLabel="force (N)"
          series={[{ label: "normal", values: c.f_an ?? [], color: "#c62828", unit: "N" }, { label: "tangential", values: c.f_at ?? [], color: "#2e7d32", unit: "N" }]} />
      </div>
    );
  }
  const deg = (xs: number[] | undefined) => (xs ?? []).map((v) => (v * 180) / Math.PI);
  const torque: Series[] = [
    { label: "reference", values: c.tau_ref ?? [], color: "#6a1b9a", unit: "N·m", dash: true },
    { label: "applied", values: c.tau_applied ?? [], color: "#c62828", unit: "N·m" },
    { label: "patient", values: c.tau_patient ?? [], color: "#2e7d32", unit: "N·m" },
  ];
  return (
    <div className="charts">
      <Chart testId="trial-angle-chart" title={`Trial ${trial.index}: joint angle and state`} x={t} xLabel="time (s)" yLabel="angle (°)" y2Label="state Q"
        series={[{ label: "angle", values: deg(c.q), color: "#1565c0", unit: "°" }, { label: "state", values: c.state ?? [], color: "#999", axis: 1, dash: true }]} />
      <Chart testId="trial-torque-chart" title={`Trial ${trial.index}: torques`} x={t} xLabel="time (s)" yLabel="torque (N·m)" series={torque} />
    </div>
  );
}

export function ResultsPage() {
  const id = Number(useParams().id);
  const [session, setSession] = useState<Session | null>(null);
  const [trials, setTrials] = useState<Trial[] | null>(null);
  const [chosen, setChosen] = useState<number | null>(null);
  const [error, setError] = useState<string | null>(null);

  useEffect(() => {
    api.GET("/api/v1/sessions/{session_id}", { params: { path: { session_id: id } } }).then(({ data, error }) => {
      if (data) setSession(data);
      else setError(errorMessage(error, "The session could not be loaded"));
    });
    api.GET("/api/v1/sessions/{session_id}/trials", { params: { path: { session_id: id } } }).then(({ data }) => {
      if (data) {
        setTrials(data);
        if (data.length) setChosen(data[data.length - 1].id);
      }
    });
  }, [id]);

  const figs = useMemo(() => {
    const ts = trials ?? [];
    return {
      x: ts.map((t) => t.index),
      fa: ts.map((t) => t.fa ?? null),
      tau: ts.map((t) => t.tau_aan_nm ?? null),
      mean: ts.map((t) => t.mean_torque_nm ?? null),
      pct: ts.map((t) => t.torque_pct ?? null),
    };
  }, [trials]);

  const get = (path: string, name: string) => download(path, name).catch((e: Error) => setError(e.message));
  if (error && !session) return <p className="error" role="alert">{error}</p>;
  if (!session || !trials) return <p role="status" className="muted">Loading results…</p>;
  const trial = trials.find((t) => t.id === chosen) ?? null;
  const ee = session.device === "end_effector";
  return (
    <>
      <div className="title-row">
        <h1>Results of session {id}</h1>
        <span className={`badge status-${session.status}`} data-testid="session-status">{STATUS_WORDS[session.status] ?? session.status}</span>
      </div>
      <p className="muted">
        {session.task} on the {session.device}, controller {session.controller} (v{session.controller_version}), virtual patient {session.sim_profile}, seed {session.seed};
        started {dateTime(session.started_at)}, ended {dateTime(session.ended_at)}.{session.status_reason ? ` ${session.status_reason}.` : ""}
      </p>
      <div className="actions" role="group" aria-label="Exports">
        <button type="button" className="secondary" onClick={() => get(`/api/v1/sessions/${id}/report.pdf`, `session-${id}.pdf`)}>Report (PDF)</button>
        <button type="button" className="secondary" onClick={() => get(`/api/v1/sessions/${id}/trials.csv`, `session-${id}-trials.csv`)}>Trials (CSV)</button>
        <button type="button" className="secondary" onClick={() => get(`/api/v1/sessions/${id}/recording.rrd`, `session-${id}.rrd`)}>Rerun recording (.rrd)</button>
        {trial ? <>
          <button type="button" className="secondary" onClick={() => get(`/api/v1/trials/${trial.id}/signals?format=csv`, `trial-${trial.id}-signals.csv`)}>Trial {trial.index} signals (CSV)</button>
          <button type="button" className="secondary" onClick={() => get(`/api/v1/trials/${trial.id}/signals?format=parquet`, `trial-${trial.id}-signals.parquet`)}>Trial {trial.index} signals (Parquet)</button>
        </> : null}
        <Link to={`/sessions/${id}/live`}>Recorded view</Link>
        <Link to={`/patients/${session.patient_id}`}>Back to the patient</Link>
      </div>
      {error ? <p className="error" role="alert">{error}</p> : null}
      {trials.length === 0 ? <p className="muted">No trials were stored.</p> : (
        <div className="table-wrap">
          <table data-testid="trials-table">
            <caption>Per-trial results (T1 is the unassisted evaluation)</caption>
            <thead><tr>
              <th>Trial</th><th>Kind</th><th>Completed</th><th>Time (s)</th><th>q_rms</th><th>theta_t</th><th>theta_p</th><th>FA (0–4)</th>
              <th>Time level</th><th>QoM level</th><th>Ranked level</th>{!ee ? <th>tau_AAN (N·m)</th> : null}<th>Mean {ee ? "force (N)" : "torque (N·m)"}</th><th>% of max</th><th></th>
            </tr></thead>
            <tbody>{trials.map((t) => (
              <tr key={t.id} className={t.id === chosen ? "chosen" : undefined}>
                <td>T{t.index}</td><td>{t.kind}</td><td>{t.completed == null ? "—" : t.completed ? "yes" : "no"}</td>
                <td className="num">{num(t.completion_time_s, 1)}</td><td className="num">{num(t.q_rms, 3)}</td>
                <td className="num">{num(t.theta_t, 2)}</td><td className="num">{num(t.theta_p, 2)}</td><td className="num">{num(t.fa, 2)}</td>
                <td className="num">{t.time_level ?? "—"}</td><td className="num">{t.qom_level ?? "—"}</td><td className="num">{t.ranked_level ?? "—"}</td>
                {!ee ? <td className="num">{num(t.tau_aan_nm, 2)}</td> : null}<td className="num">{num(t.mean_torque_nm, 2)}</td><td className="num">{num(t.torque_pct, 1)}</td>
                <td><button type="button" className="link" onClick={() => setChosen(t.id)} aria-pressed={t.id === chosen}>Show signals</button></td>
              </tr>
            ))}</tbody>
          </table>
        </div>
      )}
      <section aria-labelledby="across-h">
        <h2 id="across-h">Across trials</h2>
        <div className="charts">
          <Chart testId="fa-chart" title="Functional ability per trial (cf. seed 1 Fig. 8)" x={figs.x} xLabel="trial" integerX yLabel="FA (0–4)"
            series={[{ label: "FA", values: figs.fa, color: "#1565c0", points: true }]} />
          <Chart testId="assist-chart" title="Assistance per trial (cf. seed 1 Fig. 9)" x={figs.x} xLabel="trial" integerX yLabel={ee ? "force (N)" : "torque (N·m)"} y2Label="% of max"
            series={[
              ...(!ee ? [{ label: "tau_AAN", values: figs.tau, color: "#c62828", unit: "N·m", points: true }] : []),
              { label: "mean", values: figs.mean, color: "#ef6c00", unit: ee ? "N" : "N·m", points: true },
              { label: "% of max", values: figs.pct, color: "#6a1b9a", unit: "%", axis: 1, dash: true, points: true },
            ]} />
        </div>
      </section>
      {trial ? (
        <section aria-labelledby="trial-h">
          <h2 id="trial-h">Trial {trial.index} over time</h2>
          <TrialSignals trial={trial} device={session.device} />
        </section>
      ) : null}
    </>
  );
}
