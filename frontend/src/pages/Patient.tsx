import { useQueryClient } from "@tanstack/react-query";
import { type FormEvent, useState } from "react";
import { Link, useParams } from "react-router-dom";
import { type Assessment, api, download, errorMessage, type Session } from "../api/client";
import { ProgressByDate } from "../components/ProgressByDate";
import { SwingFlag } from "../components/SwingFlag";
import {
  clinicToday,
  dateTime,
  day,
  num,
  SEVERITY_WORDS,
  STATUS_WORDS,
  TASK_WORDS,
  TERMINAL,
  trialsInWords,
} from "../lib/format";
import { formatted, isScale, measure } from "../lib/measures";
import {
  keys,
  useAssessments,
  useControllerWords,
  useDevices,
  usePatient,
  usePatientProgress,
  useSessions,
} from "../lib/queries";

function AssessmentForm({ patientId, onSaved }: { patientId: number; onSaved: () => void }) {
  const [instrument, setInstrument] = useState<"ARAT" | "WMFT">("ARAT");
  const [score, setScore] = useState("");
  const [date, setDate] = useState(clinicToday);
  const [notes, setNotes] = useState("");
  const [error, setError] = useState<string | null>(null);
  const max = instrument === "ARAT" ? 57 : 75;

  async function submit(e: FormEvent) {
    e.preventDefault();
    const x = Number(score);
    if (score.trim() === "" || !Number.isInteger(x) || x < 0 || x > max) {
      setError(`${instrument} score must be a whole number of points from 0 to ${max}`);
      return;
    }
    if (!/^\d{4}-\d{2}-\d{2}$/.test(date) || date > clinicToday()) {
      setError("The assessment date must be a date, not in the future");
      return;
    }
    const { error } = await api.POST("/api/v1/patients/{patient_id}/assessments", {
      params: { path: { patient_id: patientId } },
      body: { instrument, score: x, assessed_on: date, notes },
    });
    if (error) setError(errorMessage(error));
    else {
      setError(null);
      setScore("");
      setNotes("");
      onSaved();
    }
  }
  return (
    <form onSubmit={submit} noValidate className="inline-form" aria-label="New assessment">
      <div className="field">
        <label htmlFor="instrument">Instrument</label>
        <select
          id="instrument"
          value={instrument}
          onChange={(e) => setInstrument(e.target.value === "WMFT" ? "WMFT" : "ARAT")}
        >
          <option value="ARAT">ARAT (0–57)</option>
          <option value="WMFT">WMFT functional ability (0–75)</option>
        </select>
      </div>
      <div className="field">
        <label htmlFor="score">
          Score <span className="unit">(points, 0–{max})</span>
        </label>
        <input
          id="score"
          inputMode="numeric"
          value={score}
          onChange={(e) => setScore(e.target.value)}
          aria-invalid={Boolean(error)}
        />
      </div>
      <div className="field">
        <label htmlFor="assessed">Date</label>
        <input id="assessed" type="date" max={clinicToday()} value={date} onChange={(e) => setDate(e.target.value)} />
      </div>
      <div className="field grow">
        <label htmlFor="notes">Notes</label>
        <input id="notes" value={notes} onChange={(e) => setNotes(e.target.value)} />
      </div>
      <button type="submit">Add assessment</button>
      {error ? (
        <p className="error wide" role="alert">
          {error}
        </p>
      ) : null}
    </form>
  );
}

const ENTRY_WORDS: Record<string, string> = { current: "", corrected: "corrected (replaced below)", voided: "voided" };

/** Correct or void one entry: the original is kept and marked; a reason is asked for. */
function AssessmentChange({ a, onSaved }: { a: Assessment; onSaved: () => void }) {
  const [mode, setMode] = useState<"correct" | "void" | null>(null);
  const [score, setScore] = useState(String(a.score));
  const [reason, setReason] = useState("");
  const [error, setError] = useState<string | null>(null);
  if (a.status !== "current") return null;
  if (!mode) {
    return (
      <>
        <button type="button" className="link" onClick={() => setMode("correct")}>
          Correct
        </button>
        <button type="button" className="link" onClick={() => setMode("void")}>
          Void
        </button>
      </>
    );
  }
  async function save(e: FormEvent) {
    e.preventDefault();
    const x = Number(score);
    if (mode === "correct" && (!Number.isInteger(x) || x < 0 || x > a.max_score)) {
      setError(`The score must be a whole number from 0 to ${a.max_score}`);
      return;
    }
    if (reason.trim().length < 3) {
      setError("Say why (at least 3 characters): it is kept with the change");
      return;
    }
    const r =
      mode === "correct"
        ? await api.POST("/api/v1/assessments/{assessment_id}/corrections", {
            params: { path: { assessment_id: a.id } },
            body: { score: x, reason: reason.trim() },
          })
        : await api.POST("/api/v1/assessments/{assessment_id}/void", {
            params: { path: { assessment_id: a.id } },
            body: { reason: reason.trim() },
          });
    if (r.error) setError(errorMessage(r.error));
    else onSaved();
  }
  return (
    <form
      onSubmit={save}
      className="entry-change"
      aria-label={
        mode === "correct"
          ? `Correct the ${a.instrument} of ${day(a.assessed_on)}`
          : `Void the ${a.instrument} of ${day(a.assessed_on)}`
      }
    >
      {mode === "correct" ? (
        <label>
          Corrected score{" "}
          <input value={score} onChange={(e) => setScore(e.target.value)} inputMode="numeric" size={4} />
        </label>
      ) : null}
      <label>
        Reason <input value={reason} onChange={(e) => setReason(e.target.value)} size={24} />
      </label>
      <button type="submit">{mode === "correct" ? "Save correction" : "Void entry"}</button>
      <button
        type="button"
        className="secondary"
        onClick={() => {
          setMode(null);
          setError(null);
        }}
      >
        Cancel
      </button>
      {error ? (
        <p className="error" role="alert">
          {error}
        </p>
      ) : null}
    </form>
  );
}

type Glance = NonNullable<ReturnType<typeof usePatientProgress>["data"]>["glance"];

/** The patient's severity in the page's header, and what it was derived from; where the
 * simulated profile's name says another (the demo's case names are the paper's), why. */
function SeverityLine({ glance, profile }: { glance: Glance | null; profile: string | null }) {
  if (!glance) return null;
  const named = profile?.match(/severe|moderate|mild/i)?.[0].toLowerCase();
  return (
    <p className="severity-line" data-testid="patient-severity">
      {glance.severity ? (
        <>
          <span className={`severity severity-${glance.severity}`}>{SEVERITY_WORDS[glance.severity]}</span>{" "}
          <span className="muted">from the {glance.severity_basis}</span>
          {named && named !== glance.severity ? (
            <span className="muted" data-testid="profile-name-note">
              {" "}
              (the simulated profile {profile} is named after a case of the paper it comes from; the severity here is
              today's)
            </span>
          ) : null}
        </>
      ) : (
        <span className="muted">Severity not known yet: enter an ARAT, or run a session.</span>
      )}
    </p>
  );
}

export function PatientPage() {
  const id = Number(useParams().id);
  const qc = useQueryClient();
  const patientQuery = usePatient(id);
  const sessionsQuery = useSessions(id);
  const assessmentsQuery = useAssessments(id);
  const progress = usePatientProgress(id);
  const devices = useDevices().data ?? [];
  const controllerWords = useControllerWords();
  const patient = patientQuery.data ?? null;
  const sessions = sessionsQuery.data ?? [];
  const assessments = assessmentsQuery.data ?? [];
  const error = (patientQuery.error ?? sessionsQuery.error ?? assessmentsQuery.error)?.message ?? null;
  const [downloadError, setError] = useState<string | null>(null);
  // an assessment entered, corrected or voided: the list, the progress and the glance change
  const assessmentsChanged = () => {
    void qc.invalidateQueries({ queryKey: keys.assessments(id) });
    void qc.invalidateQueries({ queryKey: keys.progress(id) });
  };

  /** A session's mean of its device's summary measure (the progress by date's point). */
  const sessionMean = (s: Session) => {
    const point = progress.data?.sessions.find((p) => p.session_id === s.id);
    const d = devices.find((x) => x.id === s.device);
    const head = d ? measure(d, d.summary_measure) : null;
    if (!point || point.headline_mean == null || !head) return "—";
    const scale = isScale(head.unit) ? ` of ${head.unit.split("-")[1]}` : head.unit ? ` ${head.unit}` : "";
    return (
      <>
        {formatted(point.headline_mean, head)}
        {scale} <span className="muted">{head.label.toLowerCase()}</span>
        {point.swinging && d ? (
          <>
            {" "}
            <SwingFlag noun={d.result_noun} />
          </>
        ) : null}
      </>
    );
  };

  if (error)
    return (
      <p className="error" role="alert">
        {error}
      </p>
    );
  if (!patient)
    return (
      <p role="status" className="muted">
        Loading patient…
      </p>
    );
  return (
    <>
      <div className="title-row">
        <h1>
          {patient.display_name} <span className="muted">{patient.mrn}</span>
        </h1>
        <div className="actions">
          <Link className="button" to={`/patients/${id}/sessions/new`}>
            New session
          </Link>
          <Link className="button secondary" to={`/patients/${id}/edit`}>
            Edit
          </Link>
        </div>
      </div>
      <SeverityLine glance={progress.data?.glance ?? null} profile={patient.sim_profile ?? null} />
      <dl className="facts">
        <div>
          <dt>Born</dt>
          <dd>{patient.birth_year}</dd>
        </div>
        <div>
          <dt>Sex</dt>
          <dd>{patient.sex}</dd>
        </div>
        <div>
          <dt>Weight</dt>
          <dd>{num(patient.weight_kg, 1, "kg")}</dd>
        </div>
        <div>
          <dt>Height</dt>
          <dd>{num(patient.height_cm, 0, "cm")}</dd>
        </div>
        <div>
          <dt>Affected side</dt>
          <dd>{patient.affected_side}</dd>
        </div>
        <div>
          <dt>Since onset</dt>
          <dd>{patient.onset_months} months</dd>
        </div>
        <div>
          <dt>Simulated profile</dt>
          <dd data-testid="patient-sim-profile">{patient.sim_profile ?? "none yet"}</dd>
        </div>
        <div className="wide">
          <dt>Diagnosis</dt>
          <dd>{patient.diagnosis || "—"}</dd>
        </div>
      </dl>
      <div className="actions">
        <button
          type="button"
          className="secondary"
          onClick={() =>
            download(`/api/v1/patients/${id}/report.pdf`, `patient-${patient.mrn}.pdf`).catch((e) =>
              setError(String(e.message)),
            )
          }
        >
          Progress report (PDF)
        </button>
        <button
          type="button"
          className="secondary"
          onClick={() =>
            download(`/api/v1/patients/${id}/fhir`, `patient-${patient.mrn}-fhir.json`).catch((e) =>
              setError(String(e.message)),
            )
          }
        >
          FHIR bundle
        </button>
      </div>
      {downloadError ? (
        <p className="error" role="alert">
          {downloadError}
        </p>
      ) : null}

      <section aria-labelledby="progress-h">
        <h2 id="progress-h">Progress by session date</h2>
        {progress.data ? (
          <ProgressByDate progress={progress.data} assessments={assessments} devices={devices} />
        ) : progress.error ? (
          <p className="error" role="alert">
            {progress.error.message}
          </p>
        ) : (
          <p className="muted" role="status">
            Loading progress…
          </p>
        )}
      </section>

      <section aria-labelledby="sessions-h">
        <h2 id="sessions-h">Sessions</h2>
        {sessions.length === 0 ? (
          <p className="muted">No sessions yet.</p>
        ) : (
          <div className="table-wrap">
            <table data-testid="sessions-table" className="wraps">
              <thead>
                <tr>
                  <th>Date</th>
                  <th>Task</th>
                  <th>Assistance</th>
                  <th>Trials</th>
                  <th>Status</th>
                  <th>Mean result</th>
                  <th>
                    <span className="visually-hidden">Open</span>
                  </th>
                </tr>
              </thead>
              <tbody>
                {sessions.map((s) => {
                  const point = progress.data?.sessions.find((p) => p.session_id === s.id);
                  return (
                    <tr
                      key={s.id}
                      className={s.status === "completed" || !TERMINAL.has(s.status) ? undefined : "ended-early"}
                    >
                      <td>{dateTime(s.started_at ?? s.created_at)}</td>
                      <td>{TASK_WORDS[s.task] ?? s.task}</td>
                      <td title={controllerWords(s.task, s.controller).label}>
                        {controllerWords(s.task, s.controller).short}
                      </td>
                      <td data-testid="session-trials">{trialsInWords(point, s.trials, !TERMINAL.has(s.status))}</td>
                      <td>{STATUS_WORDS[s.status] ?? s.status}</td>
                      <td>{sessionMean(s)}</td>
                      <td>
                        {TERMINAL.has(s.status) ? (
                          <Link to={`/sessions/${s.id}`}>Results</Link>
                        ) : (
                          <Link to={`/sessions/${s.id}/live`}>Open live</Link>
                        )}
                      </td>
                    </tr>
                  );
                })}
              </tbody>
            </table>
          </div>
        )}
      </section>

      <section aria-labelledby="assess-h">
        <h2 id="assess-h">Clinical assessments</h2>
        <AssessmentForm patientId={id} onSaved={assessmentsChanged} />
        {assessments.length === 0 ? (
          <p className="muted">No assessments entered.</p>
        ) : (
          <div className="table-wrap">
            <table data-testid="assessments-table">
              <thead>
                <tr>
                  <th>Date</th>
                  <th>Instrument</th>
                  <th>Score</th>
                  <th>Notes</th>
                  <th>Entry</th>
                </tr>
              </thead>
              <tbody>
                {assessments.map((a) => (
                  <tr key={a.id} className={a.status === "current" ? undefined : "superseded"} data-status={a.status}>
                    <td>{day(a.assessed_on)}</td>
                    <td>{a.instrument}</td>
                    <td className="num">
                      {a.score} / {a.max_score}
                    </td>
                    <td>
                      {a.notes}
                      {a.void_reason ? <span className="muted"> — voided: {a.void_reason}</span> : null}
                    </td>
                    <td>
                      {[ENTRY_WORDS[a.status], a.replaces_id ? "corrects an earlier entry" : ""]
                        .filter(Boolean)
                        .join("; ")}{" "}
                      <AssessmentChange a={a} onSaved={assessmentsChanged} />
                    </td>
                  </tr>
                ))}
              </tbody>
            </table>
          </div>
        )}
      </section>
    </>
  );
}
