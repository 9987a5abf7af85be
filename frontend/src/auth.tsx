// Who is logged in. An expired token (any 401) sends the user to the login page and back to the
// page they were on afterwards.
import { createContext, type ReactNode, useCallback, useContext, useEffect, useState } from "react";
import { useNavigate } from "react-router-dom";
import { api, errorMessage, type Schemas, setExpiredListener, tokenStore } from "./api/client";
import { queryClient } from "./lib/queries";

type User = Schemas["UserPublic"];
type Auth = {
  user: User | null;
  loading: boolean;
  login: (email: string, password: string) => Promise<string | null>;
  logout: () => void;
  /** After a password change: the new token, and who the user now is. */
  replaceToken: (token: string) => Promise<void>;
};

const Ctx = createContext<Auth | null>(null);
const NEXT_KEY = "reachassist.next";

export function AuthProvider({ children }: { children: ReactNode }) {
  const [user, setUser] = useState<User | null>(null);
  const [loading, setLoading] = useState(Boolean(tokenStore.get()));
  const navigate = useNavigate();

  useEffect(() => {
    setExpiredListener(() => {
      setUser(null);
      const here = window.location.pathname + window.location.search;
      if (!here.startsWith("/login")) {
        sessionStorage.setItem(NEXT_KEY, here);
        navigate("/login?expired=1", { replace: true });
      }
    });
  }, [navigate]);

  useEffect(() => {
    if (!tokenStore.get()) return;
    api.GET("/api/v1/auth/me").then(({ data }) => {
      if (data) setUser(data);
      setLoading(false);
    });
  }, []);

  const login = useCallback(
    async (email: string, password: string) => {
      const body = new URLSearchParams({ username: email, password });
      const r = await fetch("/api/v1/auth/token", {
        method: "POST",
        headers: { "Content-Type": "application/x-www-form-urlencoded" },
        body,
      });
      const payload = await r.json().catch(() => undefined);
      if (!r.ok) {
        if (r.status === 401) return "Wrong e-mail or password.";
        return errorMessage(payload, `Log-in failed (${r.status})`);
      }
      queryClient.clear(); // nothing of another sign-in stays in the page's cache
      tokenStore.set(payload.access_token);
      const me = await api.GET("/api/v1/auth/me");
      if (!me.data) return "Logged in, but the account could not be read.";
      setUser(me.data);
      if (me.data.must_change_password) {
        // a password an admin set: the user chooses their own before anything else
        navigate("/password", { replace: true });
        return null;
      }
      navigate(nextPage(), { replace: true });
      return null;
    },
    [navigate],
  );

  const replaceToken = useCallback(async (token: string) => {
    tokenStore.set(token);
    const me = await api.GET("/api/v1/auth/me");
    if (me.data) setUser(me.data);
  }, []);

  const logout = useCallback(() => {
    // the server revokes the token (it answers 401 from then on); the page forgets it either way
    const t = tokenStore.get();
    if (t) {
      void fetch("/api/v1/auth/logout", {
        method: "POST",
        headers: { Authorization: `Bearer ${t}` },
      }).catch(() => undefined);
    }
    tokenStore.clear();
    queryClient.clear();
    setUser(null);
    navigate("/login", { replace: true });
  }, [navigate]);

  return <Ctx.Provider value={{ user, loading, login, logout, replaceToken }}>{children}</Ctx.Provider>;
}

export function useAuth(): Auth {
  const a = useContext(Ctx);
  if (!a) throw new Error("useAuth outside AuthProvider");
  return a;
}

export function rememberPage(path: string) {
  sessionStorage.setItem(NEXT_KEY, path);
}

/** The page the user was on before logging in (once), else the patients list. */
export function nextPage(): string {
  const next = sessionStorage.getItem(NEXT_KEY);
  sessionStorage.removeItem(NEXT_KEY);
  return next?.startsWith("/") && !next.startsWith("/password") ? next : "/patients";
}
