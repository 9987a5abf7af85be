// A user chooses their own password: at the first log-in after an admin set one (a new account,
// a reset), or whenever they wish. Every other device they are logged in on is logged out.
import { type FormEvent, useState } from "react";
import { useNavigate } from "react-router-dom";
import { api, errorMessage } from "../api/client";
import { nextPage, useAuth } from "../auth";

/** The server's rule (backend.core.security), said before the request is sent. */
export const MIN_PASSWORD_LENGTH = 10;

export function passwordProblem(password: string): string | null {
  if (password.length < MIN_PASSWORD_LENGTH)
    return `The new password needs at least ${MIN_PASSWORD_LENGTH} characters.`;
  if (/^\d+$/.test(password) || /^\p{L}+$/u.test(password))
    return "The new password must mix letters with digits or symbols.";
  return null;
}

export function ChangePasswordPage() {
  const { user, replaceToken } = useAuth();
  const navigate = useNavigate();
  const [current, setCurrent] = useState("");
  const [next, setNext] = useState("");
  const [again, setAgain] = useState("");
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  const forced = Boolean(user?.must_change_password);

  async function submit(e: FormEvent) {
    e.preventDefault();
    const problem = !current
      ? "Enter your current password."
      : (passwordProblem(next) ?? (next !== again ? "The two new passwords differ." : null));
    if (problem) {
      setError(problem);
      return;
    }
    setBusy(true);
    setError(null);
    const r = await api.POST("/api/v1/auth/password", { body: { current_password: current, new_password: next } });
    setBusy(false);
    if (!r.data) {
      setError(errorMessage(r.error, "The password could not be changed"));
      return;
    }
    await replaceToken(r.data.access_token);
    navigate(nextPage(), { replace: true });
  }

  return (
    <section aria-labelledby="pw-title" className="narrow">
      <h1 id="pw-title">{forced ? "Choose your own password" : "Change password"}</h1>
      {forced ? (
        <p className="notice" role="status" data-testid="must-change">
          Your password was set by an administrator. Choose your own to go on; until then only the emergency stop works.
        </p>
      ) : null}
      <form onSubmit={submit} noValidate aria-label="Change password">
        <label htmlFor="pw-current">{forced ? "Password you were given" : "Current password"}</label>
        <input
          id="pw-current"
          type="password"
          autoComplete="current-password"
          value={current}
          onChange={(e) => setCurrent(e.target.value)}
          autoFocus
        />
        <label htmlFor="pw-new">New password</label>
        <input
          id="pw-new"
          type="password"
          autoComplete="new-password"
          aria-describedby="pw-rule"
          value={next}
          onChange={(e) => setNext(e.target.value)}
        />
        <p id="pw-rule" className="muted">
          At least {MIN_PASSWORD_LENGTH} characters, letters mixed with digits or symbols.
        </p>
        <label htmlFor="pw-again">New password again</label>
        <input
          id="pw-again"
          type="password"
          autoComplete="new-password"
          value={again}
          onChange={(e) => setAgain(e.target.value)}
        />
        {error ? (
          <p className="error" role="alert" data-testid="password-error">
            {error}
          </p>
        ) : null}
        <button type="submit" disabled={busy}>
          {busy ? "Saving…" : "Save the new password"}
        </button>
      </form>
      <p className="muted">Saving logs you out on every other computer.</p>
    </section>
  );
}
