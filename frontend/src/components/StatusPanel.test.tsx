import { afterEach, describe, expect, it } from "vitest";
import { cleanup, render, screen } from "@testing-library/react";
import { StatusPanel, type LiveMessage } from "./StatusPanel";

const base: LiveMessage = {
  status: "running", state: "Q4", state_name: "elbow flexion (table to mouth)", time_in_state_s: 2.345,
  trial: 3, trials: 10, assist: true, latest_torque_nm: 1.234, tau_aan_nm: 2.5, last_fa: 1.75,
  last_trial: { index: 2, completion_time_s: 41.2, q_rms: 0.321, theta_t: 0.55, theta_p: 0.62 },
};

afterEach(cleanup);

describe("StatusPanel", () => {
  it("says the state in words, the trial of N, assistance and its torque, the last FA and its inputs", () => {
    render(<StatusPanel msg={base} device="exoskeleton" />);
    expect(screen.getByTestId("status").textContent).toBe("Running");
    expect(screen.getByTestId("state").textContent).toMatch(/Q4 — Bringing the bottle to the mouth/);
    expect(screen.getByTestId("trial").textContent).toBe("Trial 3 of 10");
    expect(screen.getByTestId("assist").textContent).toBe("On, 1.23 N·m");
    expect(screen.getByTestId("last-fa").textContent).toBe("1.75 / 4");
    expect(screen.getByTestId("fa-inputs").textContent).toMatch(/time 41\.2 s, q_rms 0\.321/);
    expect(screen.getByText("2.3 s")).toBeTruthy();
  });
  it("shows the reason of a protective stop", () => {
    render(<StatusPanel msg={{ ...base, status: "paused", reason: "protective stop: torque sensor NaN" }} device="exoskeleton" />);
    expect(screen.getByTestId("status").textContent).toBe("Paused");
    expect(screen.getByTestId("reason").textContent).toMatch(/torque sensor NaN/);
  });
  it("before any trial and without FA shows dashes, not zeros", () => {
    render(<StatusPanel msg={{ ...base, trial: 0, last_fa: null, last_trial: null, assist: false }} device="exoskeleton" />);
    expect(screen.getByTestId("trial").textContent).toBe("Trial 1 of 10");
    expect(screen.getByTestId("last-fa").textContent).toBe("—");
    expect(screen.getByTestId("assist").textContent).toBe("Off");
  });
  it("assistance is Off while paused, whatever the last torque was", () => {
    render(<StatusPanel msg={{ ...base, status: "paused", assist: true, latest_torque_nm: 0.25 }} device="exoskeleton" />);
    expect(screen.getByTestId("assist").textContent).toBe("Off");
  });
  it("assistance is Off when the device gives none, even with a torque on the joint", () => {
    render(<StatusPanel msg={{ ...base, assist: false, assistance: "off", latest_torque_nm: 0.14 }} device="exoskeleton" />);
    expect(screen.getByTestId("assist").textContent).toBe("Off");
  });
  it("a torque against the direction of the phase is shown as its size, never a negative On", () => {
    render(<StatusPanel msg={{ ...base, assist: true, assistance: "on", latest_torque_nm: -0.29 }} device="exoskeleton" />);
    expect(screen.getByTestId("assist").textContent).toBe("On, 0.29 N·m");
  });
  it("a resisting torque (negative tau_AAN, k > 1) says Resisting", () => {
    render(<StatusPanel msg={{ ...base, assistance: "resisting", tau_aan_nm: -0.7, latest_torque_nm: -0.7 }} device="exoskeleton" />);
    expect(screen.getByTestId("assist").textContent).toBe("Resisting, 0.70 N·m");
  });
  it("without the server's assistance field it is derived the same way", () => {
    render(<StatusPanel msg={{ ...base, tau_aan_nm: -0.7, latest_torque_nm: 0.7 }} device="exoskeleton" />);
    expect(screen.getByTestId("assist").textContent).toBe("Resisting, 0.70 N·m");
  });
  it("the end effector is Off while paused and shows no force", () => {
    render(<StatusPanel msg={{ ...base, status: "paused", latest_force_n: 3.21 }} device="end_effector" />);
    expect(screen.getByTestId("assist").textContent).toBe("Off");
  });
  it("the end effector shows force in N", () => {
    render(<StatusPanel msg={{ ...base, state: "Q0", latest_force_n: 3.21 }} device="end_effector" />);
    expect(screen.getByTestId("assist").textContent).toBe("On, 3.2 N");
  });
  it("waits politely without a message", () => {
    render(<StatusPanel msg={null} device="exoskeleton" />);
    expect(screen.getByText(/Waiting/)).toBeTruthy();
  });
});
