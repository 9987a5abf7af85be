import { useCallback, useEffect, useRef, useState } from "react";
import { Link, useParams } from "react-router-dom";
import { api, errorMessage, tokenStore } from "../api/client";
import { BetweenTrials } from "../components/BetweenTrials";
import { RerunViewer, type ViewerControl } from "../components/RerunViewer";
import { type LiveMessage, StatusPanel } from "../components/StatusPanel";
import { profileDetail, STATUS_WORDS, sessionTitle, TERMINAL } from "../lib/format";
import { useDevice, useSession, useSessionViewer } from "../lib/queries";

type Action = "start" | "pause" | "resume" | "stop" | "estop";
/** each command is its own route (POST /sessions/{id}/start, ...) */
const COMMAND = {
  start: "/api/v1/sessions/{session_id}/start",
  pause: "/api/v1/sessions/{session_id}/pause",
  resume: "/api/v1/sessions/{session_id}/resume",
  stop: "/api/v1/sessions/{session_id}/stop",
  estop: "/api/v1/sessions/{session_id}/estop",
} as const satisfies Record<Action, string>;

/** how often the page works out how far behind the live view is (ms) */
const LAG_EVERY_MS = 500;
/** behind by more than this (s), the page says so and offers to jump to live */
export const LAG_SHOWN_S = 1.0;

/** How far behind the session the live view is (s): the newest sample of the session (the status
 * stream's time) less the time the viewer shows (its time events); while the viewer shows
 * nothing yet, the whole session. Worked out every {@link LAG_EVERY_MS}, not at each of the
 * viewer's frames (a render of the page a frame would cost the thin client's main thread). */
function useViewerLag(live: boolean, newest: number | null) {
  const viewerTime = useRef<number | null>(null);
  const newestRef = useRef(newest);
  newestRef.current = newest;
  const [lag, setLag] = useState<number | null>(null);
  useEffect(() => {
    viewerTime.current = null;
    if (!live) {
      setLag(null);
      return;
    }
    const work = () => {
      const n = newestRef.current;
      const v = viewerTime.current;
      setLag(n == null ? null : Math.max(0, v == null ? n : n - v));
    };
    work();
    const every = setInterval(work, LAG_EVERY_MS);
    return () => clearInterval(every);
  }, [live]);
  const onViewerTime = useCallback((seconds: number) => {
    viewerTime.current = seconds;
  }, []);
  return { lag, onViewerTime };
}

export function LiveSessionPage() {
  const id = Number(useParams().id);
  // both at once: the viewer starts loading without waiting for the session's record
  const sessionQuery = useSession(id);
  const viewerQuery = useSessionViewer(id);
  const session = sessionQuery.data ?? null;
  // the viewer mounts with the session's record, never before it: its start holds the page's
  // main thread for a while, and the title and controls must be drawn first
  const viewer = session ? (viewerQuery.data ?? null) : null;
  const [msg, setMsg] = useState<LiveMessage | null>(null);
  const [commandError, setError] = useState<string | null>(null);
  const [notice, setNotice] = useState<string | null>(null);
  const ws = useRef<WebSocket | null>(null);
  const estopButton = useRef<HTMLButtonElement>(null);
  const spec = useDevice(session?.device);
  const viewerControl = useRef<ViewerControl | null>(null);
  const isLive = viewer?.mode === "live";
  const { lag, onViewerTime } = useViewerLag(isLive, msg?.t_s ?? null);
  const error = commandError ?? sessionQuery.error?.message ?? null;
  const ready = sessionQuery.isFetched && viewerQuery.isFetched;
  const { refetch: refetchSession } = sessionQuery;
  const { refetch: refetchViewer } = viewerQuery;
  const refresh = useCallback(async () => {
    await Promise.all([refetchSession(), refetchViewer()]);
  }, [refetchSession, refetchViewer]);
  // the status stream lives as long as the page shows this session: it calls the latest refresh
  const refreshRef = useRef(refresh);
  refreshRef.current = refresh;

  // the status stream: token as a subprotocol (never in the URL); reconnects while running
  useEffect(() => {
    let closed = false;
    let retry: ReturnType<typeof setTimeout> | undefined;
    const connect = () => {
      const t = tokenStore.get();
      if (!t || closed) return;
      const proto = window.location.protocol === "https:" ? "wss" : "ws";
      const sock = new WebSocket(`${proto}://${window.location.host}/api/v1/sessions/${id}/live?hz=10`, ["bearer", t]);
      ws.current = sock;
      sock.onmessage = (ev) => {
        const m = JSON.parse(ev.data) as Partial<LiveMessage>;
        // the last message of a finished session carries its stored status only: keep the
        // last state, trial and FA seen beside it
        setMsg(
          (prev) =>
            ({
              ...(prev ?? {}),
              ...Object.fromEntries(Object.entries(m).filter(([, v]) => v !== undefined)),
            }) as LiveMessage,
        );
        if (m.status && TERMINAL.has(m.status)) void refreshRef.current();
      };
      sock.onclose = (ev) => {
        if (closed) return;
        if (ev.code === 4401) {
          tokenStore.clear();
          window.location.assign("/login?expired=1");
          return;
        }
        retry = setTimeout(connect, 2000);
      };
    };
    // once the session and its viewer have been read: the viewer's requests go first
    if (ready) connect();
    return () => {
      closed = true;
      clearTimeout(retry);
      ws.current?.close();
    };
  }, [id, ready]);

  // a command sent and not yet seen taken: its button says so at once ("Pausing…")
  const [pending, setPending] = useState<{ action: Action; from: string | undefined } | null>(null);
  const act = useCallback(
    async (a: Action, from?: string) => {
      setError(null);
      setPending({ action: a, from });
      const r = await api.POST(COMMAND[a], { params: { path: { session_id: id } } });
      if (r.error) {
        setError(errorMessage(r.error, `${a} failed`));
        setPending(null);
      } else setNotice(a === "estop" ? "Emergency stop sent." : null);
      await refresh();
    },
    [id, refresh],
  );

  // Esc and Ctrl+Shift+E: the app's EmergencyBanner listens on every page, this one included

  const status = msg?.status && session && !TERMINAL.has(session.status) ? msg.status : session?.status;
  const done = status != null && TERMINAL.has(status);
  // the loop has ended and the service is storing its end: neither running nor yet what it
  // ended as (the API says so only once it is stored)
  const ending = !done && msg?.ending ? msg.ending : null;
  // taken: the status moved on from where the command was given (or a few seconds passed)
  useEffect(() => {
    if (pending && status !== pending.from) setPending(null);
  }, [pending, status]);
  useEffect(() => {
    if (!pending) return;
    const t = setTimeout(() => setPending(null), 5000);
    return () => clearTimeout(t);
  }, [pending]);
  const waiting = (a: Action) => pending?.action === a;
  const shown: LiveMessage | null =
    msg ??
    (session
      ? {
          status: session.status,
          state: "Q0",
          time_in_state_s: 0,
          trial: 0,
          trials: session.trials,
          assist: false,
          latest_torque_nm: 0,
        }
      : null);

  return (
    <div className="live">
      <div className="title-row">
        <h1>
          {session ? (
            <>
              {sessionTitle(session)}{" "}
              <span className="muted">
                — session {id}, {profileDetail(session)}
              </span>
            </>
          ) : (
            `Session ${id}`
          )}
        </h1>
        <span className={`badge status-${status}`} data-testid="session-status">
          {ending ? "Finishing…" : status ? (STATUS_WORDS[status] ?? status) : "…"}
        </span>
      </div>
      <fieldset className="controls" aria-label="Session controls">
        <button
          type="button"
          ref={estopButton}
          className="estop"
          onClick={() => act("estop")}
          disabled={done}
          aria-keyshortcuts="Escape Control+Shift+E"
          data-testid="estop"
        >
          EMERGENCY STOP <small>(Esc)</small>
        </button>
        {status === "configured" ? (
          <button type="button" onClick={() => act("start")}>
            Start
          </button>
        ) : null}
        {status === "running" && !ending ? (
          <button type="button" className="secondary" onClick={() => act("pause", status)} disabled={waiting("pause")}>
            {waiting("pause") ? "Pausing…" : "Pause"}
          </button>
        ) : null}
        {status === "paused" && !ending ? (
          <button type="button" onClick={() => act("resume", status)} disabled={waiting("resume")}>
            {waiting("resume") ? "Resuming…" : "Resume"}
          </button>
        ) : null}
        <button
          type="button"
          className="secondary"
          onClick={() => act("stop")}
          disabled={done || status === "configured"}
        >
          Stop
        </button>
        {done ? (
          <Link className="button" to={`/sessions/${id}`}>
            Results
          </Link>
        ) : null}
        {session ? <Link to={`/patients/${session.patient_id}`}>Back to the patient</Link> : null}
      </fieldset>
      <p className="hint">
        Esc or Ctrl+Shift+E stops the session from any page of the dashboard; the assistance is zero at the next control
        tick.
      </p>
      {error ? (
        <p className="error" role="alert">
          {error}
        </p>
      ) : null}
      {notice ? (
        <p className="notice" role="status">
          {notice}
        </p>
      ) : null}
      <div className="live-grid">
        <div className="live-side">
          <StatusPanel msg={shown ? { ...shown, status: status ?? shown.status } : null} spec={spec} />
          {session && status ? <BetweenTrials session={session} status={status} /> : null}
        </div>
        <section className="viewer" aria-label="Rerun viewer">
          {viewer?.viewer_url && viewer.source_url ? (
            <>
              {isLive ? (
                <p className="viewer-lag" data-viewer-lag-s={lag == null ? undefined : lag.toFixed(2)} aria-live="off">
                  {lag != null && lag > LAG_SHOWN_S ? (
                    <>
                      <span className="behind">The view is {Math.round(lag)} s behind the session.</span>{" "}
                      <button
                        type="button"
                        className="secondary small"
                        onClick={() => viewerControl.current?.seek(msg?.t_s ?? 0)}
                      >
                        Jump to live
                      </button>
                    </>
                  ) : lag != null ? (
                    <span className="muted">Live</span>
                  ) : null}
                </p>
              ) : null}
              <RerunViewer
                key={viewer.source_url}
                assetsUrl={viewer.viewer_url}
                sourceUrl={viewer.source_url}
                live={isLive}
                onViewerTime={onViewerTime}
                control={viewerControl}
              />
              <p className="hint">
                {viewer.mode === "live"
                  ? `Live view: ${spec?.view_words ?? "the device and its assistance"}.`
                  : "The session's saved recording."}{" "}
                Rerun {viewer.sdk_version}, served by this service.
              </p>
            </>
          ) : (
            <p className="muted">{viewer?.message ?? "No Rerun view for this session."}</p>
          )}
        </section>
      </div>
    </div>
  );
}
