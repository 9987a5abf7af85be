// The emergency stop that cannot be lost: mounted once for the whole app, it polls the signed-in
// user's running or paused sessions (GET /sessions?active=true, every second, through the app's
// query library) and shows each at
// the top of every page with its own Emergency stop button. Esc and Ctrl+Shift+E e-stop them
// from any page, whatever has the focus: one listener on window and one on document, both in the
// capture phase (before any element can stop the event).
import { useQuery, useQueryClient } from "@tanstack/react-query";
import { useCallback, useEffect, useRef, useState } from "react";
import { Link, useLocation } from "react-router-dom";
import { api, errorMessage, type Session } from "../api/client";
import { useAuth } from "../auth";
import { STATUS_WORDS, TASK_WORDS } from "../lib/format";

export const POLL_MS = 1000;
/** the query of the signed-in user's running or paused sessions */
export const ACTIVE_KEY = ["sessions", "active"] as const;
export const ESTOP_KEYS = "Esc or Ctrl+Shift+E";

/** Escape, or Ctrl+Shift+E (by key or by physical key, whatever the keyboard layout). */
export function isEstopKey(e: Pick<KeyboardEvent, "key" | "code" | "ctrlKey" | "shiftKey">): boolean {
  if (e.key === "Escape" || e.key === "Esc") return true;
  return e.ctrlKey && e.shiftKey && (e.key.toLowerCase() === "e" || e.code === "KeyE");
}

async function activeSessions(): Promise<Session[] | null> {
  const r = await api.GET("/api/v1/sessions", { params: { query: { active: true } } });
  return r.data ?? null;
}

export function EmergencyBanner() {
  const { user } = useAuth();
  const { pathname } = useLocation();
  const loggedIn = user != null;
  // polled every second while signed in (and in a hidden tab too: a session runs on whatever
  // the page shows); a failed poll keeps the last list shown, and polling goes on
  const active = useQuery({
    queryKey: ACTIVE_KEY,
    queryFn: async () => {
      const list = await activeSessions();
      if (list === null) throw new Error("the active sessions could not be read");
      return list;
    },
    enabled: loggedIn,
    refetchInterval: POLL_MS,
    refetchIntervalInBackground: true,
    retry: false,
  });
  const sessions = loggedIn ? (active.data ?? []) : [];
  const client = useQueryClient();
  // a session that has left the active list (stopped, e-stopped, completed: here or anywhere)
  // is read again by every page that shows it: none keeps showing it as "Running"
  const activeIds = sessions.map((s) => s.id).join(",");
  const lastIds = useRef(activeIds);
  useEffect(() => {
    const before = lastIds.current.split(",").filter(Boolean);
    lastIds.current = activeIds;
    const now = new Set(activeIds.split(","));
    if (before.some((id) => !now.has(id)))
      void client.invalidateQueries({
        predicate: (q) => !(q.queryKey[0] === ACTIVE_KEY[0] && q.queryKey[1] === ACTIVE_KEY[1]),
      });
  }, [activeIds, client]);
  const shown = useRef<Session[]>([]); // what the key listener stops: what the banner shows
  shown.current = sessions;
  const [sent, setSent] = useState<ReadonlySet<number>>(new Set());
  const [announcement, setAnnouncement] = useState("");
  const [error, setError] = useState<string | null>(null);
  const clearAnnouncement = useRef<ReturnType<typeof setTimeout> | undefined>(undefined);

  // a session no longer shown is no longer "being stopped"
  useEffect(() => {
    setSent((old) => {
      const kept = [...old].filter((id) => sessions.some((s) => s.id === id));
      return kept.length === old.size ? old : new Set(kept);
    });
  }, [sessions]);

  // each new page polls at once
  const { refetch } = active;
  // biome-ignore lint/correctness/useExhaustiveDependencies: a new page polls again at once
  useEffect(() => {
    if (loggedIn) void refetch();
  }, [pathname, loggedIn, refetch]);

  const estop = useCallback(async (ids: number[]) => {
    if (ids.length === 0) return;
    setError(null);
    setSent((old) => new Set([...old, ...ids]));
    setAnnouncement(`Emergency stop sent: session ${ids.join(", ")}.`);
    clearTimeout(clearAnnouncement.current);
    clearAnnouncement.current = setTimeout(() => setAnnouncement(""), 10_000);
    const results = await Promise.all(
      ids.map((id) => api.POST("/api/v1/sessions/{session_id}/estop", { params: { path: { session_id: id } } })),
    );
    // a 409 is a session that ended meanwhile: stopped either way
    const failed = results.map((r, i) => ({ r, id: ids[i] })).filter(({ r }) => r.error && r.response.status !== 409);
    if (failed.length) {
      setError(
        failed.map(({ r, id }) => `Session ${id}: ${errorMessage(r.error, "the emergency stop failed")}`).join(" "),
      );
      setSent((old) => new Set([...old].filter((id) => !failed.some((f) => f.id === id))));
    }
  }, []);

  // the keys: every shown session at once, then any that started since the last poll
  useEffect(() => {
    if (!loggedIn) return;
    const seen = new WeakSet<Event>(); // the same event reaches window, then document
    const onKey = (e: KeyboardEvent) => {
      if (seen.has(e) || !isEstopKey(e)) return;
      seen.add(e);
      const ids = shown.current.map((s) => s.id);
      if (ids.length) e.preventDefault();
      void estop(ids);
      void activeSessions().then((list) => {
        const more = (list ?? []).map((s) => s.id).filter((id) => !ids.includes(id));
        void estop(more);
      });
    };
    window.addEventListener("keydown", onKey, true);
    document.addEventListener("keydown", onKey, true);
    return () => {
      window.removeEventListener("keydown", onKey, true);
      document.removeEventListener("keydown", onKey, true);
    };
  }, [loggedIn, estop]);

  useEffect(() => () => clearTimeout(clearAnnouncement.current), []);

  if (!loggedIn) return null;
  const several = sessions.length > 1;
  return (
    <>
      {sessions.length ? (
        <section className="estop-banner" aria-label="Active sessions: emergency stop" data-testid="estop-banner">
          <p className="estop-banner-keys">
            {several ? "Sessions running" : "Session running"}: {ESTOP_KEYS}{" "}
            {several ? "stops all of them" : "stops it"} from any page.
          </p>
          <ul>
            {sessions.map((s) => {
              const stopping = sent.has(s.id);
              return (
                <li key={s.id} data-testid="estop-banner-session" data-session-id={s.id}>
                  <button
                    type="button"
                    className="estop"
                    onClick={() => void estop([s.id])}
                    disabled={stopping}
                    aria-keyshortcuts="Escape Control+Shift+E"
                    aria-describedby={`estop-banner-what-${s.id}`}
                    data-testid="banner-estop"
                  >
                    Emergency stop <small>{several ? "(Esc: all)" : "(Esc)"}</small>
                  </button>
                  <span id={`estop-banner-what-${s.id}`} className="estop-banner-what">
                    <strong>{s.patient_display_name}</strong> <span className="muted">(MRN {s.patient_mrn})</span>
                    {" — "}
                    <Link to={`/sessions/${s.id}/live`}>Session {s.id}</Link>, {TASK_WORDS[s.task] ?? s.task}
                    {" — "}
                    <span className={`badge status-${s.status}`} data-testid="estop-banner-status">
                      {stopping ? "Emergency stop sent…" : (STATUS_WORDS[s.status] ?? s.status)}
                    </span>
                  </span>
                </li>
              );
            })}
          </ul>
        </section>
      ) : null}
      {error ? (
        <p className="error estop-error" role="alert">
          {error}
        </p>
      ) : null}
      <div className="estop-announce" aria-live="assertive" aria-atomic="true" data-testid="estop-announcement">
        {announcement}
      </div>
    </>
  );
}
