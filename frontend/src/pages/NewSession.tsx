import { useEffect, useMemo, useRef, useState } from "react";
import { useNavigate, useParams } from "react-router-dom";
import { api, type CohortId, errorMessage, type ProtocolOption } from "../api/client";
import { ParamInput } from "../components/ParamInput";
import { profileWords } from "../lib/format";
import { usePatient, usePatientProgress, useProtocols } from "../lib/queries";
import { initialText, parseParam, presetText, shownField, storedValue } from "../lib/validation";

type Values = Record<string, string | boolean | string[]>;
type Preset = ProtocolOption["presets"][number];
const SEVERITY_WORDS: Record<Preset["severity"], string> = { severe: "severe", moderate: "moderate", mild: "mild" };
type Task = ProtocolOption["task"];
type Controller = ProtocolOption["controllers"][number]["name"];
const SPEED_MODES = ["realtime", "factor", "as_fast_as_possible"] as const;
type SpeedMode = (typeof SPEED_MODES)[number];
const GROUPS: [string, string][] = [
  ["assistance", "Assistance"],
  ["scoring", "Functional-ability scoring"],
  ["protocol", "Protocol"],
  ["simulation", "Simulated device and sensors"],
];

export function NewSessionPage() {
  const patientId = Number(useParams().id);
  const navigate = useNavigate();
  const protocols = useProtocols();
  const patientQuery = usePatient(patientId);
  const options = protocols.data ?? null;
  const patient = patientQuery.data ?? null;
  const [task, setTask] = useState<Task>("table_to_mouth");
  const [controller, setController] = useState<Controller>("fasf_aan");
  const [values, setValues] = useState<Values>({});
  const [errors, setErrors] = useState<Record<string, string | null>>({});
  const [trials, setTrials] = useState("10");
  // the patient's own simulated profile when the task's device offers it; else none until the
  // therapist chooses (never a silent default of another patient's profile)
  const [profile, setProfile] = useState<CohortId | "">("");
  const [otherProfileConfirmed, setOtherProfileConfirmed] = useState(false);
  const [speedMode, setSpeedMode] = useState<SpeedMode>("realtime");
  const [factor, setFactor] = useState("10");
  const [seed, setSeed] = useState("0");
  const [serverError, setServerError] = useState<string | null>(null);
  const loadError = protocols.error?.message ?? patientQuery.error?.message ?? null;
  const [busy, setBusy] = useState(false);

  const option = useMemo(() => options?.find((o) => o.task === task) ?? null, [options, task]);
  // each setting as a person reads it (degrees, not radians); sent back in the API's units
  const fields = useMemo(() => option?.fields.map(shownField) ?? [], [option]);
  // the patient's severity (latest ARAT, else latest session) suggests a preset of the papers'
  const glance = usePatientProgress(patientId).data?.glance ?? null;
  const suggested = option?.presets.find((p) => p.severity === glance?.severity) ?? null;
  const [preset, setPreset] = useState<Preset | null>(null);
  const [presetEdited, setPresetEdited] = useState(false);

  // what the form filled in itself, and the exact value behind it (a rounded text of a
  // converted unit is sent as the exact value while it is left unchanged)
  const filled = useRef<Record<string, { text: string | boolean | string[]; value: unknown }>>({});

  function applyPreset(p: Preset, base: Values) {
    const v: Values = { ...base };
    for (const [name, value] of Object.entries(p.values)) {
      const f = fields.find((x) => x.name === name);
      if (f) {
        v[name] = presetText(f, value);
        filled.current[name] = { text: v[name], value };
      }
    }
    setValues(v);
    setPreset(p);
    setPresetEdited(false);
  }

  // a task chosen (or the form opened): its settings from their defaults
  // biome-ignore lint/correctness/useExhaustiveDependencies: the fields follow the task's option
  useEffect(() => {
    if (!option) return;
    const v: Values = {};
    filled.current = {};
    for (const f of fields) {
      v[f.name] = initialText(f);
      if (f.display_factor !== 1) filled.current[f.name] = { text: v[f.name], value: storedValue(f, f.default) };
    }
    setValues(v);
    setPreset(null);
    setErrors({});
    setTrials(String(option.trials_default));
  }, [option]);
  useEffect(() => {
    if (option && !option.controllers.some((c) => c.name === controller)) setController(option.controllers[0].name);
  }, [option, controller]);

  // the suggested preset, once per task, when the form opens (named, and the therapist may change it)
  const [suggestedApplied, setSuggestedApplied] = useState<string | null>(null);
  // biome-ignore lint/correctness/useExhaustiveDependencies: applied once per task, on the form's values
  useEffect(() => {
    if (!suggested || !option || suggestedApplied === option.task || Object.keys(values).length === 0) return;
    setSuggestedApplied(option.task);
    applyPreset(suggested, values);
  }, [suggested, option, values, suggestedApplied]);

  const own = patient?.sim_profile ?? null;
  const offersOwn = Boolean(option && own && option.profiles.some((p) => p.id === own));
  useEffect(() => {
    if (!option || !patient) return;
    setProfile(offersOwn && own ? own : "");
    setOtherProfileConfirmed(false);
  }, [option, patient, own, offersOwn]);
  const otherProfile = Boolean(profile && own && profile !== own);

  function change(name: string, v: string | boolean | string[]) {
    setValues({ ...values, [name]: v });
    if (preset && name in preset.values) setPresetEdited(true);
    const f = fields.find((x) => x.name === name);
    if (f) setErrors({ ...errors, [name]: parseParam(f, v).error });
  }

  async function submit(e: { preventDefault: () => void }, start: boolean) {
    e.preventDefault();
    if (!option) return;
    const params: Record<string, unknown> = {};
    const found: Record<string, string | null> = {};
    for (const f of fields) {
      const p = parseParam(f, values[f.name]);
      found[f.name] = p.error;
      const auto = filled.current[f.name];
      params[f.name] = auto && auto.text === values[f.name] && !p.error ? auto.value : storedValue(f, p.value);
    }
    const n = Number(trials);
    if (!Number.isInteger(n) || n < option.trials_min || n > option.trials_max)
      found.trials = `The number of ${option.result_noun}s must be a whole number from ${option.trials_min} to ${option.trials_max}`;
    const fx = Number(factor);
    if (speedMode === "factor" && !(Number.isFinite(fx) && fx >= 0.1 && fx <= 1000))
      found.speed = "The speed factor must be from 0.1 to 1000";
    const sd = Number(seed);
    if (!Number.isInteger(sd) || sd < 0) found.seed = "The seed must be a whole number ≥ 0";
    if (!profile) found.profile = "Choose the simulated profile (virtual patient) for this session";
    else if (otherProfile && !otherProfileConfirmed)
      found["profile-confirm"] =
        `Confirm that this session runs with ${profile}, not ${own}, the patient's own profile`;
    setErrors(found);
    setServerError(null);
    const first = Object.entries(found).find(([, m]) => m);
    if (first) {
      const el = document.getElementById(first[0] in values ? `param-${first[0]}` : first[0]);
      el?.closest("details")?.setAttribute("open", ""); // a research setting: show it first
      el?.focus();
      return;
    }
    setBusy(true);
    const speed = speedMode === "factor" ? fx : speedMode;
    const r = await api.POST("/api/v1/sessions", {
      body: {
        patient_id: patientId,
        device: option.device,
        task: option.task,
        controller,
        params,
        trials: n,
        speed,
        sim_profile: profile || null,
        seed: sd,
      },
    });
    if (!r.data) {
      setBusy(false);
      setServerError(errorMessage(r.error, "The session could not be created"));
      return;
    }
    if (start) {
      const s = await api.POST("/api/v1/sessions/{session_id}/start", { params: { path: { session_id: r.data.id } } });
      if (s.error) {
        setBusy(false);
        setServerError(`Created as session ${r.data.id}, but it could not start: ${errorMessage(s.error)}`);
        return;
      }
    }
    navigate(`/sessions/${r.data.id}/live`);
  }

  if (loadError)
    return (
      <p className="error" role="alert">
        {loadError}
      </p>
    );
  if (!options || !option || !patient)
    return (
      <p role="status" className="muted">
        Loading session options…
      </p>
    );
  const advanced = fields.filter((f) => f.level === "advanced");
  const inputs = (fs: typeof fields) => (
    <div className="grid-form">
      {fs.map((f) => (
        <ParamInput
          key={f.name}
          field={f}
          value={values[f.name] ?? ""}
          error={errors[f.name] ?? null}
          onChange={(v) => change(f.name, v)}
        />
      ))}
    </div>
  );
  const presetChooser = option.presets.length ? (
    <div className="presets" data-testid="presets">
      <p className="hint" id="preset-hint">
        {suggested && glance?.severity
          ? `Suggested for ${patient.display_name}: ${suggested.label.toLowerCase()} (${glance.severity_basis ?? "their latest results"}).`
          : `${patient.display_name} has no ARAT or session yet to suggest a starting point: choose one.`}
      </p>
      <fieldset className="preset-choice" aria-describedby="preset-hint">
        <legend>Starting point by severity</legend>
        {option.presets.map((p) => (
          <label key={p.severity} className="check">
            <input
              type="radio"
              name="preset"
              checked={preset?.severity === p.severity}
              onChange={() => applyPreset(p, values)}
            />{" "}
            {p.label}
            {p === suggested ? " (suggested)" : ""}
          </label>
        ))}
      </fieldset>
      {preset ? (
        <p className="notice" role="status" data-testid="preset-applied">
          {presetEdited
            ? `Started from the ${SEVERITY_WORDS[preset.severity]} preset, then changed: `
            : `${preset.label} preset: `}
          {preset.summary}
        </p>
      ) : null}
      {preset ? (
        <details className="source">
          <summary>Source of the preset</summary>
          {preset.source}
        </details>
      ) : null}
    </div>
  ) : null;
  return (
    <>
      <h1>
        New session{" "}
        <span className="muted">
          for {patient.display_name} (MRN {patient.mrn})
        </span>
      </h1>
      <form onSubmit={(e) => submit(e, true)} noValidate aria-label="New session">
        <fieldset className="grid-form">
          <legend>Task and device</legend>
          <div className="field">
            <label htmlFor="task">Task</label>
            <select
              id="task"
              value={task}
              onChange={(e) => setTask(options.find((o) => o.task === e.target.value)?.task ?? task)}
            >
              {options.map((o) => (
                <option key={o.task} value={o.task}>
                  {o.label}
                </option>
              ))}
            </select>
            <p className="hint">
              {option.description} Device: {option.device_label}.
            </p>
          </div>
          {/* a whole row: a controller's name says what it does and is never cut off */}
          <div className="field wide">
            <label htmlFor="controller">Controller</label>
            <select
              id="controller"
              value={controller}
              onChange={(e) =>
                setController(option.controllers.find((c) => c.name === e.target.value)?.name ?? controller)
              }
            >
              {option.controllers.map((c) => (
                <option key={c.name} value={c.name}>
                  {c.label}
                </option>
              ))}
            </select>
          </div>
          <div className={`field wide ${errors.profile || errors["profile-confirm"] ? "invalid" : ""}`}>
            <label htmlFor="profile">Simulated profile</label>
            <select
              id="profile"
              value={profile}
              onChange={(e) => {
                setProfile(option.profiles.find((p) => p.id === e.target.value)?.id ?? "");
                setOtherProfileConfirmed(false);
              }}
              aria-invalid={Boolean(errors.profile)}
              aria-describedby="profile-hint"
            >
              {!profile ? <option value="">Choose…</option> : null}
              {option.profiles.map((p) => (
                <option key={p.id} value={p.id}>
                  {p.id}
                  {p.id === own ? " (this patient's profile)" : ""} — {profileWords(p)}
                </option>
              ))}
            </select>
            <p className="hint" id="profile-hint">
              {own
                ? offersOwn
                  ? `The virtual patient that stands in for ${patient.display_name} in the simulated device: ${own}.`
                  : `${patient.display_name}'s profile, ${own}, is not one the ${option.device_label.toLowerCase()} offers: choose one for this session.`
                : `${patient.display_name} has no simulated profile yet (set it on the patient's record): choose one for this session.`}
            </p>
            {errors.profile ? (
              <p className="error" role="alert">
                {errors.profile}
              </p>
            ) : null}
            {otherProfile ? (
              <div className="warning" role="alert" data-testid="profile-warning">
                <p>
                  This is not {patient.display_name}'s profile: the session will simulate {profile}, not {own}.
                </p>
                <label className="check">
                  <input
                    id="profile-confirm"
                    type="checkbox"
                    checked={otherProfileConfirmed}
                    onChange={(e) => setOtherProfileConfirmed(e.target.checked)}
                  />{" "}
                  Run this session with {profile} anyway
                </label>
                {errors["profile-confirm"] ? <p className="error">{errors["profile-confirm"]}</p> : null}
              </div>
            ) : null}
          </div>
          <div className={`field ${errors.trials ? "invalid" : ""}`}>
            <label htmlFor="trials">Number of {option.result_noun}s</label>
            <input
              id="trials"
              inputMode="numeric"
              value={trials}
              onChange={(e) => setTrials(e.target.value)}
              aria-invalid={Boolean(errors.trials)}
              aria-describedby="trials-hint"
            />
            <p className="hint" id="trials-hint">
              {option.trials_help}
            </p>
            {errors.trials ? (
              <p className="error" role="alert">
                {errors.trials}
              </p>
            ) : null}
          </div>
        </fieldset>
        {GROUPS.map(([g, title]) => {
          const fs = fields.filter((f) => f.group === g && f.level === "clinical");
          if (!fs.length) return null;
          return (
            <fieldset key={g}>
              <legend>{title}</legend>
              {g === "assistance" ? presetChooser : null}
              {inputs(fs)}
            </fieldset>
          );
        })}
        <details data-testid="research-settings">
          <summary>
            Advanced settings (the simulation, and {advanced.length} research settings: the papers' values, changed only
            for a study)
          </summary>
          <fieldset className="grid-form">
            <legend>Running the simulation</legend>
            <div className={`field ${errors.speed ? "invalid" : ""}`}>
              <label htmlFor="speed">Speed</label>
              <select
                id="speed"
                value={speedMode}
                onChange={(e) => setSpeedMode(SPEED_MODES.find((m) => m === e.target.value) ?? speedMode)}
              >
                <option value="realtime">Real time</option>
                <option value="factor">Faster than real time (factor)</option>
                <option value="as_fast_as_possible">As fast as possible</option>
              </select>
              {speedMode === "factor" ? (
                <>
                  <label htmlFor="factor">
                    Speed factor <span className="unit">(× real time)</span>
                  </label>
                  <input
                    id="factor"
                    inputMode="decimal"
                    value={factor}
                    onChange={(e) => setFactor(e.target.value)}
                    aria-invalid={Boolean(errors.speed)}
                  />
                </>
              ) : null}
              {errors.speed ? (
                <p className="error" role="alert">
                  {errors.speed}
                </p>
              ) : null}
            </div>
            <div className={`field ${errors.seed ? "invalid" : ""}`}>
              <label htmlFor="seed">Random seed</label>
              <input id="seed" inputMode="numeric" value={seed} onChange={(e) => setSeed(e.target.value)} />
              <p className="hint">The same seed plays the same session again.</p>
              {errors.seed ? (
                <p className="error" role="alert">
                  {errors.seed}
                </p>
              ) : null}
            </div>
          </fieldset>
          {GROUPS.map(([g, title]) => {
            const fs = advanced.filter((f) => f.group === g);
            return fs.length ? (
              <fieldset key={g}>
                <legend>{title}</legend>
                {inputs(fs)}
              </fieldset>
            ) : null;
          })}
        </details>
        {serverError ? (
          <p className="error" role="alert" data-testid="server-error">
            {serverError}
          </p>
        ) : null}
        <div className="actions">
          <button type="submit" disabled={busy}>
            {busy ? "Starting…" : "Create and start"}
          </button>
          <button type="button" className="secondary" disabled={busy} onClick={(e) => submit(e, false)}>
            Create only
          </button>
          <button type="button" className="secondary" onClick={() => navigate(`/patients/${patientId}`)}>
            Cancel
          </button>
        </div>
      </form>
    </>
  );
}
