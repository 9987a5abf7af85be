import { describe, expect, it } from "vitest";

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
