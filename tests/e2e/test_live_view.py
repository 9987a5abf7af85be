"""The live view on an ordinary PC (issue 30), in Debian's Chromium with its software
rasterizer (no GPU, as many clinic PCs and thin clients), beside real-time sessions on the real
server:

- the e-stop answers within 300 ms (the key press to the API's answer that the stop is in force)
  at 0, 0.7, 2 and 4 s after the live page shows its e-stop button, while the viewer's
  WebAssembly compiles and starts (its frame runs in a renderer process of its own);
- the view follows the live edge: its lag (``data-viewer-lag-s``) has a p95 of at most 1 s over
  60 s after its first 15 s; a page opened 25 s into a session is within 1 s of live in 6 s;
- at 1024x768 the e-stop, the status and at least 250 px of the live view (the torque plot
  first) are above the fold.

The figures are printed and written to test-artifacts/live-view.txt (bench/README.md, "The live
view on a PC without a GPU")."""

from __future__ import annotations

import statistics
import time
from typing import Any

import httpx
import pytest
from playwright.sync_api import Page, expect

from tests.e2e.conftest import ROOT, api, login, shot, viewer_frame
from tests.e2e.test_estop import LATENCY, MARK, patient, start, wait_status
from tests.serving import Server

__all__ = ["patient"]  # the fixture: a slow demo patient, no session of it left running

FIGURES = ROOT / "test-artifacts" / "live-view.txt"
#: keypress to the API's answer, at every moment (issue 30, point 4)
ESTOP_BOUND_MS = 300.0
#: after the e-stop button appears (s): while the viewer loads, compiles, starts, opens the data
ESTOP_AT_S = (0.0, 0.7, 2.0, 4.0)
#: the lag's bound (s, p95) and how long it is sampled, after how long a warm-up (s)
LAG_P95_S, LAG_WATCH_S, LAG_WARMUP_S = 1.0, 60.0, 15.0
#: a page opened this far into a session (s) is within 1 s of live this soon after (s)
REOPEN_AT_S, REOPEN_WITHIN_S = 25.0, 6.0

#: main-thread tasks over 50 ms, counted from the page's start (the Long Tasks API)
LONG_TASKS = """
window.__longTasks = [];
try {
  new PerformanceObserver((list) => {
    for (const e of list.getEntries()) window.__longTasks.push([e.startTime, e.duration]);
  }).observe({ type: "longtask", buffered: true });
} catch (e) {}
"""


def _write(lines: list[str]) -> None:
    FIGURES.parent.mkdir(parents=True, exist_ok=True)
    with FIGURES.open("a") as f:
        f.write("\n".join(lines) + "\n")
    print("\n" + "\n".join(lines))


def _lag(page: Page) -> float | None:
    got = page.locator(".viewer-lag").get_attribute("data-viewer-lag-s", timeout=2_000)
    return float(got) if got else None


@pytest.mark.timing
def test_the_e_stop_answers_within_300_ms_while_the_viewer_starts(
    page: Page, server: Server, patient: dict[str, Any]
) -> None:
    """Each time on a page loaded afresh (the viewer starts from nothing: the worst case), with
    the focus where the page load leaves it, Esc; then once more with a click of the button."""
    login(page)
    seen: list[tuple[str, float, float]] = []
    with api(server) as c:
        for how, at_s in [("key", s) for s in ESTOP_AT_S] + [("click", 2.0)]:
            sid = start(c, patient["id"])
            page.goto(f"/sessions/{sid}/live")
            button = page.get_by_test_id("estop")
            expect(button).to_be_enabled()
            shown = time.monotonic()
            page.evaluate(MARK)
            page.evaluate("performance.clearResourceTimings()")
            time.sleep(max(0.0, at_s - (time.monotonic() - shown)))
            url = f"/sessions/{sid}/estop"
            with page.expect_response(lambda r, url=url: r.url.endswith(url)) as rsp:
                if how == "key":
                    page.keyboard.press("Escape")
                else:
                    button.click()
            assert rsp.value.status == 202
            ms = float(page.wait_for_function(LATENCY, timeout=5_000).json_value())
            seen.append((how, at_s, ms))
            assert wait_status(c, sid, {"e_stopped"}) == "e_stopped"
    lines = ["e-stop while the viewer starts (the page loaded afresh; key or click to the answer):"]
    lines += [
        f"  {how} at {at:.1f} s after the button appeared: {ms:.0f} ms" for how, at, ms in seen
    ]
    _write(lines)
    assert all(ms <= ESTOP_BOUND_MS for _, _, ms in seen), lines


def _open_live(page: Page, sid: int) -> float:
    """Open the session's live page as a therapist does, from the patients list through the
    banner's link; the monotonic time of the click."""
    page.get_by_role("navigation", name="Main").get_by_role("link", name="Patients").click()
    expect(page.get_by_role("heading", name="Patients")).to_be_visible()
    link = page.get_by_role("region", name="Active sessions: emergency stop").get_by_role(
        "link", name=f"Session {sid}"
    )
    t = time.monotonic()
    link.click()
    return t


@pytest.mark.timing
def test_the_live_view_follows_the_live_edge_and_a_page_opened_late_starts_there(
    page: Page, server: Server, patient: dict[str, Any]
) -> None:
    page.add_init_script(LONG_TASKS)
    page.set_viewport_size({"width": 1024, "height": 768})
    login(page)
    with api(server) as c:
        sid = start(c, patient["id"])
        started = time.monotonic()
        expect(page.get_by_role("heading", name="Patients")).to_be_visible()
        time.sleep(max(0.0, REOPEN_AT_S - (time.monotonic() - started)))
        # opened 25 s into the session: within 1 s of live in 6 s
        clicked = _open_live(page, sid)
        live_after: float | None = None
        while time.monotonic() - clicked < 20:
            lag = _lag(page)
            if lag is not None and lag <= 1.0:
                live_after = time.monotonic() - clicked
                break
            time.sleep(0.1)
        assert c.get(f"/sessions/{sid}").json()["status"] == "running"

        # then followed: the lag sampled twice a second for 60 s after a 15 s warm-up
        opened = time.monotonic()
        lags: list[tuple[float, float]] = []
        while time.monotonic() - opened < LAG_WARMUP_S + LAG_WATCH_S:
            lag = _lag(page)
            if lag is not None:
                lags.append((time.monotonic() - started, lag))
            time.sleep(0.5)
        assert c.get(f"/sessions/{sid}").json()["status"] == "running", "the session ended early"
        # the layout at 1024x768 (the tablet size): above the fold
        fold = page.viewport_size["height"] if page.viewport_size else 768
        estop = page.get_by_test_id("estop").bounding_box()
        status = page.get_by_test_id("session-status").bounding_box()
        view = page.get_by_test_id("rerun-viewer").bounding_box()
        assert estop and status and view
        shot(page, "live-1024x768-following")
        long_tasks = page.evaluate("window.__longTasks || []")
        c.post(f"/sessions/{sid}/estop")
    watched = [lag for at, lag in lags if at - (opened - started) >= LAG_WARMUP_S]
    p95 = statistics.quantiles(watched, n=20)[-1] if len(watched) >= 20 else max(watched)
    minutes = (time.monotonic() - started) / 60
    lines = [
        f"live view (1024x768, session {sid}, {len(watched)} samples after the warm-up):",
        f"  opened {REOPEN_AT_S:.0f} s into the session: within 1 s of live after "
        + (f"{live_after:.1f} s" if live_after is not None else "never (20 s)"),
        f"  lag p95 {p95:.2f} s, median {statistics.median(watched):.2f} s, "
        f"max {max(watched):.2f} s",
        "  lag at "
        + ", ".join(f"{at:.0f} s: {lag:.2f}" for at, lag in lags[:: max(1, len(lags) // 8)]),
        f"  main-thread long tasks: {len(long_tasks) / minutes:.1f} a minute, longest "
        + (f"{max(d for _, d in long_tasks):.0f} ms" if long_tasks else "none"),
        f"  above the fold (768 px): e-stop {estop['y'] + estop['height']:.0f}, status "
        f"{status['y'] + status['height']:.0f}, "
        f"view {view['y']:.0f}-{view['y'] + view['height']:.0f}",
    ]
    _write(lines)
    assert live_after is not None and live_after <= REOPEN_WITHIN_S, lines
    assert p95 <= LAG_P95_S, lines
    assert estop["y"] + estop["height"] <= fold and status["y"] + status["height"] <= fold
    assert fold - view["y"] >= 250, lines  # at least 250 px of the live view
    # the torque plot first: the viewer's top panel is the assistance
    expect(viewer_frame(page).locator("canvas").first).to_be_visible()


def test_a_finished_session_still_shows_its_view_after_an_e_stop_without_a_reload(
    page: Page, server: Server, patient: dict[str, Any]
) -> None:
    """Point 5: after an e-stop the live page keeps the viewer it had (its last picture, the
    stop marked on it): no reload, no new viewer."""
    login(page)
    with api(server) as c:
        sid = start(c, patient["id"])
        page.goto(f"/sessions/{sid}/live")
        frame = page.locator(".rerun-viewer iframe")
        expect(viewer_frame(page).locator("canvas").first).to_be_visible(timeout=90_000)
        frame.evaluate("f => { f.dataset.kept = 'yes' }")
        # at 1280x800, with the e-stop banner shown, the whole view is in the window (point 6)
        view = page.get_by_test_id("rerun-viewer").bounding_box()
        assert view and view["y"] >= 0 and view["y"] + view["height"] <= 800, view
        navigations: list[str] = []
        page.on("framenavigated", lambda f: navigations.append(f.url))
        time.sleep(2.0)
        page.get_by_test_id("estop").click()
        assert wait_status(c, sid, {"e_stopped"}) == "e_stopped"
        expect(page.get_by_test_id("session-status")).to_have_text("Emergency-stopped")
        time.sleep(2.0)  # the recording's end reaches the viewer
        expect(frame).to_have_attribute("data-kept", "yes")
        expect(page.locator(".viewer-loading")).to_have_count(0)
        assert navigations == [], navigations  # neither the page nor its viewer loaded again
        shot(page, "live-after-e-stop")
        r = httpx.get(
            f"{server.base}/api/v1/sessions/{sid}/viewer", headers=c.headers, timeout=10
        ).json()
        assert r["mode"] == "recording"


def test_a_viewer_frame_navigated_away_gets_nothing_more_and_is_closed(
    page: Page, server: Server, patient: dict[str, Any]
) -> None:
    """The sandbox does not stop a frame navigating itself: a document that replaced the viewer's
    has neither the nonce of its URL nor the channel the recording goes through, and the page
    closes the viewer as soon as its frame loads a second time (docs/security.md)."""
    login(page)
    with api(server) as c:
        sid = start(c, patient["id"])
        page.goto(f"/sessions/{sid}/live")
        expect(viewer_frame(page).locator("canvas").first).to_be_visible(timeout=90_000)
        (inner,) = [f for f in page.frames if "/frame.html" in f.url]
        inner.evaluate("() => { location.href = 'about:blank'; }")
        expect(page.get_by_role("alert")).to_contain_text("the viewer's frame left the viewer")
        expect(page.locator(".rerun-viewer iframe")).to_have_count(0)
        # the session itself is untouched: the e-stop and the status still work
        expect(page.get_by_test_id("session-status")).to_have_text("Running")
        page.keyboard.press("Escape")
        assert wait_status(c, sid, {"e_stopped"}) == "e_stopped"


#: in the page: when the status badge first reads ``words`` (performance.now()), watched from now
WATCH_BADGE = """(words) => {
  window.__badgeAt = null;
  const badge = document.querySelector('[data-testid=session-status]');
  new MutationObserver(() => {
    if (window.__badgeAt == null && badge.textContent === words)
      window.__badgeAt = performance.now();
  }).observe(badge, { childList: true, characterData: true, subtree: true });
}"""
#: the end of the last answer to a POST of ``path`` (performance.now()), or null
ANSWERED = """(path) => {
  const r = performance.getEntriesByType('resource').filter((e) => e.name.endsWith(path));
  return r.length ? r[r.length - 1].responseEnd : null;
}"""


@pytest.mark.timing
def test_pause_and_resume_say_so_at_once_and_show_within_300_ms_of_being_taken(
    page: Page, server: Server, patient: dict[str, Any]
) -> None:
    """Issue 32, point 4: the button says "Pausing…" as soon as it is pressed; the status shows
    "Paused" (then "Running") within 300 ms of the service's answer that the loop has it."""
    login(page)
    seen: list[tuple[str, float]] = []
    with api(server) as c:
        sid = start(c, patient["id"])
        page.goto(f"/sessions/{sid}/live")
        expect(page.get_by_test_id("session-status")).to_have_text("Running")
        time.sleep(1.0)
        for button, words, path in (
            ("Pause", "Paused", f"/sessions/{sid}/pause"),
            ("Resume", "Running", f"/sessions/{sid}/resume"),
        ):
            page.evaluate(WATCH_BADGE, words)
            page.evaluate("performance.clearResourceTimings()")
            page.get_by_role("button", name=button, exact=True).click()
            expect(page.get_by_test_id("session-status")).to_have_text(words)
            answered = float(page.wait_for_function(ANSWERED, arg=path).json_value())
            shown = float(page.evaluate("window.__badgeAt"))
            seen.append((words, shown - answered))
        c.post(f"/sessions/{sid}/estop")
    lines = ["pause and resume: the status shown after the service's answer"]
    lines += [f"  {words}: {ms:.0f} ms" for words, ms in seen]
    _write(lines)
    assert all(ms <= 300 for _, ms in seen), lines
