// The Rerun web viewer in a frame of its own: the dashboard embeds this page in a sandboxed
// iframe (scripts only, an opaque origin), which Chromium runs in a renderer process of its own.
// The viewer's WebAssembly compiles, starts and draws there, so it never holds the page's main
// thread: the page's e-stop button and its Esc key answer at every moment (issue 30, point 4).
//
// The frame has no access to the dashboard, its storage or its token. It gets the recording's
// bytes from the page (which reads them over the app's authorized stream) by postMessage, and
// answers only to the page that embeds it (frame-ancestors 'self': a page of this service).
//
// The page gives this document a MessageChannel's port, once, in answer to its hello (which
// carries the nonce of the frame's URL: a document the frame were navigated to has none), and
// everything goes through that port after.
// Hello:           {type: "hello", nonce}              to the parent (it holds nothing else)
// From the page:   {type: "init"} + the port           (on the window, the only such message)
//                  {type: "rrd", buffer: ArrayBuffer}  a piece of the recording, whole messages
//                  {type: "time_ctrl", duration_nanos, play}  go to a time and play on
// To the page:     {type: "viewer", message}           what the viewer says ("ready", its events)
//                  {type: "drawn"}                     the recording's first frame is on the screen
//                  {type: "failed", why}               the viewer could not start
//                  {type: "key", key, code, ctrlKey, shiftKey, altKey, metaKey}
//                                                      a key pressed here (the page's e-stop keys
//                                                      work while the viewer has the focus)

// Requests stay on this service: the viewer, left to itself, calls its vendor's telemetry and
// a release check on a code-hosting site (wrong on a clinic network; the frame's policy would
// refuse them anyway). Every fetch and beacon elsewhere fails at once, before a request exists.
// (This document's own origin is opaque: the service's is the one its script came from.)
const service = new URL(import.meta.url).origin;
const isService = (target) => new URL(String(target), import.meta.url).origin === service;
const nativeFetch = window.fetch.bind(window);
window.fetch = (input, init) => {
  const target = input instanceof Request ? input.url : input;
  if (!isService(target)) return Promise.reject(new TypeError("not sent: not this service"));
  return nativeFetch(input, init);
};
if (typeof navigator.sendBeacon === "function") {
  const nativeBeacon = navigator.sendBeacon.bind(navigator);
  navigator.sendBeacon = (url, data) => (isService(url) ? nativeBeacon(url, data) : false);
}

// The viewer focuses its own keyboard field when it starts: that would take the focus from
// wherever the therapist was on the page (typing a setting, on the stop button). Here a focus
// is given only while this frame has the user's own activation (a click or a key in the viewer).
const nativeFocus = HTMLElement.prototype.focus;
HTMLElement.prototype.focus = function focus(options) {
  if (navigator.userActivation === undefined || navigator.userActivation.isActive) {
    nativeFocus.call(this, options);
  }
};

let port = null;
const outbox = [];

function tell(message) {
  if (port === null) outbox.push(message);
  else port.postMessage(message);
}

// The viewer's shader compiler writes some 44,000 debug lines to the console each time a
// viewer draws its first frames (Rerun 0.41, naga's type checks): dropped; its warnings and
// errors still reach the console.
const DEBUG_LINE = /^(%c)?\s*(DEBUG|TRACE)\b/;
const debug = console.debug.bind(console);
console.debug = (...args) => {
  if (typeof args[0] === "string" && DEBUG_LINE.test(args[0])) return;
  debug(...args);
};

// Keys, heard here first (the capture phase of this frame's window, ahead of the viewer's own
// listeners): each goes to the page, whose e-stop keys must work whatever has the focus. Tab
// leaves the viewer as it leaves any control (the viewer would keep it for its panels: a
// keyboard trap, WCAG 2.1.2).
window.addEventListener(
  "keydown",
  (e) => {
    tell({
      type: "key",
      key: e.key,
      code: e.code,
      ctrlKey: e.ctrlKey,
      shiftKey: e.shiftKey,
      altKey: e.altKey,
      metaKey: e.metaKey,
    });
    if (e.key === "Tab") e.stopImmediatePropagation();
  },
  true,
);

const el = document.getElementById("viewer");
const props = {
  _width: "auto",
  _height: window.innerHeight,
  _url: null,
  _panel_states: null,
  _fallback_token: null,
  _theme: "light",
};
const handlers = {};
const model = {
  get: (key) => props[key],
  on: (event, handler) => {
    handlers[event] = handlers[event] ?? [];
    handlers[event].push(handler);
  },
  send: (message) => {
    tell({ type: "viewer", message });
    if (!drawn && typeof message === "string" && message.includes('"recording_open"')) {
      drawn = true;
      // the frame that shows it: drawn in this frame's next frame, and a callback for the
      // frame after that runs once it is on the screen
      requestAnimationFrame(() => requestAnimationFrame(() => tell({ type: "drawn" })));
    }
  },
};
let drawn = false;

// the viewer fills the frame: the page sizes the frame
window.addEventListener("resize", () => {
  props._height = window.innerHeight;
  for (const h of handlers["change:_height"] ?? []) h(null, props._height);
});

// the viewer's own keyboard field stays out of the Tab order, with a name
new MutationObserver(() => {
  for (const input of el.querySelectorAll("input:not([data-viewer-input])")) {
    input.setAttribute("data-viewer-input", "");
    input.setAttribute("aria-label", "Viewer keyboard input");
    input.setAttribute("tabindex", "-1");
  }
}).observe(el, { childList: true, subtree: true });

function onPage(e) {
  const msg = e.data;
  if (typeof msg !== "object" || msg === null) return;
  if (msg.type === "rrd" && msg.buffer instanceof ArrayBuffer) {
    // the widget reads `buffers[0].buffer`: a buffer of exactly this piece
    for (const h of handlers["msg:custom"] ?? []) h({ type: "rrd" }, [{ buffer: msg.buffer }]);
  } else if (msg.type === "time_ctrl" && typeof msg.duration_nanos === "string") {
    const ctrl = { type: "time_ctrl", timeline: "time", duration_nanos: msg.duration_nanos, play: !!msg.play };
    for (const h of handlers["msg:custom"] ?? []) h(ctrl, []);
  }
}

window.addEventListener("message", (e) => {
  if (port !== null || e.source !== window.parent || e.data?.type !== "init" || !e.ports[0]) return;
  port = e.ports[0];
  port.onmessage = onPage;
  for (const m of outbox.splice(0)) port.postMessage(m);
});
// frame-ancestors 'self': the parent is a page of this service
window.parent.postMessage({ type: "hello", nonce: location.hash.slice(1) }, "*");

import("./widget.js")
  .then((mod) => mod.default.render({ model, el }))
  .catch((e) => tell({ type: "failed", why: `the viewer could not load: ${String(e)}` }));
