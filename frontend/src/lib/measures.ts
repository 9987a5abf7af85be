// A device's result measures as the API declares them (GET /devices): label, unit, format and
// level. The results pages render each device's own measures from these, never a fixed list.
import type { Device, Measure, Trial } from "../api/client";

/** The value of a measure of a trial (its device's field), or null. */
export function value(t: Trial, name: string): unknown {
  // a measure is named at run time (the registry's), so it is looked up among the trial's own fields
  const found = Object.entries(t).find(([k]) => k === name);
  return found?.[1] ?? null;
}

export function numberOf(t: Trial, name: string): number | null {
  const v = value(t, name);
  return typeof v === "number" && Number.isFinite(v) ? v : null;
}

/** A value in the measure's declared format: ".2f" → 2 decimals, "d" integer, "b" yes/no. */
export function formatted(v: unknown, m: Measure): string {
  if (v == null) return "—";
  if (m.fmt === "b") return v ? "yes" : "no";
  if (m.fmt === "s") return m.words[String(v)] ?? String(v).replaceAll("_", " ");
  if (typeof v !== "number" || !Number.isFinite(v)) return "—";
  if (m.fmt === "d") return String(Math.round(v));
  const digits = /^\.(\d+)f$/.exec(m.fmt);
  return v.toFixed(digits ? Number(digits[1]) : 2);
}

/** ``Lap time (s)``; a measure without a unit keeps its label. */
export function heading(m: Measure): string {
  return m.unit ? `${m.label} (${m.unit})` : m.label;
}

export function measure(d: Device, name: string | null | undefined): Measure | null {
  return d.measures.find((m) => m.name === name) ?? null;
}

/** "Trial", "Lap": what one result of the device is called, capitalised. */
export function noun(d: Device | null | undefined): string {
  const n = d?.result_noun ?? "trial";
  return n.charAt(0).toUpperCase() + n.slice(1);
}

/** A score declared on a 0-N scale ("0-4"): its unit is the range. */
export function isScale(unit: string): boolean {
  return /^\d+-\d+$/.test(unit);
}

/** The declared scale of a score ("0-4" → [0, 4]); a quantity (a distance, a force) from 0. */
export function range(m: Measure, values: (number | null)[]): [number, number] {
  const scale = /^(\d+)-(\d+)$/.exec(m.unit);
  if (scale) return [Number(scale[1]), Number(scale[2])];
  const top = Math.max(0, ...values.filter((v): v is number => v !== null));
  return [0, top > 0 ? top * 1.1 : 1];
}

/** What a measure means, in a line: "Functional ability (0-4): 0: could not do the task; ...". */
export function explained(m: Measure): string {
  return `${heading(m)}: ${m.help}`;
}

/** A measure's help text: its meaning, then where it comes from in the papers. */
export function helpText(m: Measure): string {
  return m.source ? `${m.help} Source: ${m.source}.` : m.help;
}

/** The assistance axis, honest: from 0 to the most the device could give (the session's maximum,
 * or the device's limit), or higher if a value is (a share: 0-100 %). */
export function assistRange(limit: number | null, values: (number | null)[]): [number, number] {
  const top = Math.max(0, ...values.filter((v): v is number => v !== null));
  const max = limit && limit > 0 ? limit : top > 0 ? top * 1.05 : 1;
  return [0, Math.max(max, top)];
}
