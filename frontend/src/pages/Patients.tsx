import { useEffect, useState } from "react";
import { Link } from "react-router-dom";
import { api, errorMessage, type Patient } from "../api/client";
import { num } from "../lib/format";

const PAGE = 25;

export function PatientsPage() {
  const [q, setQ] = useState("");
  const [offset, setOffset] = useState(0);
  const [rows, setRows] = useState<Patient[] | null>(null);
  const [total, setTotal] = useState(0);
  const [error, setError] = useState<string | null>(null);

  useEffect(() => {
    const timer = setTimeout(async () => {
      const { data, error } = await api.GET("/api/v1/patients", { params: { query: { q: q || undefined, limit: PAGE, offset } } });
      if (data) {
        setRows(data.items);
        setTotal(data.total);
        setError(null);
      } else setError(errorMessage(error, "The patients could not be loaded"));
    }, 200);
    return () => clearTimeout(timer);
  }, [q, offset]);

  return (
    <>
      <div className="title-row">
        <h1>Patients</h1>
        <Link className="button" to="/patients/new">New patient</Link>
      </div>
      <label htmlFor="search">Search by MRN or name</label>
      <input id="search" type="search" value={q} onChange={(e) => { setQ(e.target.value); setOffset(0); }} placeholder="e.g. DEMO-P07" />
      {error ? <p className="error" role="alert">{error}</p> : null}
      {rows == null && !error ? <p role="status" className="muted">Loading patients…</p> : null}
      {rows && rows.length === 0 ? <p className="muted">No patients match.</p> : null}
      {rows && rows.length > 0 ? (
        <div className="table-wrap">
          <table data-testid="patients-table">
            <thead>
              <tr><th>MRN</th><th>Name</th><th>Born</th><th>Sex</th><th>Weight</th><th>Height</th><th>Affected side</th><th>Diagnosis</th></tr>
            </thead>
            <tbody>
              {rows.map((p) => (
                <tr key={p.id}>
                  <td><Link to={`/patients/${p.id}`}>{p.mrn}</Link></td>
                  <td>{p.display_name}</td>
                  <td>{p.birth_year}</td>
                  <td>{p.sex}</td>
                  <td className="num">{num(p.weight_kg, 1, "kg")}</td>
                  <td className="num">{num(p.height_cm, 0, "cm")}</td>
                  <td>{p.affected_side}</td>
                  <td>{p.diagnosis}</td>
                </tr>
              ))}
            </tbody>
          </table>
        </div>
      ) : null}
      {total > PAGE ? (
        <nav className="pager" aria-label="Pages">
          <button type="button" className="secondary" disabled={offset === 0} onClick={() => setOffset(Math.max(0, offset - PAGE))}>Previous</button>
          <span>{offset + 1}–{Math.min(total, offset + PAGE)} of {total}</span>
          <button type="button" className="secondary" disabled={offset + PAGE >= total} onClick={() => setOffset(offset + PAGE)}>Next</button>
        </nav>
      ) : null}
    </>
  );
}
