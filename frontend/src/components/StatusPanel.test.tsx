import { cleanup, render, screen } from "@testing-library/react";
import { afterEach, describe, expect, it } from "vitest";
import type { Device, Measure } from "../api/client";
import { type LiveMessage, StatusPanel } from "./StatusPanel";

const m = (name: string, label: string, unit: string, fmt: string, level = "clinical"): Measure =>
  ({ name, label, unit, fmt, level, help: "", type: "float", optional: false }) as unknown as Measure;
const EXO = {
  id: "exoskeleton",
  result_noun: "trial",
  summary_measure: "fa",
  signals: [{ name: "t" }, { name: "state" }],
  measures: [
    m("index", "Trial", "", "d"),
    m("kind", "Kind", "", "s"),
    m("completion_time_s", "Time", "s", ".1f"),
    m("q_rms", "Movement error", "", ".3f", "advanced"),
    m("fa", "Functional ability", "0-4", ".2f"),
  ],
} as unknown as Device;
const EE = {
  id: "end_effector",
  result_noun: "lap",
  summary_measure: "mae_mm",
  signals: [{ name: "t" }, { name: "d" }],
  measures: [
    m("index", "Lap", "", "d"),
    m("lap_time_s", "Lap time", "s", ".1f"),
    m("mae_mm", "Mean distance from the path", "mm", ".1f"),
    m("anaf_n", "Mean guiding force", "N", ".2f"),
  ],
} as unknown as Device;

const base: LiveMessage = {
  status: "running",
  state: "Q4",
  state_name: "elbow flexion (table to mouth)",
  time_in_state_s: 2.345,
  trial: 3,
  trials: 10,
  assist: true,
  latest_torque_nm: 1.234,
  tau_aan_nm: 2.5,
  last_fa: 1.75,
  last_trial: { index: 2, completion_time_s: 41.2, q_rms: 0.321, theta_t: 0.55, theta_p: 0.62, fa: 1.75 },
};

afterEach(cleanup);

describe("StatusPanel", () => {
  it("says the state in words, the trial of N, assistance and its torque, the last FA and its measures", () => {
    render(<StatusPanel msg={base} spec={EXO} />);
    expect(screen.getByTestId("status").textContent).toBe("Running");
    expect(screen.getByTestId("state").textContent).toBe("Bringing the bottle to the mouth (elbow flexion)");
    expect(screen.getByTestId("state").dataset.state).toBe("Q4"); // the code, as research detail
    expect(screen.getByTestId("trial").textContent).toBe("Trial 3 of 10");
    expect(screen.getByTestId("assist").textContent).toBe("On, 1.23 N·m");
    expect(screen.getByTestId("last-fa").textContent).toBe("1.75 / 4");
    expect(screen.getByTestId("fa-inputs").textContent).toBe("time 41.2 s"); // research detail stays out
    expect(screen.getByText("2.3 s")).toBeTruthy();
  });
  it("shows the reason of a protective stop", () => {
    render(
      <StatusPanel msg={{ ...base, status: "paused", reason: "protective stop: torque sensor NaN" }} spec={EXO} />,
    );
    expect(screen.getByTestId("status").textContent).toBe("Paused");
    expect(screen.getByTestId("reason").textContent).toMatch(/torque sensor NaN/);
  });
  it("after a stop names the trial it cut short, and the last finished one's result", () => {
    const last = { index: 2, fa: 3.99, completion_time_s: 3.3 };
    const ended = { ...base, status: "e_stopped", trial: 3, trials: 3, cut_short: true, last_trial: last };
    render(<StatusPanel msg={{ ...ended, last_trial_index: 2, reason: "emergency stop by A. Smith" }} spec={EXO} />);
    expect(screen.getByTestId("trial").textContent).toBe("Trial 3 of 3 — cut short by the stop, not scored");
    expect(screen.getByText(/Last finished trial \(T2\)/)).toBeTruthy();
    expect(screen.getByTestId("last-fa").textContent).toBe("3.99 / 4");
    expect(screen.queryByTestId("state")).toBeNull(); // an ended session is in no state
  });
  it("before any trial and without FA shows dashes, not zeros", () => {
    render(<StatusPanel msg={{ ...base, trial: 0, last_fa: null, last_trial: null, assist: false }} spec={EXO} />);
    expect(screen.getByTestId("trial").textContent).toBe("Trial 1 of 10");
    expect(screen.getByTestId("last-fa").textContent).toBe("—");
    expect(screen.getByTestId("assist").textContent).toBe("Off");
  });
  it("assistance is Off while paused, whatever the last torque was", () => {
    render(<StatusPanel msg={{ ...base, status: "paused", assist: true, latest_torque_nm: 0.25 }} spec={EXO} />);
    expect(screen.getByTestId("assist").textContent).toBe("Off");
  });
  it("assistance is Off when the device gives none, even with a torque on the joint", () => {
    render(<StatusPanel msg={{ ...base, assist: false, assistance: "off", latest_torque_nm: 0.14 }} spec={EXO} />);
    expect(screen.getByTestId("assist").textContent).toBe("Off");
  });
  it("a torque against the direction of the phase is shown as its size, never a negative On", () => {
    render(<StatusPanel msg={{ ...base, assist: true, assistance: "on", latest_torque_nm: -0.29 }} spec={EXO} />);
    expect(screen.getByTestId("assist").textContent).toBe("On, 0.29 N·m");
  });
  it("a resisting torque (negative tau_AAN, k > 1) says Resisting", () => {
    render(
      <StatusPanel msg={{ ...base, assistance: "resisting", tau_aan_nm: -0.7, latest_torque_nm: -0.7 }} spec={EXO} />,
    );
    expect(screen.getByTestId("assist").textContent).toBe("Resisting, 0.70 N·m");
  });
  it("without the server's assistance field it is derived the same way", () => {
    render(<StatusPanel msg={{ ...base, tau_aan_nm: -0.7, latest_torque_nm: 0.7 }} spec={EXO} />);
    expect(screen.getByTestId("assist").textContent).toBe("Resisting, 0.70 N·m");
  });
  it("the end effector is Off while paused and shows no force", () => {
    render(<StatusPanel msg={{ ...base, status: "paused", latest_force_n: 3.21 }} spec={EE} />);
    expect(screen.getByTestId("assist").textContent).toBe("Off");
  });
  it("the end effector shows force in N", () => {
    render(<StatusPanel msg={{ ...base, state: "Q0", latest_force_n: 3.21 }} spec={EE} />);
    expect(screen.getByTestId("assist").textContent).toBe("On, 3.2 N");
  });
  it("a lap speaks of laps and its own measures, not FA", () => {
    const lap = {
      ...base,
      tau_aan_nm: null,
      last_fa: null,
      latest_force_n: 4.2,
      trials: 6,
      last_trial: { index: 2, lap_time_s: 6.1, mae_mm: 11.23, anaf_n: 0.49 },
    };
    render(<StatusPanel msg={lap} spec={EE} />);
    expect(screen.getByTestId("trial").textContent).toBe("Lap 3 of 6");
    expect(screen.getByTestId("last-fa").textContent).toBe("11.2 mm");
    expect(screen.getByTestId("fa-inputs").textContent).toBe("lap time 6.1 s, mean guiding force 0.49 N");
    expect(screen.queryByText(/tau_AAN/)).toBeNull();
    expect(screen.queryByTestId("state")).toBeNull(); // no automaton state ("Q0 — Rest") for a lap
    expect(screen.getByText(/Last finished lap \(L2\): mean distance from the path/)).toBeTruthy();
  });
  it("waits politely without a message", () => {
    render(<StatusPanel msg={null} spec={EXO} />);
    expect(screen.getByText(/Waiting/)).toBeTruthy();
  });
});
