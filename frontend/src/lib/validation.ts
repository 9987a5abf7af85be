// Form validation, the same rules as the API's (the API checks again on submit).
import type { ParamField, Schemas } from "../api/client";
import { bound } from "./format";

export type Parsed = { value: unknown; error: string | null };

/** A field's bounds in words, as a therapist reads them: "more than 0 and at most 10 N·m". */
export function rangeInWords(f: ParamField): string {
  const unit = f.unit ? ` ${f.unit}` : "";
  const lo = f.minimum != null ? `${f.exclusive_minimum ? "more than" : "at least"} ${bound(f.minimum)}` : "";
  const hi = f.maximum != null ? `${f.exclusive_maximum ? "less than" : "at most"} ${bound(f.maximum)}` : "";
  const both = [lo, hi].filter(Boolean).join(" and ");
  return both ? `${both}${unit}` : "";
}

/** A number as a person types it: "2.5", " 2.5 ", or with a decimal comma "2,5"; NaN otherwise. */
export function typedNumber(text: string): number {
  const t = text.trim();
  if (t === "") return Number.NaN;
  return Number(/^[+-]?\d+,\d+$/.test(t) ? t.replace(",", ".") : t);
}

export function checkNumber(f: ParamField, x: number): string | null {
  if (!Number.isFinite(x)) return `${f.label} must be a number`;
  if (f.kind === "integer" && !Number.isInteger(x)) return `${f.label} must be a whole number`;
  const lo = f.minimum;
  const hi = f.maximum;
  const below = lo != null && (f.exclusive_minimum ? x <= lo : x < lo);
  const above = hi != null && (f.exclusive_maximum ? x >= hi : x > hi);
  if (below || above) return `${f.label} must be ${rangeInWords(f)}: ${bound(x)} is ${below ? "too low" : "too high"}`;
  return null;
}

/** Parse the text of one parameter field: its value for the API, or a message. */
export function parseParam(f: ParamField, raw: string | boolean | string[]): Parsed {
  if (f.kind === "boolean") return { value: Boolean(raw), error: null };
  if (f.kind === "choice") {
    const v = String(raw);
    return f.choices.includes(v)
      ? { value: v, error: null }
      : { value: v, error: `${f.label} must be one of ${f.choices.join(", ")}` };
  }
  if (f.kind === "choices") {
    const list = Array.isArray(raw) ? raw : [];
    if (list.length === 0)
      return f.nullable ? { value: null, error: null } : { value: [], error: `${f.label} needs at least one value` };
    const bad = list.find((v) => !f.choices.includes(v));
    return bad
      ? { value: list, error: `${f.label}: ${bad} is not one of ${f.choices.join(", ")}` }
      : { value: list, error: null };
  }
  const text = String(raw).trim();
  if (text === "") {
    return f.nullable ? { value: null, error: null } : { value: null, error: `${f.label} is required` };
  }
  if (f.kind === "numbers") {
    const parts = text.split(/[\s,;]+/).filter(Boolean);
    const values = parts.map(Number);
    if (f.length != null && values.length !== f.length) {
      return { value: values, error: `${f.label} needs ${f.length} values (one per phase), got ${values.length}` };
    }
    for (const x of values) {
      const e = checkNumber(f, x);
      if (e) return { value: values, error: e };
    }
    return { value: values, error: null };
  }
  const x = typedNumber(text);
  return { value: x, error: checkNumber(f, x) };
}

const scaled = (x: number, k: number) => Number((x * k).toPrecision(12));
/** A value (a number or a list of them) in the shown unit; anything else as it is. */
const scaledValue = (v: unknown, k: number): unknown =>
  typeof v === "number" ? scaled(v, k) : Array.isArray(v) ? v.map((x) => scaled(Number(x), k)) : v;

/** A parameter as a person reads it (degrees for radians, as the API declares): its unit, bounds
 * and default in the shown unit. The form works in these; `storedValue` turns a value back. */
export function shownField(f: ParamField): ParamField {
  const k = f.display_factor;
  if (k === 1) return f;
  return {
    ...f,
    unit: f.display_unit,
    minimum: f.minimum == null ? null : scaled(f.minimum, k),
    maximum: f.maximum == null ? null : scaled(f.maximum, k),
    default: scaledValue(f.default, k),
  };
}

/** A value of the shown field in the API's unit (radians for degrees). */
export function storedValue(f: ParamField, v: unknown): unknown {
  const k = f.display_factor;
  if (k === 1 || v == null) return v;
  const back = (x: number) => Number((x / k).toPrecision(15));
  if (typeof v === "number") return back(v);
  if (Array.isArray(v)) return v.map((x) => (typeof x === "number" ? back(x) : x));
  return v;
}

/** A preset's value (the API's unit) as the text of a shown field (`shownField`'s). */
export function presetText(shown: ParamField, v: unknown): string | boolean | string[] {
  return initialText({ ...shown, default: scaledValue(v, shown.display_factor) });
}

/** The form's text for a default value. */
export function initialText(f: ParamField): string | boolean | string[] {
  const d: unknown = f.default;
  if (f.kind === "boolean") return Boolean(d);
  if (f.kind === "choices") return Array.isArray(d) ? d.map(String) : [];
  if (d == null) return "";
  // a value converted for people (radians shown in degrees) reads to 4 significant digits;
  // the form sends the exact value while its text is left as filled in (`filledValue`)
  const round = (x: unknown) =>
    f.display_factor !== 1 && typeof x === "number" ? String(Number(x.toPrecision(4))) : String(x);
  if (Array.isArray(d)) return d.map(round).join(", ");
  return round(d);
}

type PatientCreate = Schemas["PatientCreate"];
/** The choices the API takes (its generated types check each list is exactly theirs). */
export const SEXES = ["female", "male", "other", "unknown"] as const satisfies readonly PatientCreate["sex"][];
export const SIDES = ["left", "right", "both"] as const satisfies readonly PatientCreate["affected_side"][];

/** The typed choice a form's text names, or undefined. */
export function oneOf<T extends string>(options: readonly T[], value: string): T | undefined {
  return options.find((o) => o === value);
}

export type PatientForm = {
  mrn: string;
  display_name: string;
  birth_year: string;
  sex: string;
  weight_kg: string;
  height_cm: string;
  affected_side: string;
  diagnosis: string;
  onset_months: string;
  therapist_id: string;
  sim_profile: string;
};

export const emptyPatient: PatientForm = {
  mrn: "",
  display_name: "",
  birth_year: "",
  sex: "",
  weight_kg: "",
  height_cm: "",
  affected_side: "",
  diagnosis: "",
  onset_months: "0",
  therapist_id: "",
  sim_profile: "",
};

function numberIn(text: string, lo: number, hi: number, label: string, unit: string, integer = false): string | null {
  if (text.trim() === "") return `${label} is required`;
  const x = typedNumber(text);
  if (!Number.isFinite(x)) return `${label} must be a number`;
  if (integer && !Number.isInteger(x)) return `${label} must be a whole number`;
  if (x < lo || x > hi) return `${label} must be from ${lo} to ${hi}${unit ? ` ${unit}` : ""}`;
  return null;
}

/** Messages per field of the patient form (empty when it can be sent); the API's ranges. */
export function validatePatient(p: PatientForm, now: Date = new Date()): Partial<Record<keyof PatientForm, string>> {
  const e: Partial<Record<keyof PatientForm, string>> = {};
  const mrn = p.mrn.trim();
  if (mrn.length < 3 || mrn.length > 64) e.mrn = "MRN must be 3 to 64 characters";
  else if (!/^[A-Za-z0-9][A-Za-z0-9\-_/.]*$/.test(mrn))
    e.mrn = "MRN may hold letters, digits and - _ / . only, starting with a letter or digit";
  if (!p.display_name.trim()) e.display_name = "Name or initials are required";
  else if (p.display_name.length > 200) e.display_name = "Name is at most 200 characters";
  const by = numberIn(p.birth_year, 1900, now.getFullYear(), "Birth year", "", true);
  if (by) e.birth_year = by;
  if (!oneOf(SEXES, p.sex)) e.sex = "Choose the sex";
  const w = numberIn(p.weight_kg, 20, 300, "Weight", "kg");
  if (w) e.weight_kg = w;
  const h = numberIn(p.height_cm, 100, 230, "Height", "cm");
  if (h) e.height_cm = h;
  if (!oneOf(SIDES, p.affected_side)) e.affected_side = "Choose the affected side";
  if (p.diagnosis.length > 2000) e.diagnosis = "Diagnosis is at most 2000 characters";
  const o = numberIn(p.onset_months, 0, 600, "Time since onset", "months", true);
  if (o) e.onset_months = o;
  return e;
}
