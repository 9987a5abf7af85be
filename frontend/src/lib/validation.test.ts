import { describe, expect, it } from "vitest";
import type { ParamField } from "../api/client";
import { emptyPatient, initialText, parseParam, shownField, storedValue, validatePatient } from "./validation";

const tau0: ParamField = {
  name: "tau0",
  label: "Maximum assistance tau0",
  kind: "number",
  group: "assistance",
  help: "",
  unit: "N·m",
  minimum: 0,
  maximum: 10,
  exclusive_minimum: true,
  exclusive_maximum: false,
  choices: [],
  choice_words: {},
  nullable: false,
  length: null,
  default: 3.5,
  level: "clinical",
  display_unit: "N·m",
  display_factor: 1,
  between_trials: false,
  source: "",
  extension: false,
};
const beta: ParamField = {
  ...tau0,
  name: "beta",
  label: "Phase time limits beta",
  kind: "numbers",
  unit: "s",
  maximum: null,
  nullable: true,
  length: 2,
  default: null,
};
const levels: ParamField = {
  ...tau0,
  name: "n_levels",
  label: "Levels N",
  kind: "integer",
  unit: "",
  minimum: 1,
  maximum: null,
  exclusive_minimum: false,
  default: 4,
};
const onset: ParamField = {
  ...tau0,
  name: "onset",
  label: "Onset",
  kind: "choice",
  choices: ["after_timeout", "immediate", "auto"],
  default: "auto",
};

describe("parseParam", () => {
  it("accepts tau0 inside (0, 10] N·m and keeps the number", () => {
    expect(parseParam(tau0, "3.5")).toEqual({ value: 3.5, error: null });
    expect(parseParam(tau0, "2,5")).toEqual({ value: 2.5, error: null }); // a decimal comma
    expect(parseParam(tau0, " 2.5 ")).toEqual({ value: 2.5, error: null });
    expect(parseParam(tau0, "2,5,1").error).toMatch(/must be a number/);
    expect(parseParam(tau0, "10").error).toBeNull();
  });
  it("refuses tau0 out of range with a message naming the range, never clamps", () => {
    const r = parseParam(tau0, "25");
    expect(r.value).toBe(25);
    expect(r.error).toBe("Maximum assistance tau0 must be more than 0 and at most 10 N·m: 25 is too high");
    expect(parseParam(tau0, "0").error).toBe(
      "Maximum assistance tau0 must be more than 0 and at most 10 N·m: 0 is too low",
    );
    expect(parseParam(tau0, "-1").error).not.toBeNull();
  });
  it("refuses text, empty and NaN", () => {
    expect(parseParam(tau0, "abc").error).toMatch(/must be a number/);
    expect(parseParam(tau0, "").error).toMatch(/required/);
    expect(parseParam(tau0, "NaN").error).toMatch(/must be a number/);
  });
  it("integers must be whole", () => {
    expect(parseParam(levels, "2.5").error).toMatch(/whole number/);
    expect(parseParam(levels, "0").error).toMatch(/must be at least 1: 0 is too low/);
    expect(parseParam(levels, "4")).toEqual({ value: 4, error: null });
  });
  it("a list needs one value per phase; empty means the task default", () => {
    expect(parseParam(beta, "")).toEqual({ value: null, error: null });
    expect(parseParam(beta, "30, 60")).toEqual({ value: [30, 60], error: null });
    expect(parseParam(beta, "30").error).toMatch(/needs 2 values/);
    expect(parseParam(beta, "30, -1").error).toMatch(/too low/);
  });
  it("choices must be offered ones", () => {
    expect(parseParam(onset, "immediate").error).toBeNull();
    expect(parseParam(onset, "never").error).toMatch(/one of/);
  });
  it("pre-fills the paper's defaults", () => {
    expect(initialText(tau0)).toBe("3.5");
    expect(initialText(beta)).toBe("");
    expect(initialText({ ...beta, default: [30, 60, 60] })).toBe("30, 60, 60");
  });
});

describe("validatePatient", () => {
  const ok = {
    ...emptyPatient,
    mrn: "MRN-001",
    display_name: "J. D.",
    birth_year: "1958",
    sex: "male",
    weight_kg: "82",
    height_cm: "176",
    affected_side: "right",
    onset_months: "6",
  };
  it("passes a complete patient", () => {
    expect(validatePatient(ok, new Date("2026-12-13"))).toEqual({});
  });
  it("names every bad field", () => {
    const e = validatePatient(
      { ...ok, mrn: "x", birth_year: "2100", weight_kg: "5", height_cm: "", sex: "", onset_months: "-2" },
      new Date("2026-12-13"),
    );
    expect(Object.keys(e).sort()).toEqual(["birth_year", "height_cm", "mrn", "onset_months", "sex", "weight_kg"]);
    expect(e.weight_kg).toMatch(/20 to 300 kg/);
    expect(e.height_cm).toMatch(/required/);
  });
  it("refuses MRN characters the API refuses", () => {
    expect(validatePatient({ ...ok, mrn: "-abc" }).mrn).toBeDefined();
    expect(validatePatient({ ...ok, mrn: "AB C" }).mrn).toBeDefined();
  });
});

describe("a parameter in radians is shown and taken in degrees", () => {
  const rom = {
    name: "range_of_motion",
    label: "Range of motion",
    kind: "number",
    group: "protocol",
    help: "",
    unit: "rad",
    minimum: 0,
    maximum: Math.PI,
    exclusive_minimum: true,
    exclusive_maximum: false,
    choices: [],
    choice_words: {},
    nullable: true,
    length: null,
    level: "advanced",
    default: null,
    display_unit: "°",
    display_factor: 180 / Math.PI,
    between_trials: false,
    source: "",
    extension: false,
  } satisfies ParamField;

  it("shows degrees, bounds included, and sends radians", () => {
    const shown = shownField(rom);
    expect(shown.unit).toBe("°");
    expect(shown.maximum).toBe(180);
    const p = parseParam(shown, "90");
    expect(p.error).toBeNull();
    expect(storedValue(rom, p.value)).toBeCloseTo(Math.PI / 2, 12);
    expect(storedValue(rom, 180)).toBeLessThanOrEqual(Math.PI); // the top of the range is taken
    expect(parseParam(shown, "200").error).toContain("180");
  });

  it("a converted default reads to 4 significant digits (40 N·m/rad: 0.6981 N·m/°)", () => {
    const kp = { ...rom, unit: "N·m/rad", display_unit: "N·m/°", display_factor: Math.PI / 180, default: 40 };
    expect(initialText(shownField(kp))).toBe("0.6981");
    expect(initialText(shownField({ ...kp, default: [40, 20] }))).toBe("0.6981, 0.3491");
  });

  it("leaves a field without another reading unit as it is", () => {
    const s = { ...rom, unit: "s", display_unit: "s", display_factor: 1 };
    expect(shownField(s)).toBe(s);
    expect(storedValue(s, 3)).toBe(3);
  });
});
