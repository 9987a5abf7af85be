import { useQueryClient } from "@tanstack/react-query";
import { type FormEvent, useState } from "react";
import { useNavigate, useParams } from "react-router-dom";
import { api, errorMessage } from "../api/client";
import { profileWords } from "../lib/format";
import { allProfiles, keys, usePatient, useProtocols, useTherapists } from "../lib/queries";
import { emptyPatient, oneOf, type PatientForm, SEXES, SIDES, validatePatient } from "../lib/validation";

type Errors = Partial<Record<keyof PatientForm, string>>;

function Row({
  id,
  label,
  unit,
  error,
  hint,
  children,
}: {
  id: keyof PatientForm;
  label: string;
  unit?: string;
  error?: string;
  hint?: string;
  children: React.ReactNode;
}) {
  return (
    <div className={`field ${error ? "invalid" : ""}`}>
      <label htmlFor={id}>
        {label}
        {unit ? <span className="unit"> ({unit})</span> : null}
      </label>
      {children}
      {hint ? (
        <p className="hint" id={`${id}-hint`}>
          {hint}
        </p>
      ) : null}
      {error ? (
        <p className="error" id={`${id}-error`} role="alert">
          {error}
        </p>
      ) : null}
    </div>
  );
}

export function PatientFormPage() {
  const { id } = useParams();
  const editing = id != null;
  const navigate = useNavigate();
  const [form, setForm] = useState<PatientForm>(emptyPatient);
  const [errors, setErrors] = useState<Errors>({});
  const [serverError, setServerError] = useState<string | null>(null);
  const qc = useQueryClient();
  const therapists = useTherapists().data ?? [];
  const [busy, setBusy] = useState(false);
  const profiles = allProfiles(useProtocols().data ?? []);
  const stored = usePatient(editing ? Number(id) : 0);
  const loading = editing && stored.isPending;
  // the stored record fills the form once, when it arrives (the therapist edits from there)
  const [filledFrom, setFilledFrom] = useState<number | null>(null);
  const data = stored.data;
  if (data && filledFrom !== data.id) {
    setFilledFrom(data.id);
    setForm({
      mrn: data.mrn,
      display_name: data.display_name,
      birth_year: String(data.birth_year),
      sex: data.sex,
      weight_kg: String(data.weight_kg),
      height_cm: String(data.height_cm),
      affected_side: data.affected_side,
      diagnosis: data.diagnosis ?? "",
      onset_months: String(data.onset_months ?? 0),
      therapist_id: String(data.therapist_id),
      sim_profile: data.sim_profile ?? "",
    });
  }
  const loadError = stored.error?.message ?? null;

  const set =
    (k: keyof PatientForm) => (e: React.ChangeEvent<HTMLInputElement | HTMLSelectElement | HTMLTextAreaElement>) => {
      setForm({ ...form, [k]: e.target.value });
      if (errors[k]) setErrors({ ...errors, [k]: undefined });
    };
  const aria = (k: keyof PatientForm) => ({
    id: k,
    name: k,
    "aria-invalid": Boolean(errors[k]),
    "aria-describedby": errors[k] ? `${k}-error` : undefined,
  });

  async function submit(e: FormEvent) {
    e.preventDefault();
    const found = validatePatient(form);
    setErrors(found);
    setServerError(null);
    if (Object.keys(found).length) {
      document.getElementById(Object.keys(found)[0])?.focus();
      return;
    }
    const sex = oneOf(SEXES, form.sex);
    const side = oneOf(SIDES, form.affected_side);
    if (!sex || !side) return; // validatePatient said so above
    const body = {
      display_name: form.display_name.trim(),
      birth_year: Number(form.birth_year),
      sex,
      weight_kg: Number(form.weight_kg),
      height_cm: Number(form.height_cm),
      affected_side: side,
      diagnosis: form.diagnosis.trim(),
      onset_months: Number(form.onset_months),
      therapist_id: form.therapist_id ? Number(form.therapist_id) : undefined,
      sim_profile: profiles.find((p) => p.id === form.sim_profile)?.id ?? null,
    };
    setBusy(true);
    const r = editing
      ? await api.PATCH("/api/v1/patients/{patient_id}", { params: { path: { patient_id: Number(id) } }, body })
      : await api.POST("/api/v1/patients", { body: { ...body, mrn: form.mrn.trim() } });
    setBusy(false);
    if (r.data) {
      // a read of the record still on its way (the edit page's refetch on opening, sent before
      // the save) would land after the saved record and show the old values: cancel it first
      await qc.cancelQueries({ queryKey: keys.patient(r.data.id), exact: true });
      qc.setQueryData(keys.patient(r.data.id), r.data); // the patient's page shows the saved record
      void qc.invalidateQueries({ queryKey: ["patients"] });
      navigate(`/patients/${r.data.id}`);
    } else setServerError(errorMessage(r.error, "The patient could not be saved"));
  }

  if (loadError)
    return (
      <p className="error" role="alert">
        {loadError}
      </p>
    );
  if (loading)
    return (
      <p role="status" className="muted">
        Loading…
      </p>
    );
  return (
    <>
      <h1>{editing ? `Edit patient ${form.mrn}` : "New patient"}</h1>
      <form onSubmit={submit} noValidate className="grid-form" aria-label="Patient">
        <Row
          id="mrn"
          label="Medical record number (MRN)"
          error={errors.mrn}
          hint={editing ? "The MRN cannot change." : undefined}
        >
          <input {...aria("mrn")} value={form.mrn} onChange={set("mrn")} disabled={editing} autoFocus={!editing} />
        </Row>
        <Row id="display_name" label="Name or initials" error={errors.display_name}>
          <input {...aria("display_name")} value={form.display_name} onChange={set("display_name")} />
        </Row>
        <Row id="birth_year" label="Birth year" error={errors.birth_year}>
          <input {...aria("birth_year")} inputMode="numeric" value={form.birth_year} onChange={set("birth_year")} />
        </Row>
        <Row id="sex" label="Sex" error={errors.sex}>
          <select {...aria("sex")} value={form.sex} onChange={set("sex")}>
            <option value="">Choose…</option>
            <option value="female">female</option>
            <option value="male">male</option>
            <option value="other">other</option>
            <option value="unknown">unknown</option>
          </select>
        </Row>
        <Row
          id="weight_kg"
          label="Weight"
          unit="kg"
          error={errors.weight_kg}
          hint="20 to 300 kg; scales the simulated arm's segment masses."
        >
          <input {...aria("weight_kg")} inputMode="decimal" value={form.weight_kg} onChange={set("weight_kg")} />
        </Row>
        <Row id="height_cm" label="Height" unit="cm" error={errors.height_cm} hint="100 to 230 cm.">
          <input {...aria("height_cm")} inputMode="decimal" value={form.height_cm} onChange={set("height_cm")} />
        </Row>
        <Row id="affected_side" label="Affected side" error={errors.affected_side}>
          <select {...aria("affected_side")} value={form.affected_side} onChange={set("affected_side")}>
            <option value="">Choose…</option>
            <option value="left">left</option>
            <option value="right">right</option>
            <option value="both">both</option>
          </select>
        </Row>
        <Row id="onset_months" label="Time since onset" unit="months" error={errors.onset_months}>
          <input
            {...aria("onset_months")}
            inputMode="numeric"
            value={form.onset_months}
            onChange={set("onset_months")}
          />
        </Row>
        <Row id="diagnosis" label="Diagnosis" error={errors.diagnosis}>
          <textarea {...aria("diagnosis")} rows={2} value={form.diagnosis} onChange={set("diagnosis")} />
        </Row>
        <Row
          id="sim_profile"
          label="Simulated profile"
          error={errors.sim_profile}
          hint="The virtual patient that stands in for this patient in the simulated devices; a new session preselects it."
        >
          <select {...aria("sim_profile")} value={form.sim_profile} onChange={set("sim_profile")}>
            <option value="">None yet</option>
            {profiles.map((p) => (
              <option key={p.id} value={p.id}>
                {p.id} — {profileWords(p)}
              </option>
            ))}
          </select>
        </Row>
        <Row id="therapist_id" label="Assigned therapist" error={errors.therapist_id}>
          <select {...aria("therapist_id")} value={form.therapist_id} onChange={set("therapist_id")}>
            <option value="">{editing ? "Unchanged" : "Me"}</option>
            {therapists.map((t) => (
              <option key={t.id} value={t.id}>
                {t.full_name || t.email}
              </option>
            ))}
          </select>
        </Row>
        {serverError ? (
          <p className="error wide" role="alert" data-testid="server-error">
            {serverError}
          </p>
        ) : null}
        <div className="actions wide">
          <button type="submit" disabled={busy}>
            {busy ? "Saving…" : editing ? "Save changes" : "Create patient"}
          </button>
          <button type="button" className="secondary" onClick={() => navigate(-1)}>
            Cancel
          </button>
        </div>
      </form>
    </>
  );
}
