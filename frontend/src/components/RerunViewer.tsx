import { type MutableRefObject, useEffect, useRef, useState } from "react";
import { tokenStore } from "../api/client";
import { RrdFramer } from "../lib/rrd";

/**
 * The Rerun web viewer, from this service (same origin, under the page's CSP), fed with the
 * session's recording over an authorized HTTP stream (the bearer token in a header, never in a
 * URL). The viewer is the SDK's own build (rerun-notebook, the same version), started through its
 * widget entry point with a minimal stand-in for the notebook's widget model: it asks for nothing
 * but its size and options, and takes the recording's bytes as they arrive.
 *
 * Starting a viewer takes seconds here (its WebAssembly, its WebGL context). So one is started in
 * the background once the therapist has signed in and kept ready, hidden and empty (a spare):
 * the live page moves it into place and its first frame follows as soon as the recording's first
 * bytes arrive. When that page closes, its viewer is stopped (nothing of the session stays in
 * the page) and a new spare is started.
 */
type Handler = (...args: unknown[]) => void;
interface WidgetModule {
  default: { render: (p: { model: unknown; el: HTMLElement }) => (() => void) | undefined };
}
type Size = number | "auto";

/** One started viewer: the widget's element, what its model answers, the handlers it registered. */
interface Instance {
  el: HTMLDivElement;
  props: Record<string, unknown>;
  handlers: Record<string, Handler[]>;
  ready: boolean;
  /** what the viewer says (its "ready", its events), for whoever holds it now */
  onSend: (message: unknown) => void;
  stop?: () => void;
  failed?: string;
  /** taken off the page: stopped now, or as soon as it can be (see {@link disposeInstance}) */
  disposed?: boolean;
}

function startInstance(assetsUrl: string, parent: HTMLElement, height: Size): Instance {
  const el = document.createElement("div");
  parent.append(el);
  const inst: Instance = {
    el,
    props: { _width: "auto", _height: height, _url: null, _panel_states: null, _fallback_token: null, _theme: "light" },
    handlers: {},
    ready: false,
    onSend: () => undefined,
  };
  const model = {
    get: (key: string) => inst.props[key],
    on: (event: string, handler: Handler) => {
      const handlers = inst.handlers[event] ?? [];
      handlers.push(handler);
      inst.handlers[event] = handlers;
    },
    send: (message: unknown) => {
      if (message === "ready") inst.ready = true;
      inst.onSend(message);
    },
  };
  import(/* @vite-ignore */ `${assetsUrl}/widget.js`)
    .then((mod: WidgetModule) => {
      if (inst.disposed) return; // its page closed while the viewer's code was loading
      inst.stop = mod.default.render({ model, el }) ?? undefined;
    })
    .catch((e: unknown) => {
      inst.failed = `the viewer could not load: ${String(e)}`;
      inst.onSend(null);
    });
  return inst;
}

/** Stop a viewer and take it off the page. One that is still starting is stopped once it is
 * ready: the widget opens its data channel when the viewer says "ready", and throws (an uncaught
 * error of the page) if the viewer was stopped before that. */
function disposeInstance(inst: Instance) {
  inst.disposed = true;
  inst.el.remove();
  const stopNow = () => {
    try {
      inst.stop?.();
    } catch (e) {
      // the viewer refuses to be freed while one of its own operations is under way (wasm:
      // "attempted to take ownership of Rust value while it was borrowed"): it is off the page
      // all the same, and the page goes on (thrown, it would unmount the page)
      console.warn("the viewer did not stop cleanly:", e);
    }
  };
  if (inst.ready || inst.failed || !inst.stop) {
    inst.onSend = () => undefined;
    stopNow();
    return;
  }
  inst.onSend = (message: unknown) => {
    if (message !== "ready") return;
    inst.onSend = () => undefined;
    setTimeout(stopNow, 0); // after the viewer's own "ready" handler has returned
  };
}

function resize(inst: Instance, width: Size, height: Size) {
  inst.props._width = width;
  inst.props._height = height;
  for (const h of inst.handlers["change:_width"] ?? []) h(null, width);
  for (const h of inst.handlers["change:_height"] ?? []) h(null, height);
}

function setWarm(ready: boolean) {
  (window as unknown as { __viewerWarm?: boolean }).__viewerWarm = ready;
}

/** the size of the last live page's viewer: a spare is started at that size, so that moving it
 * into the next page changes nothing of its drawing (a resize costs a second of SwiftShader) */
let lastSize = { width: 640, height: 400 };
/** viewers shown on the page now: while one is, no spare is started (it would compete with it) */
let shown = 0;
let spare: { assetsUrl: string; inst: Instance; shelf: HTMLDivElement; ready: Promise<void> } | null = null;

/**
 * Start a viewer in the background and keep it ready, hidden, for the next live page (one at a
 * time), unless a viewer is shown now. It cannot take the keyboard focus meanwhile: its shelf
 * is inert (nothing inside an inert subtree can be focused, not even by the viewer's own call).
 *
 * The shelf is on the page, behind it and all but transparent, not off-screen: the browser draws
 * and composites a canvas only where it can be seen, so a spare kept off-screen drew its first
 * real frame when it was moved into the live page (measured: a 0.7 s hold of the page before the
 * recording could even be read; kept on the page, the recording opens 0.4 s after the click).
 */
export function prewarmViewer(assetsUrl: string): Promise<void> {
  if (spare?.assetsUrl === assetsUrl) return spare.ready;
  if (shown > 0) return Promise.resolve(); // started when that viewer's page closes
  const shelf = document.createElement("div");
  shelf.setAttribute("aria-hidden", "true");
  shelf.inert = true;
  shelf.style.cssText = `position:fixed;left:0;top:0;z-index:-1;opacity:0.01;pointer-events:none;width:${lastSize.width}px;height:${lastSize.height}px;overflow:hidden;`;
  document.body.append(shelf);
  const inst = startInstance(assetsUrl, shelf, lastSize.height);
  const ready = new Promise<void>((resolve) => {
    inst.onSend = (message: unknown) => {
      if (message !== "ready" && !inst.failed) return;
      // ready once its first frames are drawn too: the page is idle again (a viewer that has
      // just said "ready" still draws for a while, and a page opened then would wait for it)
      afterIdle(() => {
        if (inst.failed) {
          shelf.remove();
          if (spare?.inst === inst) spare = null;
        } else setWarm(true);
        resolve();
      });
    };
  });
  spare = { assetsUrl, inst, shelf, ready };
  return ready;
}

/** ``fn`` once the page has been idle twice (at most ~4 s later where it never is). */
function afterIdle(fn: () => void) {
  const idle = (then: () => void) =>
    "requestIdleCallback" in window
      ? window.requestIdleCallback(() => then(), { timeout: 2000 })
      : setTimeout(then, 200);
  idle(() => idle(fn));
}

/** The spare viewer started for these assets, if any: the caller owns it from now on. */
function takeSpare(assetsUrl: string): Instance | null {
  if (!spare || spare.assetsUrl !== assetsUrl || spare.inst.failed) return null;
  const { inst, shelf } = spare;
  spare = null;
  inst.onSend = () => undefined;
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

/** a focus that moves into the viewer this soon after a click in it or a Tab is the user's own */
const FOCUS_GRACE_MS = 1000;

/** a debug or trace line of the viewer's own log (tracing-web: "%cDEBUG%c target: ...") */
export const VIEWER_DEBUG_LINE = /^(%c)?\s*(DEBUG|TRACE)\b/;

// The viewer's shader compiler writes some 44,000 debug lines to the console each time a viewer
// draws its first frames (measured: Rerun 0.41, naga's type checks). Each line costs the page's
// main thread, a lot more where a debugger or a test harness listens: it held the live page for
// 5 s after the recording opened, and delayed the first frame. Those lines are dropped; the
// viewer's warnings and errors, and every other debug line, still reach the console.
if (typeof console !== "undefined") {
  const debug = console.debug.bind(console);
  console.debug = (...args: unknown[]) => {
    if (typeof args[0] === "string" && VIEWER_DEBUG_LINE.test(args[0])) return;
    debug(...args);
  };
}

// Tab and Shift+Tab leave the viewer as they leave any control: the viewer would keep them for
// its own panels, a keyboard trap (WCAG 2.1.2). Heard at the window, ahead of the viewer's own
// listeners (registered later, when a viewer starts), and kept from them; the browser still
// moves the focus.
if (typeof window !== "undefined") {
  window.addEventListener(
    "keydown",
    (e) => {
      const t = e.target;
      if (e.key === "Tab" && t instanceof Element && t.closest(".rerun-viewer")) e.stopImmediatePropagation();
    },
    true,
  );
}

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

  // the viewer's own keyboard input (a hidden text field it adds) gets a name and stays out of
  // the Tab order: the status beside the viewer says in text what it draws
  useEffect(() => {
    const el = host.current;
    if (!el) return;
    const tidy = () => {
      for (const input of el.querySelectorAll("input:not([data-viewer-input])")) {
        input.setAttribute("data-viewer-input", "");
        input.setAttribute("aria-label", "Viewer keyboard input");
        input.setAttribute("tabindex", "-1");
      }
    };
    tidy();
    const watch = new MutationObserver(tidy);
    watch.observe(el, { childList: true, subtree: true });
    return () => watch.disconnect();
  }, []);

  // the viewer focuses its own keyboard field when it starts: on a page opened directly that
  // takes the focus from wherever the therapist was (typing a setting, on the stop button). The
  // focus goes back, unless the therapist clicked or tabbed into the viewer just then.
  useEffect(() => {
    const el = host.current;
    if (!el) return;
    let asked = Number.NEGATIVE_INFINITY;
    const mark = () => {
      asked = performance.now();
    };
    const onKey = (e: KeyboardEvent) => {
      if (e.key === "Tab") mark();
    };
    const onFocus = (e: FocusEvent) => {
      if (performance.now() - asked < FOCUS_GRACE_MS) return;
      const before = e.relatedTarget;
      if (before instanceof HTMLElement && !el.contains(before) && before.isConnected)
        before.focus({ preventScroll: true });
      else if (e.target instanceof HTMLElement) e.target.blur();
    };
    el.addEventListener("pointerdown", mark, true);
    window.addEventListener("keydown", onKey, true);
    el.addEventListener("focusin", onFocus);
    return () => {
      el.removeEventListener("pointerdown", mark, true);
      window.removeEventListener("keydown", onKey, true);
      el.removeEventListener("focusin", onFocus);
    };
  }, []);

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
      if (!cancelled) {
        setProblem(why);
        setState("error");
      }
    };

    if (!document.querySelector(`link[data-rerun-css="${assetsUrl}"]`)) {
      const css = document.createElement("link");
      css.rel = "stylesheet";
      css.href = `${assetsUrl}/widget.css`;
      css.dataset.rerunCss = assetsUrl;
      document.head.append(css);
    }
    // the spare, made ready in the background, moved here; else a viewer started here
    const height = el.clientHeight || 520;
    const adopted = takeSpare(assetsUrl);
    (window as unknown as { __viewerAdopted?: boolean }).__viewerAdopted = adopted !== null;
    const inst = adopted ?? startInstance(assetsUrl, el, height);
    if (adopted) {
      el.append(adopted.el);
      resize(adopted, "auto", height);
    }

    // the recording is asked for once the viewer is ready, and each piece given to it as it
    // comes (a burst of pieces at once holds the page for as long as the viewer decodes them)
    const deliver = (buffer: ArrayBuffer) => {
      // the widget reads `buffers[0].buffer`: a buffer of exactly this piece
      for (const h of inst.handlers["msg:custom"] ?? []) h({ type: "rrd" }, [{ buffer }]);
    };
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
        deliver(piece.buffer as ArrayBuffer);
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
          for (const h of inst.handlers["msg:custom"] ?? [])
            h({ type: "time_ctrl", timeline: "time", duration_nanos: nanos, play: true }, []);
        },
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
        // the frame that shows it: the viewer draws it in the page's next frame, and a callback
        // for the frame after that runs once it is on the screen
        requestAnimationFrame(() =>
          requestAnimationFrame(() => {
            timing.first_frame_ms = performance.now();
            report();
          }),
        );
      } else if (inst.failed) fail(inst.failed);
    };
    if (inst.failed) fail(inst.failed);
    else if (inst.ready) begin();

    return () => {
      if (el.clientWidth > 0 && el.clientHeight > 0) lastSize = { width: el.clientWidth, height: el.clientHeight };
      cancelled = true;
      if (control) control.current = null;
      abort.abort();
      disposeInstance(inst);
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
