// The settings a therapist may change during a session, for the trials still to come (the
// maximum assistance): declared by the device (`between_trials`), checked here with the same
// rule as the session form and again by the server, taken by the control loop between trials.
import { useQueryClient } from "@tanstack/react-query";
import { type FormEvent, useEffect, useRef, useState } from "react";
import { api, errorMessage, type ParamField, type Session, type SessionChange } from "../api/client";
import { bound, dateTime } from "../lib/format";
import { keys, useProtocols, useSessionChanges } from "../lib/queries";
import { parseParam, rangeInWords, shownField, storedValue } from "../lib/validation";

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
  const range = rangeInWords(shown);

  const input = useRef<HTMLInputElement>(null);
  const errorLine = useRef<HTMLParagraphElement>(null);
  // a message is shown beside the field it is about, in view, with the keyboard focus kept there
  useEffect(() => {
    if (error) errorLine.current?.scrollIntoView({ block: "nearest" });
  }, [error]);

  const submit = async (e: FormEvent) => {
    e.preventDefault();
    if (sending) return; // the button stays focusable while a change is sent: it ignores a second
    const parsed = parseParam(shown, text);
    if (parsed.error) {
      setError(parsed.error);
      input.current?.focus();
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
      input.current?.focus();
      return;
    }
    setText("");
    await client.invalidateQueries({ queryKey: keys.changes(session.id) });
  };

  return (
    <form className="change-form" onSubmit={submit} noValidate aria-busy={sending || undefined}>
      <label htmlFor={id}>
        {shown.label}
        {unit ? <span className="unit"> ({shown.unit})</span> : null}
      </label>
      <div className="inline">
        <input
          id={id}
          ref={input}
          inputMode="decimal"
          value={text}
          placeholder={now != null ? bound(now) : ""}
          onChange={(e) => setText(e.target.value)}
          aria-invalid={error ? true : undefined}
          aria-describedby={error ? `${id}-error ${id}-hint` : `${id}-hint`}
          data-testid={id}
        />
        <button type="submit" aria-disabled={sending || undefined}>
          {sending ? "Sending…" : "Change"}
        </button>
      </div>
      {error ? (
        <p id={`${id}-error`} ref={errorLine} className="error" role="alert">
          {error}
        </p>
      ) : null}
      <p id={`${id}-hint`} className="hint">
        Now {now != null ? `${bound(now)}${unit}` : "the session's setting"}. A change holds for the trials still to
        come, from the end of the trial under way{range ? ` (${range})` : ""}.
      </p>
      {waiting.length ? (
        <p className="notice" role="status" data-testid="change-waiting">
          {waiting[waiting.length - 1].words}.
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
