import { Fragment, useMemo, useState } from "react";
import { Link, useParams } from "react-router-dom";
import { download, type Measure, type SessionChange, type Trial } from "../api/client";
import { ChangesList } from "../components/BetweenTrials";
import { Chart, type Series } from "../components/Chart";
import { dateTime, profileDetail, STATUS_WORDS, sessionTitle, TASK_WORDS, TERMINAL } from "../lib/format";
import {
  assistRange,
  explained,
  formatted,
  heading,
  helpText,
  measure,
  noun,
  numberOf,
  range,
  value,
} from "../lib/measures";
import {
  useControllerWords,
  useDevice,
  useDevices,
  useSession,
  useSessionChanges,
  useSessionSummary,
  useSessionTrials,
  useTrialSignals,
} from "../lib/queries";

const COLORS = ["#c62828", "#2e7d32", "#ef6c00", "#6a1b9a"];

/** A measure beside a chart's axis: its label and unit, or the unit alone when that is long
 * (the chart's title names it). */
const axisLabel = (m: Measure) => (heading(m).length <= 26 || !m.unit ? heading(m) : m.unit);

function TrialSignals({ trial, word }: { trial: Trial; word: string }) {
  const signals = useTrialSignals(trial.id);
  const sig = signals.data;
  if (signals.error)
    return (
      <p className="error" role="alert">
        {signals.error.message}
      </p>
    );
  if (!sig)
    return (
      <p role="status" className="muted">
        Loading {word.toLowerCase()} {trial.index}'s signals…
      </p>
    );
  const c = sig.columns;
  const u = (n: string, fallback: string) => sig.units[n] || fallback;
  const t = c.t ?? [];
  // what is plotted follows the signals the device recorded (a hand path, a joint angle)
  if (c.d && c.f_an) {
    return (
      <div className="charts">
        <Chart
          testId="trial-distance-chart"
          title={`${word} ${trial.index}: distance from the circle`}
          x={t}
          xLabel="time (s)"
          yLabel="distance (mm)"
          series={[{ label: "distance", values: c.d.map((v) => v * 1000), color: "#1565c0", unit: "mm" }]}
        />
        <Chart
          testId="trial-force-chart"
          title={`${word} ${trial.index}: assistance forces`}
          x={t}
          xLabel="time (s)"
          yLabel={`force (${u("f_an", "N")})`}
          series={[
            { label: "guiding (normal)", values: c.f_an, color: "#c62828", unit: u("f_an", "N") },
            { label: "pushing (tangential)", values: c.f_at ?? [], color: "#2e7d32", unit: u("f_at", "N") },
          ]}
        />
      </div>
    );
  }
  const deg = (xs: number[] | undefined) => (xs ?? []).map((v) => (v * 180) / Math.PI);
  const tu = u("tau_applied", "N·m");
  const torque: Series[] = [
    { label: "reference", values: c.tau_ref ?? [], color: "#6a1b9a", unit: tu, dash: true },
    { label: "applied", values: c.tau_applied ?? [], color: "#c62828", unit: tu },
    { label: "patient", values: c.tau_patient ?? [], color: "#2e7d32", unit: tu },
  ];
  return (
    <div className="charts">
      <Chart
        testId="trial-angle-chart"
        title={`${word} ${trial.index}: joint angle and state`}
        x={t}
        xLabel="time (s)"
        yLabel="angle (°)"
        y2Label="task state"
        series={[
          { label: "angle", values: deg(c.q), color: "#1565c0", unit: "°" },
          { label: "state", values: c.state ?? [], color: "#999", axis: 1, dash: true },
        ]}
      />
      <Chart
        testId="trial-torque-chart"
        title={`${word} ${trial.index}: torques`}
        x={t}
        xLabel="time (s)"
        yLabel={`torque (${tu})`}
        series={torque}
      />
    </div>
  );
}

function MeasureTable({
  trials,
  measures,
  chosen,
  onChoose,
  testId,
  caption,
  word,
  changes = [],
}: {
  trials: Trial[];
  measures: Measure[];
  chosen?: number | null;
  onChoose?: (id: number) => void;
  testId: string;
  caption: string;
  word: string;
  /** settings changed between trials: a row before the first trial each held for */
  changes?: SessionChange[];
}) {
  const columns = measures.length + (onChoose ? 1 : 0);
  return (
    <div className="table-wrap">
      <table data-testid={testId} className="measures">
        <caption>{caption}</caption>
        <thead>
          <tr>
            {measures.map((m) => (
              <th key={m.name} scope="col" title={helpText(m)}>
                {m.label}
                {m.unit ? <span className="unit"> ({m.unit})</span> : null}
              </th>
            ))}
            {onChoose ? (
              <th>
                <span className="visually-hidden">Signals</span>
              </th>
            ) : null}
          </tr>
        </thead>
        <tbody>
          {trials.map((t) => (
            <Fragment key={t.id}>
              {changes
                .filter((c) => c.status === "applied" && c.from_trial === t.index)
                .map((c) => (
                  <tr key={`change-${c.id}`} className="change-row" data-testid="change-row">
                    <td colSpan={columns}>
                      From here: {c.label.toLowerCase()} {c.words.replace(/ from trial \d+$/, "")}, changed by{" "}
                      {c.requested_by} ({dateTime(c.requested_at)})
                    </td>
                  </tr>
                ))}
              <tr
                className={
                  [t.id === chosen ? "chosen" : "", t.completed === false ? "failed" : ""].join(" ").trim() || undefined
                }
                data-failed={t.completed === false || undefined}
              >
                {measures.map((m) => (
                  <td key={m.name} className={m.type === "float" || m.type === "int" ? "num" : undefined}>
                    {m.name === "index" ? (
                      `${word.charAt(0)}${t.index}`
                    ) : m.name === "completed" && t.completed === false ? (
                      <strong className="not-done">not completed</strong>
                    ) : (
                      formatted(value(t, m.name), m)
                    )}
                  </td>
                ))}
                {onChoose ? (
                  <td>
                    <button
                      type="button"
                      className="link"
                      onClick={() => onChoose(t.id)}
                      aria-pressed={t.id === chosen}
                    >
                      Show signals
                    </button>
                  </td>
                ) : null}
              </tr>
            </Fragment>
          ))}
        </tbody>
      </table>
    </div>
  );
}

export function ResultsPage() {
  const id = Number(useParams().id);
  const sessionQuery = useSession(id);
  const trialsQuery = useSessionTrials(id);
  const changes = useSessionChanges(id).data ?? [];
  const devicesQuery = useDevices();
  const session = sessionQuery.data ?? null;
  const trials = trialsQuery.data ?? null;
  const [picked, setChosen] = useState<number | null>(null);
  // the last trial, until the therapist picks one
  const chosen = picked ?? (trials?.length ? trials[trials.length - 1].id : null);
  const [downloadError, setError] = useState<string | null>(null);
  const summary = useSessionSummary(id, session != null && TERMINAL.has(session.status));
  const error = (sessionQuery.error ?? trialsQuery.error ?? devicesQuery.error)?.message ?? downloadError;
  const spec = useDevice(session?.device);
  const controllerWords = useControllerWords();
  const controllerLabel = session ? controllerWords(session.task, session.controller).label : "";
  const figs = useMemo(() => {
    const ts = trials ?? [];
    if (!spec) return null;
    const pick = (name: string | null | undefined) => measure(spec, name);
    const head = pick(spec.summary_measure);
    const assist = spec.assistance_measures.map(pick).filter((m): m is Measure => m !== null);
    // the assistance in its own unit (given first, solid; the maximum set, dashed). The share of
    // the maximum is the same help scaled: on a second axis its line lay over the first
    const series: Series[] = assist.map((m, k) => ({
      label: m.label,
      values: ts.map((t) => numberOf(t, m.name)),
      color: COLORS[k % COLORS.length],
      unit: m.unit,
      points: true,
      dash: k > 0,
    }));
    const units = [...new Set(assist.map((m) => m.unit))].join(", ");
    return {
      x: ts.map((t) => t.index),
      head,
      headValues: head ? ts.map((t) => numberOf(t, head.name)) : [],
      series,
      assistLabel: units ? `assistance (${units})` : "assistance",
    };
  }, [trials, spec]);

  const get = (path: string, name: string) => download(path, name).catch((e: Error) => setError(e.message));
  if (error && !session)
    return (
      <p className="error" role="alert">
        {error}
      </p>
    );
  if (!session || !trials || !spec || !figs)
    return (
      <p role="status" className="muted">
        Loading results…
      </p>
    );
  const trial = trials.find((t) => t.id === chosen) ?? null;
  const word = noun(spec);
  const words = `${spec.result_noun}s`;
  const clinical = spec.measures.filter((m) => m.level === "clinical");
  const advanced = spec.measures.filter((m) => m.level === "advanced");
  const kind = measure(spec, "kind");
  const head = figs.head;
  return (
    <>
      <div className="title-row">
        <h1>
          {sessionTitle(session)} <span className="muted">— results of session {id}</span>
        </h1>
        <span className={`badge status-${session.status}`} data-testid="session-status">
          {STATUS_WORDS[session.status] ?? session.status}
        </span>
      </div>
      <p className="muted">
        {TASK_WORDS[session.task] ?? session.task} on the {spec.label.toLowerCase()}, {controllerLabel} (version{" "}
        {session.controller_version}), {profileDetail(session)}, seed {session.seed}; started{" "}
        {dateTime(session.started_at)}, ended {dateTime(session.ended_at)}.
        {session.status_reason ? ` Why it ended: ${session.status_reason}.` : ""}
      </p>
      <fieldset className="actions" aria-label="Exports">
        <button
          type="button"
          className="secondary"
          onClick={() => get(`/api/v1/sessions/${id}/report.pdf`, `session-${id}.pdf`)}
        >
          Report (PDF)
        </button>
        <button
          type="button"
          className="secondary"
          onClick={() => get(`/api/v1/sessions/${id}/trials.csv`, `session-${id}-trials.csv`)}
        >
          {word}s (CSV)
        </button>
        <button
          type="button"
          className="secondary"
          onClick={() => get(`/api/v1/sessions/${id}/recording.rrd`, `session-${id}.rrd`)}
        >
          Rerun recording (.rrd)
        </button>
        {trial ? (
          <>
            <button
              type="button"
              className="secondary"
              onClick={() => get(`/api/v1/trials/${trial.id}/signals?format=csv`, `trial-${trial.id}-signals.csv`)}
            >
              {word} {trial.index} signals (CSV)
            </button>
            <button
              type="button"
              className="secondary"
              onClick={() =>
                get(`/api/v1/trials/${trial.id}/signals?format=parquet`, `trial-${trial.id}-signals.parquet`)
              }
            >
              {word} {trial.index} signals (Parquet)
            </button>
          </>
        ) : null}
        <Link to={`/sessions/${id}/live`}>Recorded view</Link>
        <Link to={`/patients/${session.patient_id}`}>Back to the patient</Link>
      </fieldset>
      {error ? (
        <p className="error" role="alert">
          {error}
        </p>
      ) : null}
      <section aria-labelledby="summary-h" className="summary" data-testid="session-summary">
        <h2 id="summary-h">Summary</h2>
        {summary.data ? (
          <ul>
            {summary.data.sentences.map((x) => (
              <li
                key={x}
                className={summary.data.alternating && x.includes("did not settle") ? "alert-line" : undefined}
              >
                {x}
              </li>
            ))}
          </ul>
        ) : summary.error ? (
          <p className="error" role="alert">
            {summary.error.message}
          </p>
        ) : !TERMINAL.has(session.status) ? (
          <p className="muted">The summary is written when the session has ended.</p>
        ) : (
          <p className="muted" role="status">
            Summing up…
          </p>
        )}
      </section>
      {trials.length === 0 ? (
        <p className="muted">No {words} were stored.</p>
      ) : (
        <>
          <MeasureTable
            trials={trials}
            measures={clinical}
            chosen={chosen}
            onChoose={setChosen}
            testId="trials-table"
            caption={`Per-${spec.result_noun} results`}
            word={word}
            changes={changes}
          />
          <ChangesList changes={changes} />
          {kind ? (
            <p className="muted small" data-testid="kind-help">
              {kind.label}: {kind.help}
            </p>
          ) : null}
          {advanced.length ? (
            <details data-testid="research-detail">
              <summary>Research detail ({advanced.length} more measures)</summary>
              <MeasureTable
                trials={trials}
                measures={[...spec.measures.filter((m) => m.name === "index"), ...advanced]}
                testId="research-table"
                caption={`Research measures per ${spec.result_noun}`}
                word={word}
              />
              <dl className="measure-help">
                {advanced.map((m) => (
                  <div key={m.name}>
                    <dt>{heading(m)}</dt>
                    <dd>{m.help}</dd>
                  </div>
                ))}
              </dl>
            </details>
          ) : null}
        </>
      )}
      <section aria-labelledby="across-h">
        <h2 id="across-h">Across {words}</h2>
        <div className="charts">
          {head ? (
            <Chart
              testId={`${head.name}-chart`}
              title={`${head.label} per ${spec.result_noun}`}
              x={figs.x}
              xLabel={spec.result_noun}
              integerX
              yLabel={axisLabel(head)}
              yRange={range(head, figs.headValues)}
              explain={explained(head)}
              series={[{ label: head.label, values: figs.headValues, color: "#1565c0", unit: head.unit, points: true }]}
            />
          ) : null}
          <Chart
            testId="assist-chart"
            title={`Assistance per ${spec.result_noun}`}
            x={figs.x}
            xLabel={spec.result_noun}
            integerX
            yLabel={figs.assistLabel}
            yRange={assistRange(
              session.assistance_max ?? null,
              figs.series.flatMap((x) => x.values),
            )}
            explain={
              session.assistance_max
                ? `From 0 to the most the device could give in this session, ${session.assistance_max} ${session.assistance_unit}${
                    changes.some((c) => c.status === "applied")
                      ? `; the maximum was changed during the session: see the table`
                      : ""
                  }.`
                : undefined
            }
            series={figs.series}
          />
        </div>
      </section>
      {trial ? (
        <section aria-labelledby="trial-h">
          <h2 id="trial-h">
            {word} {trial.index} over time
          </h2>
          <TrialSignals trial={trial} word={word} />
        </section>
      ) : null}
    </>
  );
}
