import { useEffect, useRef, useState } from "react";
import { tokenStore } from "../api/client";
import { RrdFramer } from "../lib/rrd";

/**
 * The Rerun web viewer, from this service (same origin, under the page's CSP), fed with the
 * session's recording over an authorized HTTP stream (the bearer token in a header, never in a
 * URL). The viewer is the SDK's own build (rerun-notebook, the same version), started through its
 * widget entry point with a minimal stand-in for the notebook's widget model: it asks for nothing
 * but its size and options, and takes the recording's bytes as they arrive.
 */
type Handler = (...args: unknown[]) => void;
interface WidgetModule { default: { render: (p: { model: unknown; el: HTMLElement }) => (() => void) | undefined } }

/** milliseconds since the page was opened (performance.now()) */
let warming: Promise<void> | null = null;

/**
 * Load and compile the viewer's WebAssembly once, in the background, so that the live page's
 * viewer starts at once: the viewer keeps the compiled module for the life of the page (a
 * single-page app). A hidden instance starts and is stopped as soon as it is ready; the keyboard
 * focus is given back if it took it.
 */
export function prewarmViewer(assetsUrl: string): Promise<void> {
  if (warming) return warming;
  warming = new Promise<void>((resolve) => {
    const el = document.createElement("div");
    el.setAttribute("aria-hidden", "true");
    el.style.cssText = "position:fixed;left:-10000px;top:0;width:320px;height:200px;overflow:hidden;";
    document.body.append(el);
    const focused = document.activeElement as HTMLElement | null;
    let stop: (() => void) | undefined;
    const done = () => {
      stop?.();
      el.remove();
      if (focused && document.activeElement !== focused && document.body.contains(focused)) focused.focus();
      (window as unknown as { __viewerWarm?: boolean }).__viewerWarm = true;
      resolve();
    };
    const model = {
      get: (key: string) => ({ _width: 320, _height: 200, _url: null, _panel_states: null, _fallback_token: null, _theme: "light" } as Record<string, unknown>)[key],
      on: () => undefined,
      send: (message: unknown) => { if (message === "ready") setTimeout(done, 0); },
    };
    import(/* @vite-ignore */ `${assetsUrl}/widget.js`)
      .then((mod: WidgetModule) => { stop = mod.default.render({ model, el }) ?? undefined; })
      .catch(() => { el.remove(); resolve(); });
  });
  return warming;
}

export type ViewerTiming = { ready_ms?: number; first_data_ms?: number; recording_open_ms?: number };

export function RerunViewer({ assetsUrl, sourceUrl, live, onTiming }: {
  assetsUrl: string;
  sourceUrl: string;
  live: boolean;
  onTiming?: (t: ViewerTiming) => void;
}) {
  const host = useRef<HTMLDivElement>(null);
  const [state, setState] = useState<"loading" | "ready" | "error">("loading");
  const [problem, setProblem] = useState<string | null>(null);

  useEffect(() => {
    const el = host.current;
    if (!el) return;
    const timing: ViewerTiming = {};
    const report = () => { onTiming?.({ ...timing }); (window as unknown as { __viewerTiming?: ViewerTiming }).__viewerTiming = { ...timing }; };
    const abort = new AbortController();
    const handlers: Record<string, Handler[]> = {};
    let stop: (() => void) | undefined;
    let cancelled = false;

    const stream = async () => {
      const token = tokenStore.get();
      const r = await fetch(sourceUrl, { headers: token ? { Authorization: `Bearer ${token}` } : {}, signal: abort.signal, cache: "no-store" });
      if (!r.ok || !r.body) throw new Error(`the recording could not be read (HTTP ${r.status})`);
      const reader = r.body.getReader();
      const framer = new RrdFramer();
      for (;;) {
        const { done, value } = await reader.read();
        if (done || cancelled) return;
        const piece = framer.push(value);
        if (!piece) continue;
        if (timing.first_data_ms === undefined) { timing.first_data_ms = performance.now(); report(); }
        // the widget reads `buffers[0].buffer`: a buffer of exactly this piece
        const chunk = { buffer: piece.buffer };
        for (const h of handlers["msg:custom"] ?? []) h({ type: "rrd" }, [chunk]);
      }
    };

    const model = {
      // the widget's own sizes: "auto" is the host's full width; the height, the host's (CSS)
      get: (key: string) => ({ _width: "auto", _height: el.clientHeight || 520, _url: null, _panel_states: null, _fallback_token: null, _theme: "light" } as Record<string, unknown>)[key],
      on: (event: string, handler: Handler) => { (handlers[event] ??= []).push(handler); },
      send: (message: unknown) => {
        if (message === "ready") {
          timing.ready_ms = performance.now(); report();
          setState("ready");
          stream().catch((e: unknown) => { if (!cancelled) { setProblem(String(e instanceof Error ? e.message : e)); setState("error"); } });
        } else if (typeof message === "string" && message.includes('"recording_open"') && timing.recording_open_ms === undefined) {
          timing.recording_open_ms = performance.now(); report();
        }
      },
    };

    if (!document.querySelector(`link[data-rerun-css="${assetsUrl}"]`)) {
      const css = document.createElement("link");
      css.rel = "stylesheet"; css.href = `${assetsUrl}/widget.css`; css.dataset.rerunCss = assetsUrl;
      document.head.append(css);
    }
    import(/* @vite-ignore */ `${assetsUrl}/widget.js`)
      .then((mod: WidgetModule) => { if (!cancelled) stop = mod.default.render({ model, el }) ?? undefined; })
      .catch((e: unknown) => { setProblem(`the viewer could not load: ${String(e)}`); setState("error"); });

    return () => {
      cancelled = true;
      abort.abort();
      stop?.();
      el.replaceChildren();
    };
  }, [assetsUrl, sourceUrl, onTiming]);

  return (
    <div className="rerun-host">
      {state === "loading" ? <p className="muted viewer-loading" role="status">Loading the viewer…</p> : null}
      {problem ? <p className="error" role="alert">{problem}</p> : null}
      <div ref={host} className="rerun-viewer" data-testid="rerun-viewer" data-live={live ? "true" : "false"} aria-label={live ? "Live view of the session" : "The session's recording"} />
    </div>
  );
}
