import { useEffect, useState } from "react";
import { Link } from "react-router-dom";
import { SwingFlag } from "../components/SwingFlag";
import { day, num, SEVERITY_WORDS } from "../lib/format";
import { useDevices, usePatients } from "../lib/queries";

const PAGE = 25;

/** The search as typed, settled for 200 ms (one request per pause, not per key). */
function useSettled(text: string, ms = 200): string {
  const [settled, setSettled] = useState(text);
  useEffect(() => {
    const timer = setTimeout(() => setSettled(text), ms);
    return () => clearTimeout(timer);
  }, [text, ms]);
  return settled;
}

export function PatientsPage() {
  const [q, setQ] = useState("");
  const [offset, setOffset] = useState(0);
  const query = usePatients(useSettled(q), offset, PAGE);
  const devices = useDevices().data ?? [];
  const nounOf = (device: string) => devices.find((d) => d.id === device)?.result_noun ?? "trial";
  const rows = query.data?.items ?? null;
  const total = query.data?.total ?? 0;
  const error = query.error?.message ?? null;

  return (
    <>
      <div className="title-row">
        <h1>Patients</h1>
        <Link className="button" to="/patients/new">
          New patient
        </Link>
      </div>
      <label htmlFor="search">Search by MRN or name</label>
      <input
        id="search"
        type="search"
        value={q}
        onChange={(e) => {
          setQ(e.target.value);
          setOffset(0);
        }}
        placeholder="e.g. DEMO-P07"
      />
      {error ? (
        <p className="error" role="alert">
          {error}
        </p>
      ) : null}
      {rows == null && !error ? (
        <p role="status" className="muted">
          Loading patients…
        </p>
      ) : null}
      {rows && rows.length === 0 ? <p className="muted">No patients match.</p> : null}
      {rows && rows.length > 0 ? (
        <div className="table-wrap">
          <table data-testid="patients-table" className="wraps">
            <thead>
              <tr>
                <th scope="col">MRN</th>
                <th scope="col">Name</th>
                <th scope="col">Affected side</th>
                <th scope="col">Severity</th>
                <th scope="col">
                  Latest ARAT <span className="unit">(of 57)</span>
                </th>
                <th scope="col">Latest session</th>
                <th
                  scope="col"
                  title="The mean of the latest session's scored trials (functional ability 0-4 on the exoskeleton; the mean distance from the path on the end effector)"
                >
                  Latest result <span className="unit">(mean)</span>
                </th>
                <th
                  scope="col"
                  title="The mean assistance of the latest session's assisted trials, as a share of the session's maximum"
                >
                  Assistance <span className="unit">(% of max)</span>
                </th>
              </tr>
            </thead>
            <tbody>
              {rows.map((p) => {
                const g = p.glance;
                const s = g.latest_session;
                const scale = s?.headline_unit.match(/^0-(\d+)$/);
                return (
                  <tr key={p.id}>
                    <td>
                      <Link to={`/patients/${p.id}`}>{p.mrn}</Link>
                    </td>
                    <td>{p.display_name}</td>
                    <td>{p.affected_side}</td>
                    <td>
                      {g.severity ? (
                        <>
                          <span className={`severity severity-${g.severity}`} title={`From the ${g.severity_basis}`}>
                            {SEVERITY_WORDS[g.severity]}
                          </span>{" "}
                          <span className="muted small" data-testid="severity-source">
                            {g.severity_source === "ARAT" ? "by ARAT" : "by sessions"}
                          </span>
                        </>
                      ) : (
                        <span className="muted">not known yet</span>
                      )}
                    </td>
                    <td className="num">
                      {g.latest_arat != null ? (
                        <>
                          {num(g.latest_arat, 0)} <span className="muted">on {day(g.latest_arat_date)}</span>
                        </>
                      ) : (
                        "—"
                      )}
                    </td>
                    <td>{day(g.latest_session_date)}</td>
                    <td className="num">
                      {s && s.headline_mean != null ? (
                        <>
                          {scale
                            ? `${num(s.headline_mean, 2)} of ${scale[1]}`
                            : `${num(s.headline_mean, 1)} ${s.headline_unit}`}{" "}
                          <span className="muted small" data-testid="latest-result-measure">
                            {s.headline?.toLowerCase()}
                          </span>
                          {s.swinging ? (
                            <>
                              {" "}
                              <SwingFlag noun={nounOf(s.device)} />
                            </>
                          ) : null}
                        </>
                      ) : (
                        "—"
                      )}
                    </td>
                    <td className="num">{s && s.assistance_pct != null ? `${num(s.assistance_pct, 0)} %` : "—"}</td>
                  </tr>
                );
              })}
            </tbody>
          </table>
        </div>
      ) : null}
      <details className="help" data-testid="severity-help">
        <summary>How severity is worked out</summary>
        <p>
          From the latest ARAT when one has been entered: 0–21 severe, 22–42 moderate, 43–57 mild (the ARAT's capacity
          bands: no or poor, limited, notable or full). Without an ARAT, from the latest exoskeleton session's mean
          functional ability (FA, 0–4, on the ARAT's levels of time and movement quality): below 1.5 severe, 1.5 to 3
          moderate, 3 or more mild. Circle-tracking sessions alone do not give a severity. Hover a label to see what it
          was derived from.
        </p>
      </details>
      {total > PAGE ? (
        <nav className="pager" aria-label="Pages">
          <button
            type="button"
            className="secondary"
            disabled={offset === 0}
            onClick={() => setOffset(Math.max(0, offset - PAGE))}
          >
            Previous
          </button>
          <span>
            {offset + 1}–{Math.min(total, offset + PAGE)} of {total}
          </span>
          <button
            type="button"
            className="secondary"
            disabled={offset + PAGE >= total}
            onClick={() => setOffset(offset + PAGE)}
          >
            Next
          </button>
        </nav>
      ) : null}
    </>
  );
}
