// The settings a therapist may change during a session, for the trials still to come (the
// maximum assistance): declared by the device (`between_trials`), checked here with the same
// rule as the session form and again by the server, taken by the control loop between trials.
import { useQueryClient } from "@tanstack/react-query";
import { type FormEvent, useState } from "react";
import { api, errorMessage, type ParamField, type Session, type SessionChange } from "../api/client";
import { bound, dateTime } from "../lib/format";
import { keys, useProtocols, useSessionChanges } from "../lib/queries";
import { parseParam, shownField, storedValue } from "../lib/validation";

/** The value in force now: the last change the loop took, else the session's own. */
export function inForce(name: string, session: Session, changes: SessionChange[]): number | null {
  const taken = changes.filter((c) => c.name === name && c.status === "applied");
  if (taken.length) return taken[taken.length - 1].new_value;
  const v = session.params[name];
  return typeof v === "number" ? v : null;
}

function ChangeForm({ field, session, changes }: { field: ParamField; session: Session; changes: SessionChange[] }) {
  const shown = shownField(field);
  const id = `change-${field.name}`;
  const client = useQueryClient();
  const [text, setText] = useState("");
  const [error, setError] = useState<string | null>(null);
  const [sending, setSending] = useState(false);
  const now = inForce(field.name, session, changes);
  const waiting = changes.filter((c) => c.name === field.name && c.status === "asked");
  const unit = shown.unit ? ` ${shown.unit}` : "";
  const range = [
    shown.minimum != null ? `${shown.exclusive_minimum ? "more than" : "at least"} ${bound(shown.minimum)}` : "",
    shown.maximum != null ? `${shown.exclusive_maximum ? "less than" : "at most"} ${bound(shown.maximum)}${unit}` : "",
  ]
    .filter(Boolean)
    .join(", ");

  const submit = async (e: FormEvent) => {
    e.preventDefault();
    const parsed = parseParam(shown, text);
    if (parsed.error) {
      setError(parsed.error);
      document.getElementById(id)?.focus();
      return;
    }
    setSending(true);
    setError(null);
    const r = await api.POST("/api/v1/sessions/{session_id}/changes", {
      params: { path: { session_id: session.id } },
      body: { name: field.name, value: Number(storedValue(field, parsed.value)) },
    });
    setSending(false);
    if (r.error) {
      setError(errorMessage(r.error, "The change was not made"));
      return;
    }
    setText("");
    await client.invalidateQueries({ queryKey: keys.changes(session.id) });
  };

  return (
    <form className="change-form" onSubmit={submit} noValidate>
      <label htmlFor={id}>
        {shown.label}
        {unit ? <span className="unit"> ({shown.unit})</span> : null}
      </label>
      <div className="inline">
        <input
          id={id}
          inputMode="decimal"
          value={text}
          placeholder={now != null ? String(now) : ""}
          onChange={(e) => setText(e.target.value)}
          aria-invalid={error ? true : undefined}
          aria-describedby={error ? `${id}-hint ${id}-error` : `${id}-hint`}
          data-testid={id}
        />
        <button type="submit" disabled={sending}>
          Change
        </button>
      </div>
      <p id={`${id}-hint`} className="hint">
        Now {now != null ? `${bound(now)}${unit}` : "the session's setting"}. A change holds for the trials still to
        come, from the end of the trial under way{range ? ` (${range})` : ""}.
      </p>
      {waiting.length ? (
        <p className="notice" role="status" data-testid="change-waiting">
          {waiting[waiting.length - 1].words}.
        </p>
      ) : null}
      {error ? (
        <p id={`${id}-error`} className="error" role="alert">
          {error}
        </p>
      ) : null}
    </form>
  );
}

/** The list of the session's changes, in words (who, when, from which trial). */
export function ChangesList({ changes }: { changes: SessionChange[] }) {
  if (!changes.length) return null;
  return (
    <ul className="changes" data-testid="changes">
      {changes.map((c) => (
        <li key={c.id}>
          {c.label}: {c.words} — {c.requested_by}, {dateTime(c.requested_at)}
        </li>
      ))}
    </ul>
  );
}

/** The live page's section: the settings that may change between trials, while the session
 * runs or is paused; once it has ended, what was changed. */
export function BetweenTrials({ session, status }: { session: Session; status: string }) {
  const active = status === "running" || status === "paused";
  const fields =
    useProtocols()
      .data?.find((o) => o.task === session.task)
      ?.fields.filter((p) => p.between_trials) ?? [];
  const changes = useSessionChanges(session.id).data ?? [];
  // before the session starts its settings are the form's; a device with none shows nothing
  if (!fields.length || status === "configured") return null;
  return (
    <section className="between-trials" aria-labelledby="between-trials-h" data-testid="between-trials">
      <h2 id="between-trials-h">For the trials still to come</h2>
      {active ? (
        fields.map((f) => <ChangeForm key={f.name} field={f} session={session} changes={changes} />)
      ) : (
        <p className="muted">The session has ended: its settings no longer change.</p>
      )}
      <ChangesList changes={changes} />
    </section>
  );
}
