import { describe, expect, it } from "vitest";
import type { Measure } from "../api/client";
import { assistRange, explained, formatted, helpText, range } from "./measures";

const fa: Measure = {
  name: "fa",
  label: "Functional ability",
  unit: "0-4",
  help: "0: could not do the task; 4: as fast and as accurate as the healthy reference.",
  fmt: ".2f",
  level: "clinical",
  source: "seed 1 eqs. 3-6",
  type: "float",
  words: {},
};

describe("honest axes", () => {
  it("a score runs on its whole declared scale, however close its values", () => {
    expect(range(fa, [3.8, 3.9, 4.0])).toEqual([0, 4]);
  });
  it("assistance runs from 0 to the session's maximum, or higher if a value is", () => {
    expect(assistRange(3.5, [0.02, 0.4])).toEqual([0, 3.5]);
    expect(assistRange(3.5, [4.0])).toEqual([0, 4.0]);
    expect(assistRange(null, [2])).toEqual([0, 2.1]);
    expect(assistRange(null, [])).toEqual([0, 1]);
  });
  it("explains a measure in words, the papers only in the help text", () => {
    expect(explained(fa)).toBe(
      "Functional ability (0-4): 0: could not do the task; 4: as fast and as accurate as the healthy reference.",
    );
    expect(helpText(fa)).toContain("Source: seed 1 eqs. 3-6.");
  });
});

describe("a text measure reads in words", () => {
  it("names a code in the words the device declares, else without underscores", () => {
    const kind: Measure = { ...fa, name: "kind", fmt: "s", unit: "", words: { in_progress: "not finished" } };
    expect(formatted("in_progress", kind)).toBe("not finished");
    expect(formatted("evaluation", kind)).toBe("evaluation");
    expect(formatted("some_code", kind)).toBe("some code");
  });
});
