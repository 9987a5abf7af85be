import { describe, expect, it, vi } from "vitest";

describe("the viewer's debug log", () => {
  it("drops the viewer's own debug and trace lines and keeps everything else", async () => {
    const seen: unknown[][] = [];
    const original = console.debug;
    console.debug = vi.fn((...args: unknown[]) => {
      seen.push(args);
    });
    try {
      vi.resetModules();
      await import("./RerunViewer"); // installs the filter over console.debug as it is now
      console.debug("%cDEBUG%c naga::proc::overloads::list: no conversion possible", "color: blue", "");
      console.debug("DEBUG naga::front::wgsl::lower::conversion: consensus: f32");
      console.debug(" TRACE wgpu_core::device: map_buffer");
      console.debug("DEBUGGER attached"); // not a log level
      console.debug("the live socket reconnects", { attempt: 2 });
      console.debug({ DEBUG: true });
      expect(seen).toEqual([["DEBUGGER attached"], ["the live socket reconnects", { attempt: 2 }], [{ DEBUG: true }]]);
    } finally {
      console.debug = original;
    }
  });
});

describe("the time the viewer shows", () => {
  it("is read from the viewer's time_update events, in seconds (Rerun gives nanoseconds)", async () => {
    const { viewerTimeOf } = await import("./RerunViewer");
    // as Rerun 0.41's viewer sent it in Chromium, 19.96 s into a session
    expect(viewerTimeOf('{"type":"time_update","time":19960000000}')).toBeCloseTo(19.96, 6);
    expect(viewerTimeOf('{"type":"recording_open","recording_id":"session-1"}')).toBeNull();
    expect(viewerTimeOf('{"type":"time_update","time":"soon"}')).toBeNull();
    expect(viewerTimeOf('{"type":"time_update"')).toBeNull(); // not JSON: no time, no throw
    expect(viewerTimeOf("ready")).toBeNull();
    expect(viewerTimeOf({ type: "time_update", time: 1 })).toBeNull(); // the viewer sends text
  });
});
