"""The emergency stop that cannot be lost (issue 13, point 3): while a session of the signed-in
therapist runs, every page shows a banner naming it with an Emergency stop button, and Esc or
Ctrl+Shift+E e-stops it whatever has the keyboard focus. Real Chromium, real server, real-time
sessions. The latency figures are printed and written to test-artifacts/estop-latency.txt."""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from playwright.sync_api import Page, expect

from tests.e2e.conftest import ROOT, SHOTS, api, login
from tests.serving import Server

BANNER = "Active sessions: emergency stop"
LATENCY_FILE = ROOT / "test-artifacts" / "estop-latency.txt"
API_RUNS = 20  # e-stops of as many real-time sessions, timed with httpx
BROWSER_RUNS = 3  # of each: key press and button click


def realtime(pid: int, trials: int = 10) -> dict[str, Any]:
    """Ten real-time trials of a slow virtual patient: it runs for minutes, through any test."""
    return {
        "patient_id": pid,
        "device": "exoskeleton",
        "task": "table_to_mouth",
        "controller": "fasf_aan",
        "trials": trials,
        "speed": "realtime",
        "sim_profile": "P05",
    }


def wait_status(c: httpx.Client, sid: int, statuses: set[str], timeout: float = 30) -> str:
    end = time.monotonic() + timeout
    while True:
        status = str(c.get(f"/sessions/{sid}").json()["status"])
        if status in statuses or time.monotonic() > end:
            return status
        time.sleep(0.1)


def start(c: httpx.Client, pid: int) -> int:
    sid = int(c.post("/sessions", json=realtime(pid)).json()["id"])
    r = c.post(f"/sessions/{sid}/start")
    assert r.status_code == 202 and r.json()["status"] == "running", r.text
    return sid


def end_all(c: httpx.Client) -> None:
    """E-stop whatever is still active (a failed test leaves no device unit taken)."""
    for s in c.get("/sessions", params={"active": "true"}).json():
        c.post(f"/sessions/{s['id']}/estop")
        wait_status(c, s["id"], {"e_stopped", "stopped", "completed", "failed"})


@pytest.fixture
def patient(server: Server) -> Iterator[dict[str, Any]]:
    with api(server) as c:
        end_all(c)
        yield c.get("/patients", params={"q": "DEMO-P05"}).json()["items"][0]
        end_all(c)


@pytest.fixture
def running(server: Server, patient: dict[str, Any]) -> int:
    with api(server) as c:
        return start(c, patient["id"])


def banner_names(page: Page, patient: dict[str, Any], sid: int) -> None:
    banner = page.get_by_role("region", name=BANNER)
    expect(banner).to_be_visible()
    item = banner.locator(f"[data-session-id='{sid}']")
    expect(item).to_contain_text(patient["display_name"])
    expect(item).to_contain_text(patient["mrn"])
    expect(item).to_contain_text(f"Session {sid}, Table to mouth (elbow)")
    expect(item.get_by_test_id("estop-banner-status")).to_have_text("Running")
    expect(item.get_by_role("button", name="Emergency stop")).to_be_enabled()


def ends_e_stopped(page: Page, server: Server, sid: int) -> None:
    with api(server) as c:
        assert wait_status(c, sid, {"e_stopped"}) == "e_stopped"
        s = c.get(f"/sessions/{sid}").json()
    assert "emergency stop by" in (s["status_reason"] or "")
    expect(page.get_by_test_id("estop-announcement")).to_contain_text("Emergency stop sent")
    expect(page.get_by_role("region", name=BANNER)).to_have_count(0, timeout=5_000)


def test_esc_in_the_patients_search_field_e_stops(
    page: Page, server: Server, patient: dict[str, Any], running: int
) -> None:
    login(page)
    banner_names(page, patient, running)
    search = page.get_by_label("Search by MRN or name")
    search.fill("DEMO")
    expect(search).to_be_focused()
    page.keyboard.press("Escape")
    ends_e_stopped(page, server, running)
    expect(search).to_have_value("DEMO")  # the key did nothing else


def test_esc_in_a_form_field_of_the_patient_page_e_stops(
    page: Page, server: Server, patient: dict[str, Any], running: int
) -> None:
    login(page)
    page.goto(f"/patients/{patient['id']}")
    banner_names(page, patient, running)
    score = page.get_by_label("Score")
    score.fill("12")
    expect(score).to_be_focused()
    page.keyboard.press("Escape")
    ends_e_stopped(page, server, running)


@pytest.mark.both_databases
def test_the_banner_names_the_session_on_every_page_and_ctrl_shift_e_in_a_select_stops(
    page: Page, server: Server, patient: dict[str, Any], running: int
) -> None:
    login(page)
    banner_names(page, patient, running)  # the patients list
    for w, h in ((1280, 800), (1024, 768)):
        page.set_viewport_size({"width": w, "height": h})
        banner = page.get_by_role("region", name=BANNER).bounding_box()
        header = page.locator("header.topbar").bounding_box()
        heading = page.get_by_role("heading", name="Patients").bounding_box()
        search = page.get_by_label("Search by MRN or name").bounding_box()
        assert banner and header and heading and search
        # in the flow above everything: it pushes the page down, covers none of its controls
        assert banner["y"] == 0 and banner["y"] + banner["height"] <= header["y"] + 0.5
        assert header["y"] + header["height"] <= heading["y"] and heading["y"] < search["y"]
        assert banner["width"] <= w and banner["height"] < h / 4, banner
        over = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
        assert over <= 1
        SHOTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(SHOTS / f"estop-banner-patients-{w}x{h}.png"))
    page.set_viewport_size({"width": 1280, "height": 800})
    page.goto(f"/patients/{patient['id']}")
    banner_names(page, patient, running)
    page.get_by_role("link", name="New session").click()
    banner_names(page, patient, running)
    task = page.get_by_label("Task")
    task.focus()
    expect(task).to_be_focused()
    page.keyboard.press("Control+Shift+E")
    ends_e_stopped(page, server, running)


def test_no_banner_without_an_active_session(
    page: Page, server: Server, patient: dict[str, Any]
) -> None:
    with api(server) as c:
        assert c.get("/sessions", params={"active": "true"}).json() == []
    estops: list[str] = []
    page.on("request", lambda r: estops.append(r.url) if r.url.endswith("/estop") else None)
    login(page)
    for path in ("/patients", f"/patients/{patient['id']}"):
        page.goto(path)
        page.wait_for_timeout(1_500)  # a poll or two
        expect(page.get_by_role("region", name=BANNER)).to_have_count(0)
        page.keyboard.press("Escape")
    page.wait_for_timeout(300)
    assert estops == []


#: in the page: the time of the last key press or click (the event's own time stamp) and the
#: end of the last POST /estop response, both on performance.now()'s clock
MARK = """() => {
  window.__at = null;
  const mark = (e) => { window.__at = e.timeStamp; };
  window.addEventListener('keydown', mark, true);
  window.addEventListener('click', mark, true);
}"""
LATENCY = """() => {
  const r = performance.getEntriesByType('resource').filter((e) => e.name.endsWith('/estop'));
  return r.length && window.__at != null ? r[r.length - 1].responseEnd - window.__at : null;
}"""


def figures(xs: list[float]) -> str:
    return f"median {statistics.median(xs):.1f} ms, max {max(xs):.1f} ms (n={len(xs)})"


@pytest.mark.timing
@pytest.mark.both_databases
def test_e_stop_latency_in_the_browser_and_at_the_api(
    page: Page, server: Server, patient: dict[str, Any], request: pytest.FixtureRequest
) -> None:
    browser: dict[str, list[float]] = {"key": [], "click": []}
    login(page)
    page.evaluate(MARK)
    with api(server) as c:
        for how in ["key", "click"] * BROWSER_RUNS:
            sid = start(c, patient["id"])
            item = page.get_by_role("region", name=BANNER).locator(f"[data-session-id='{sid}']")
            expect(item).to_be_visible()
            page.evaluate("performance.clearResourceTimings()")
            url = f"/sessions/{sid}/estop"
            with page.expect_response(lambda r, url=url: r.url.endswith(url)) as rsp:
                if how == "key":
                    page.get_by_label("Search by MRN or name").focus()
                    page.keyboard.press("Escape")
                else:
                    item.get_by_role("button", name="Emergency stop").click()
            assert rsp.value.status == 202
            # the resource entry is complete once the body has arrived: a moment after the headers
            ms = page.wait_for_function(LATENCY, timeout=5_000).json_value()
            assert ms > 0
            browser[how].append(float(ms))
            assert wait_status(c, sid, {"e_stopped"}) == "e_stopped"
            expect(item).to_have_count(0, timeout=5_000)

        # the API's own time: POST /estop with a kept-alive connection, 20 real-time sessions
        at_api: list[float] = []
        for _ in range(API_RUNS):
            sid = start(c, patient["id"])
            time.sleep(0.2)  # running its control loop
            t0 = time.perf_counter()
            r = c.post(f"/sessions/{sid}/estop")
            at_api.append((time.perf_counter() - t0) * 1000)
            assert r.status_code == 202, r.text
            assert wait_status(c, sid, {"e_stopped"}) == "e_stopped"
    db = request.node.callspec.params.get("server", "?")
    lines = [
        f"e-stop latency ({db}):",
        f"  browser, Esc to the e-stop response: {figures(browser['key'])}",
        f"  browser, button click to the e-stop response: {figures(browser['click'])}",
        f"  API, POST /estop seen by httpx: {figures(at_api)}",
    ]
    LATENCY_FILE.parent.mkdir(parents=True, exist_ok=True)
    with LATENCY_FILE.open("a") as f:
        f.write("\n".join(lines) + "\n")
    print("\n" + "\n".join(lines))
    # the handler itself takes about 2 ms (its audit row is written after the answer); what
    # spread remains is the machine's load, so the bound is on the median and, loosely, the max
    assert statistics.median(at_api) < 100, lines
    assert max(at_api) < 500, lines
    # the browser's path, key press or click to the API's answer: within the 300 ms of issue 30
    # at every moment (its test: test_live_view's, while the viewer starts); the median here
    # was 28-38 ms on a quiet machine, 123 ms on a CI host running ~5x slower
    assert statistics.median(browser["key"] + browser["click"]) < 300, lines
