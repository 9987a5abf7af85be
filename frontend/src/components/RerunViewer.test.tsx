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
