import { type FormEvent, useState } from "react";
import { useSearchParams } from "react-router-dom";
import { useAuth } from "../auth";

export function LoginPage() {
  const { login } = useAuth();
  const [params] = useSearchParams();
  const [email, setEmail] = useState("");
  const [password, setPassword] = useState("");
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);

  async function submit(e: FormEvent) {
    e.preventDefault();
    if (!email.trim() || !password) {
      setError("Enter your e-mail and password.");
      return;
    }
    setBusy(true);
    setError(null);
    try {
      setError(await login(email.trim(), password));
    } catch {
      setError("The service does not answer. Try again in a moment.");
    } finally {
      setBusy(false);
    }
  }

  return (
    <main className="login page">
      <h1>ReachAssist</h1>
      <p className="muted">Assist-as-needed arm rehabilitation</p>
      {params.get("expired") ? (
        <p className="notice" role="status">
          Your session expired. Log in again to go back to your page.
        </p>
      ) : null}
      <form onSubmit={submit} noValidate aria-label="Log in">
        <label htmlFor="email">E-mail</label>
        <input
          id="email"
          name="email"
          type="email"
          autoComplete="username"
          value={email}
          onChange={(e) => setEmail(e.target.value)}
          autoFocus
        />
        <label htmlFor="password">Password</label>
        <input
          id="password"
          name="password"
          type="password"
          autoComplete="current-password"
          value={password}
          onChange={(e) => setPassword(e.target.value)}
        />
        {error ? (
          <p className="error" role="alert" data-testid="login-error">
            {error}
          </p>
        ) : null}
        <button type="submit" disabled={busy}>
          {busy ? "Logging in…" : "Log in"}
        </button>
      </form>
    </main>
  );
}
