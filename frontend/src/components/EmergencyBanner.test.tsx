import { QueryClient, QueryClientProvider } from "@tanstack/react-query";
import { cleanup, fireEvent, render as renderDom, screen, waitFor } from "@testing-library/react";
import type { ReactElement } from "react";
import { MemoryRouter } from "react-router-dom";
import { afterEach, describe, expect, it, vi } from "vitest";

const calls = vi.hoisted(() => ({ active: [] as unknown[], posted: [] as number[] }));

vi.mock("../auth", () => ({ useAuth: () => ({ user: { id: 1, email: "t@x", role: "therapist" } }) }));
vi.mock("../api/client", () => ({
  errorMessage: (_b: unknown, f: string) => f,
  api: {
    GET: vi.fn(async () => ({ data: calls.active, response: { status: 200 } })),
    POST: vi.fn(async (_path: string, opts: { params: { path: { session_id: number } } }) => {
      calls.posted.push(opts.params.path.session_id);
      return { data: {}, response: { status: 202 } };
    }),
  },
}));

import { EmergencyBanner, isEstopKey } from "./EmergencyBanner";

/** as the app mounts it: inside its query library's provider (a fresh cache per test) */
const render = (ui: ReactElement) =>
  renderDom(<QueryClientProvider client={new QueryClient()}>{ui}</QueryClientProvider>);

const session = {
  id: 12,
  patient_id: 3,
  patient_mrn: "MRN-7",
  patient_display_name: "C. D.",
  therapist_id: 1,
  device: "exoskeleton",
  task: "table_to_mouth",
  controller: "fasf_aan",
  params: {},
  trials: 10,
  speed: "realtime",
  sim_profile: "P05",
  seed: 0,
  status: "running",
  status_reason: null,
  controller_version: "1",
  params_hash: "x",
  sim_model_version: "exo-1",
  created_at: "",
  started_at: "",
  ended_at: null,
};

afterEach(() => {
  cleanup();
  calls.active = [];
  calls.posted = [];
});

describe("isEstopKey", () => {
  it("is Escape and Ctrl+Shift+E, nothing else", () => {
    const k = (key: string, ctrlKey = false, shiftKey = false, code = "") =>
      isEstopKey({ key, code, ctrlKey, shiftKey });
    expect(k("Escape")).toBe(true);
    expect(k("E", true, true, "KeyE")).toBe(true);
    expect(k("e", true, false, "KeyE")).toBe(false);
    expect(k("e")).toBe(false);
    expect(k("Enter")).toBe(false);
  });
});

describe("EmergencyBanner", () => {
  it("names the patient and session; Esc in a field e-stops it and says so", async () => {
    calls.active = [session];
    render(
      <MemoryRouter>
        <EmergencyBanner />
        <input aria-label="Search" />
      </MemoryRouter>,
    );
    const banner = await screen.findByRole("region", { name: /emergency stop/i });
    expect(banner.textContent).toMatch(/C\. D\..*MRN-7.*Session 12, Table to mouth \(elbow\).*Running/);
    const field = screen.getByLabelText("Search");
    field.focus();
    const ev = new KeyboardEvent("keydown", { key: "Escape", bubbles: true, cancelable: true });
    field.dispatchEvent(ev);
    expect(ev.defaultPrevented).toBe(true);
    await waitFor(() => expect(calls.posted).toEqual([12])); // once, though window and document hear it
    expect(screen.getByTestId("estop-announcement").textContent).toMatch(/Emergency stop sent/);
  });
  it("shows nothing without an active session", async () => {
    render(
      <MemoryRouter>
        <EmergencyBanner />
      </MemoryRouter>,
    );
    await new Promise((r) => setTimeout(r, 50));
    expect(screen.queryByRole("region")).toBeNull();
    fireEvent.keyDown(document.body, { key: "Escape" });
    await new Promise((r) => setTimeout(r, 50));
    expect(calls.posted).toEqual([]);
  });
});
