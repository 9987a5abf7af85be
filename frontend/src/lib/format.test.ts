import { describe, expect, it } from "vitest";
import { trialsInWords } from "./format";

describe("a session's trials in words (issue 32, point 5)", () => {
  const counts = (done: number, completed: number, cut = 0) => ({
    trials_done: done,
    trials_completed: completed,
    trials_cut_short: cut,
  });
  it("says none finished yet while a session runs, not 0 of 0", () => {
    expect(trialsInWords(counts(0, 0), 10, true)).toBe("none finished yet, 10 planned");
    expect(trialsInWords(undefined, 10, true)).toBe("none finished yet, 10 planned");
    expect(trialsInWords(counts(3, 2), 10, true)).toBe("3 of 10 finished so far, 2 completed");
  });
  it("names a trial a stop cut short, not 0 of 1", () => {
    expect(trialsInWords(counts(0, 0, 1), 10, false)).toBe("none finished, 1 cut short by the stop (10 planned)");
    expect(trialsInWords(counts(4, 3, 1), 10, false)).toBe("3 of 4 completed, 1 cut short by the stop (10 planned)");
  });
  it("says a whole session plainly", () => {
    expect(trialsInWords(counts(4, 4), 4, false)).toBe("4 of 4 completed");
  });
});
