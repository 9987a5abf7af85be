import { useEffect, useRef, useState } from "react";
import { tokenStore } from "../api/client";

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
      for (;;) {
        const { done, value } = await reader.read();
        if (done || cancelled) return;
        if (timing.first_data_ms === undefined) { timing.first_data_ms = performance.now(); report(); }
        // the widget reads `buffers[0].buffer`: give it a buffer of exactly this chunk
        const chunk = { buffer: value.slice().buffer };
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
