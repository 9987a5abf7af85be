import { afterEach, describe, expect, it } from "vitest";
import { clinicToday, dateTime, day, setClinicTimeZone, timeZone, trialsInWords } from "./format";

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

describe("times in the clinic's time zone", () => {
  afterEach(() => setClinicTimeZone("UTC"));

  it("shows an instant in the clinic's zone, whatever this computer's", () => {
    setClinicTimeZone("Pacific/Honolulu");
    // 09:00 UTC on 1 Dec 2026 is 23:00 the day before in Honolulu
    // (in this computer's locale: "Nov 30, 2026, 11:00 PM" or "30 Nov 2026, 23:00")
    expect(dateTime("2026-12-01T09:00:00Z")).toMatch(/(30 Nov|Nov 30),? 2026.*(23:00|11:00\sPM) HST$/);
    expect(day("2026-12-01T09:00:00Z")).toMatch(/^(30 Nov 2026|Nov 30, 2026)$/);
    setClinicTimeZone("Europe/Paris");
    expect(dateTime("2026-12-01T09:00:00Z")).toMatch(/(1 Dec|Dec 1),? 2026.*10:00.*$/);
  });

  it("keeps a calendar date the same day in every zone", () => {
    for (const zone of ["Pacific/Kiritimati", "Pacific/Pago_Pago", "UTC"]) {
      setClinicTimeZone(zone);
      expect(day("2026-11-02")).toMatch(/^(2 Nov 2026|Nov 2, 2026)$/);
    }
  });

  it("gives today's date in the clinic", () => {
    setClinicTimeZone("UTC");
    expect(clinicToday()).toBe(new Date().toISOString().slice(0, 10));
    setClinicTimeZone("Pacific/Kiritimati"); // UTC+14: its day is ahead of or the same as Greenwich's
    expect(clinicToday() >= new Date().toISOString().slice(0, 10)).toBe(true);
    expect(clinicToday()).toMatch(/^\d{4}-\d{2}-\d{2}$/);
  });

  it("ignores a zone the browser does not know", () => {
    setClinicTimeZone("Europe/Paris");
    setClinicTimeZone("Mars/Olympus");
    expect(timeZone()).toBeUndefined();
  });
});
