import { type MutableRefObject, useEffect, useRef, useState } from "react";
import { tokenStore } from "../api/client";
import { RrdFramer } from "../lib/rrd";

/**
 * The Rerun web viewer, from this service, fed with the session's recording over an authorized
 * HTTP stream (the bearer token in a header, never in a URL). The viewer is the SDK's own build
 * (rerun-notebook, the same version), started through its widget entry point in a frame of its
 * own (``/viewer/rerun-<version>/frame.html``, backend/api/viewer_frame): an iframe sandboxed to
 * scripts alone, an opaque origin that Chromium runs in a renderer process of its own. Its
 * WebAssembly compiles, starts and draws there (seconds of the CPU on a PC without a GPU) and
 * never holds this page: the e-stop button and the Esc key answer at every moment. The page
 * reads the recording and hands the frame each piece; the frame sends back what the viewer says
 * and every key pressed in it (the e-stop keys work while the viewer has the focus).
 *
 * Starting a viewer takes seconds here. So one is started in the background once the therapist
 * has signed in and kept ready, invisible and empty (a spare): the live page moves its frame
 * into place (``moveBefore``, which keeps a frame's document; a browser without it starts a
 * viewer on the page instead), and its first frame follows as soon as the recording's first
 * bytes arrive. When that page closes its frame is removed (nothing of the session stays in the
 * page) and a new spare is started.
 */
type Size = { width: number; height: number };

/** What the frame sends (backend/api/viewer_frame/frame.js). */
type FrameMessage =
  | { type: "viewer"; message: unknown }
  | { type: "drawn" }
  | { type: "failed"; why: unknown }
  | {
      type: "key";
      key: unknown;
      code: unknown;
      ctrlKey: unknown;
      shiftKey: unknown;
      altKey: unknown;
      metaKey: unknown;
    };

/** One started viewer: its frame and what it has said. */
interface Instance {
  frame: HTMLIFrameElement;
  ready: boolean;
  /** what the viewer says ("ready", its events; null once it failed), for whoever holds it */
  onSend: (message: unknown) => void;
  /** its recording's first frame is on the screen */
  onDrawn: () => void;
  failed?: string;
  post: (message: object, transfer?: Transferable[]) => void;
  dispose: () => void;
}

function startInstance(assetsUrl: string, parent: HTMLElement): Instance {
  const frame = document.createElement("iframe");
  // The frame's document says hello with this nonce, and only that document gets the channel
  // (a MessageChannel's port) that everything goes through after: the recording, the viewer's
  // events, the keys. A document the frame were navigated to (the sandbox does not stop a
  // frame navigating itself) has neither the nonce nor the port: it gets nothing, and the page
  // closes the viewer once it sees the frame load a second time.
  const nonce = crypto.randomUUID();
  frame.src = `${assetsUrl}/frame.html#${nonce}`;
  frame.setAttribute("sandbox", "allow-scripts"); // no allow-same-origin: an opaque origin
  frame.title = "Rerun viewer";
  frame.tabIndex = -1; // the status beside it says in text what it draws
  frame.className = "rerun-frame";
  let port: MessagePort | null = null;
  const queued: [object, Transferable[]][] = [];
  const inst: Instance = {
    frame,
    ready: false,
    onSend: () => undefined,
    onDrawn: () => undefined,
    post: (message, transfer = []) => {
      if (port) port.postMessage(message, transfer);
      else queued.push([message, transfer]);
    },
    dispose: () => undefined,
  };
  const text = (v: unknown) => (typeof v === "string" ? v : "");
  const onPort = (e: MessageEvent) => {
    const m = e.data as FrameMessage | null;
    if (typeof m !== "object" || m === null) return;
    switch (m.type) {
      case "viewer":
        if (m.message === "ready") inst.ready = true;
        inst.onSend(m.message);
        break;
      case "drawn":
        inst.onDrawn();
        break;
      case "failed":
        inst.failed = text(m.why) || "the viewer could not start";
        inst.onSend(null);
        break;
      case "key":
        // as if pressed on this page: the e-stop's listeners hear it
        window.dispatchEvent(
          new KeyboardEvent("keydown", {
            key: text(m.key),
            code: text(m.code),
            ctrlKey: m.ctrlKey === true,
            shiftKey: m.shiftKey === true,
            altKey: m.altKey === true,
            metaKey: m.metaKey === true,
            cancelable: true,
          }),
        );
        break;
    }
  };
  const onHello = (e: MessageEvent) => {
    const m = e.data as { type?: unknown; nonce?: unknown } | null;
    if (port || e.source !== frame.contentWindow || m?.type !== "hello" || m.nonce !== nonce) return;
    const channel = new MessageChannel();
    port = channel.port1;
    port.onmessage = onPort;
    // the frame's origin is opaque ("null"): a message to it cannot name it. This one carries
    // no data, only the port, to the document that knew the nonce
    frame.contentWindow?.postMessage({ type: "init" }, "*", [channel.port2]);
    for (const [message, transfer] of queued.splice(0)) port.postMessage(message, transfer);
  };
  window.addEventListener("message", onHello);
  let loads = 0;
  frame.addEventListener("load", () => {
    loads += 1;
    if (loads === 1) return;
    // the frame's document was replaced: not the viewer any more; nothing more goes to it
    port?.close();
    port = null;
    inst.failed = "the viewer's frame left the viewer: it was closed (open the page again)";
    inst.onSend(null);
    inst.dispose();
  });
  inst.dispose = () => {
    window.removeEventListener("message", onHello);
    port?.close();
    port = null;
    inst.onSend = () => undefined;
    inst.onDrawn = () => undefined;
    frame.remove(); // its document and its viewer are gone with it
  };
  parent.append(frame);
  return inst;
}

function setWarm(ready: boolean) {
  (window as unknown as { __viewerWarm?: boolean }).__viewerWarm = ready;
}

/** a frame moved with ``moveBefore`` keeps its document; moved otherwise, it loads again */
const canMoveFrames = typeof Element !== "undefined" && "moveBefore" in Element.prototype;

/** the size of the last live page's viewer: a spare is started at that size, so that moving it
 * into the next page changes nothing of its drawing (a resize costs a second of SwiftShader) */
let lastSize: Size = { width: 640, height: 400 };
/** viewers shown on the page now: while one is, no spare is started (it would compete with it) */
let shown = 0;
let spare: { assetsUrl: string; inst: Instance; shelf: HTMLDivElement; ready: Promise<void> } | null = null;

/**
 * Start a viewer in the background and keep it ready, invisible, for the next live page (one at
 * a time), unless a viewer is shown now. Its shelf is inert (nothing in it can take the focus)
 * and wholly transparent: no trace of it on any page. It is on the page all the same, not off
 * it: a frame out of the window is not drawn, and would draw its first frame only once moved.
 */
export function prewarmViewer(assetsUrl: string): Promise<void> {
  if (!canMoveFrames) return Promise.resolve();
  if (spare?.assetsUrl === assetsUrl) return spare.ready;
  if (shown > 0) return Promise.resolve(); // started when that viewer's page closes
  const shelf = document.createElement("div");
  shelf.setAttribute("aria-hidden", "true");
  shelf.inert = true;
  shelf.className = "rerun-shelf";
  shelf.style.width = `${lastSize.width}px`;
  shelf.style.height = `${lastSize.height}px`;
  document.body.append(shelf);
  const inst = startInstance(assetsUrl, shelf);
  const ready = new Promise<void>((resolve) => {
    inst.onSend = (message: unknown) => {
      if (message !== "ready" && !inst.failed) return;
      if (inst.failed) {
        inst.dispose();
        shelf.remove();
        if (spare?.inst === inst) spare = null;
      } else setWarm(true);
      resolve();
    };
  });
  spare = { assetsUrl, inst, shelf, ready };
  return ready;
}

/** The spare viewer started for these assets, moved into ``host``, if any: the caller owns it. */
function takeSpare(assetsUrl: string, host: HTMLElement): Instance | null {
  if (!spare || spare.assetsUrl !== assetsUrl || spare.inst.failed) return null;
  const { inst, shelf } = spare;
  spare = null;
  inst.onSend = () => undefined;
  (host as unknown as { moveBefore: (node: Node, child: Node | null) => void }).moveBefore(inst.frame, null);
  shelf.remove();
  setWarm(false); // none ready now
  return inst;
}

/** ms since the page opened: the recording asked for, its answer began, the first piece given
 * to the viewer, the viewer ready, the recording open in it, its first frame on the screen */
export type ViewerTiming = {
  request_ms?: number;
  response_ms?: number;
  ready_ms?: number;
  first_data_ms?: number;
  recording_open_ms?: number;
  first_frame_ms?: number;
};

/** What the page may ask of the viewer it shows: go to a time (s of the session's time line) and
 * play on from there (the live page's "Jump to live"). */
export interface ViewerControl {
  seek: (seconds: number) => void;
}

/** The time (s) the viewer shows, from one of its events (a JSON text), or null: Rerun 0.41's
 * web viewer fires `{"type": "time_update", "time": ...}` whenever its time point moves. */
export function viewerTimeOf(message: unknown): number | null {
  if (typeof message !== "string" || !message.includes('"time_update"')) return null;
  try {
    const event = JSON.parse(message) as { type?: string; time?: unknown };
    return event.type === "time_update" && typeof event.time === "number" && Number.isFinite(event.time)
      ? event.time / VIEWER_TIME_PER_SECOND
      : null;
  } catch {
    return null;
  }
}

/** the viewer's time unit on a duration time line, per second (its events give nanoseconds) */
export const VIEWER_TIME_PER_SECOND = 1e9;

export function RerunViewer({
  assetsUrl,
  sourceUrl,
  live,
  onTiming,
  onViewerTime,
  control,
}: {
  assetsUrl: string;
  sourceUrl: string;
  live: boolean;
  onTiming?: (t: ViewerTiming) => void;
  /** the time (s) the viewer shows, each time it moves */
  onViewerTime?: (seconds: number) => void;
  /** filled with what the page may ask of this viewer while it is shown */
  control?: MutableRefObject<ViewerControl | null>;
}) {
  const onViewerTimeRef = useRef(onViewerTime);
  onViewerTimeRef.current = onViewerTime;
  const host = useRef<HTMLElement>(null);
  const [state, setState] = useState<"loading" | "ready" | "error">("loading");
  const [problem, setProblem] = useState<string | null>(null);

  useEffect(() => {
    const el = host.current;
    if (!el) return;
    const timing: ViewerTiming = {};
    const report = () => {
      onTiming?.({ ...timing });
      (window as unknown as { __viewerTiming?: ViewerTiming }).__viewerTiming = { ...timing };
    };
    const abort = new AbortController();
    let cancelled = false;
    let viewing = false; // the viewer is ready and its recording asked for
    shown += 1;
    const fail = (why: string) => {
      abort.abort(); // nothing more of the recording is read for a viewer that is gone
      if (!cancelled) {
        setProblem(why);
        setState("error");
      }
    };

    // the spare, made ready in the background, moved here; else a viewer started here
    const adopted = takeSpare(assetsUrl, el);
    (window as unknown as { __viewerAdopted?: boolean }).__viewerAdopted = adopted !== null;
    const inst = adopted ?? startInstance(assetsUrl, el);

    // the recording is asked for once the viewer is ready, and each piece handed to it as it
    // comes (moved, not copied: the page keeps nothing of it)
    const stream = async () => {
      const token = tokenStore.get();
      timing.request_ms = performance.now();
      const r = await fetch(sourceUrl, {
        headers: token ? { Authorization: `Bearer ${token}` } : {},
        signal: abort.signal,
        cache: "no-store",
      });
      if (!r.ok || !r.body) throw new Error(`the recording could not be read (HTTP ${r.status})`);
      timing.response_ms = performance.now();
      const reader = r.body.getReader();
      const framer = new RrdFramer();
      for (;;) {
        const { done, value } = await reader.read();
        if (done || cancelled) return;
        const piece = framer.push(value);
        if (!piece) continue;
        if (timing.first_data_ms === undefined) {
          timing.first_data_ms = performance.now();
          report();
        }
        const buffer = piece.buffer as ArrayBuffer;
        inst.post({ type: "rrd", buffer }, [buffer]);
      }
    };

    const begin = () => {
      if (viewing || cancelled) return;
      viewing = true;
      timing.ready_ms = performance.now();
      report();
      setState("ready");
      stream().catch((e: unknown) => fail(String(e instanceof Error ? e.message : e)));
    };
    if (control)
      control.current = {
        seek: (seconds: number) => {
          const nanos = String(Math.max(0, Math.round(seconds * VIEWER_TIME_PER_SECOND)));
          inst.post({ type: "time_ctrl", duration_nanos: nanos, play: true });
        },
      };
    inst.onDrawn = () => {
      if (timing.first_frame_ms !== undefined) return;
      timing.first_frame_ms = performance.now();
      report();
    };
    inst.onSend = (message: unknown) => {
      const shownAt = viewerTimeOf(message);
      if (shownAt !== null) {
        onViewerTimeRef.current?.(shownAt);
        return;
      }
      if (message === "ready") begin();
      else if (
        typeof message === "string" &&
        message.includes('"recording_open"') &&
        timing.recording_open_ms === undefined
      ) {
        timing.recording_open_ms = performance.now();
        report();
      } else if (inst.failed) fail(inst.failed);
    };
    if (inst.failed) fail(inst.failed);
    else if (inst.ready) begin();

    return () => {
      if (el.clientWidth > 0 && el.clientHeight > 0) lastSize = { width: el.clientWidth, height: el.clientHeight };
      cancelled = true;
      if (control) control.current = null;
      abort.abort();
      inst.dispose();
      el.replaceChildren();
      shown -= 1;
      // the next live page shows its viewer at once too: a new spare, once this page is gone
      setTimeout(() => {
        void prewarmViewer(assetsUrl);
      }, 1000);
    };
  }, [assetsUrl, sourceUrl, onTiming, control]);

  return (
    <div className="rerun-host">
      {state === "loading" ? (
        <p className="muted viewer-loading" role="status">
          Loading the viewer…
        </p>
      ) : null}
      {problem ? (
        <p className="error" role="alert">
          {problem}
        </p>
      ) : null}
      <section
        ref={host}
        className="rerun-viewer"
        data-testid="rerun-viewer"
        data-live={live ? "true" : "false"}
        aria-label={live ? "Live view of the session" : "The session's recording"}
      />
    </div>
  );
}
