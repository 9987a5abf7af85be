// One controller/protocol parameter: its input, unit, default and a plain-words explanation.
import type { ReactNode } from "react";
import type { ParamField } from "../api/client";
import { bound } from "../lib/format";
import { rangeInWords } from "../lib/validation";

/** A choice's words longer than this (characters) do not fit a third of the form's width. */
const LONG_CHOICE = 28;

/** A default as a person reads it: 4 significant digits (0.698131700798 -> 0.6981). */
const shownDefault = (v: unknown): string =>
  typeof v === "number" ? bound(v) : Array.isArray(v) ? v.map(shownDefault).join(", ") : String(v);

type Props = {
  field: ParamField;
  value: string | boolean | string[];
  error: string | null;
  onChange: (v: string | boolean | string[]) => void;
};

export function ParamInput({ field: f, value, error, onChange }: Props) {
  const id = `param-${f.name}`;
  const hint = `${id}-hint`;
  const def =
    f.default == null
      ? "the task's own"
      : f.kind === "boolean"
        ? f.default
          ? "on"
          : "off"
        : f.kind === "choice" && typeof f.default === "string"
          ? (f.choice_words[f.default] ?? f.default.replaceAll("_", " ")).toLowerCase()
          : shownDefault(f.default);
  const describedBy = error ? `${hint} ${id}-error` : hint;
  let input: ReactNode;
  if (f.kind === "boolean") {
    input = (
      <input
        id={id}
        name={f.name}
        type="checkbox"
        checked={Boolean(value)}
        onChange={(e) => onChange(e.target.checked)}
        aria-describedby={describedBy}
      />
    );
  } else if (f.kind === "choice") {
    input = (
      <select
        id={id}
        name={f.name}
        value={String(value)}
        onChange={(e) => onChange(e.target.value)}
        aria-describedby={describedBy}
        aria-invalid={Boolean(error)}
      >
        {f.choices.map((c) => (
          <option key={c} value={c}>
            {f.choice_words[c] ?? c.replaceAll("_", " ")}
          </option>
        ))}
      </select>
    );
  } else if (f.kind === "choices") {
    const list = Array.isArray(value) ? value : [];
    input = (
      <input
        id={id}
        name={f.name}
        value={list.join(", ")}
        placeholder={f.choices.join(", ")}
        onChange={(e) => onChange(e.target.value.split(/[\s,;]+/).filter(Boolean))}
        aria-describedby={describedBy}
        aria-invalid={Boolean(error)}
      />
    );
  } else {
    input = (
      <input
        id={id}
        name={f.name}
        inputMode={f.kind === "integer" ? "numeric" : "decimal"}
        value={String(value)}
        placeholder={f.nullable ? "task default" : undefined}
        onChange={(e) => onChange(e.target.value)}
        aria-describedby={describedBy}
        aria-invalid={Boolean(error)}
      />
    );
  }
  const range = rangeInWords(f);
  // a choice whose words are long takes a whole row: its selected words are never cut off
  const wide =
    f.kind === "choice" && f.choices.some((c) => (f.choice_words[c] ?? c).length > LONG_CHOICE) ? " wide" : "";
  return (
    <div className={`field param${wide} ${error ? "invalid" : ""}`} data-testid={id}>
      <label htmlFor={id}>
        {f.label}
        {f.extension ? (
          <span className="badge extension" title="This project's own addition, not a published method">
            beyond the papers
          </span>
        ) : null}
        {/* the unit is read beside the input; a screen reader hears it with the label */}
        {f.unit && f.kind !== "boolean" ? <span className="visually-hidden"> ({f.unit})</span> : null}
      </label>
      <div className="with-unit">
        {input}
        {f.unit && f.kind !== "boolean" ? (
          <span className="unit" aria-hidden="true">
            {f.unit}
          </span>
        ) : null}
      </div>
      <p className="hint" id={hint}>
        {f.help} Default{f.kind === "choice" ? ":" : ""} {def}
        {f.unit && f.default != null ? ` ${f.unit}` : ""}
        {range ? `; ${range}` : ""}.
      </p>
      {f.source ? (
        <details className="source">
          <summary>Source</summary>
          {f.source}
        </details>
      ) : null}
      {error ? (
        <p className="error" id={`${id}-error`} role="alert">
          {error}
        </p>
      ) : null}
    </div>
  );
}
