"""Accessibility (issue 16, point 10), in Chromium against the real server: axe-core (the npm
package the dashboard locks, injected into each page) finds no serious or critical violation on
any page, and the main flow - log in, find a patient, start a session, e-stop, read the
results - is done with the keyboard alone."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from playwright.sync_api import Page, expect

from tests.e2e.conftest import DEMO_EMAIL, DEMO_PASSWORD, ROOT, api, login, shot, viewer_frame
from tests.e2e.test_dashboard import start_session
from tests.serving import Server

AXE = ROOT / "frontend" / "node_modules" / "axe-core" / "axe.min.js"
ADMIN = "demo.admin@reachassist.example"
#: the impacts that fail the suite (axe's scale: minor, moderate, serious, critical)
FAILING = ("serious", "critical")


def axe_violations(page: Page) -> list[dict[str, Any]]:
    """axe-core's serious and critical violations on the page as it stands (WCAG 2.x A/AA and
    best practices), each with its rule, help text and a few of the elements."""
    assert AXE.exists(), "axe-core is not installed: npm ci in frontend/ (make test does)"
    # evaluated by the browser's debugger protocol: the page's own script policy (no inline
    # script) stays in force and is what axe checks
    if not page.evaluate("typeof window.axe !== 'undefined'"):
        page.evaluate(AXE.read_text() + "\n;true")
    found: list[dict[str, Any]] = page.evaluate(
        """async () => {
          const r = await axe.run(document, { resultTypes: ["violations"] });
          return r.violations.map((v) => ({
            id: v.id, impact: v.impact, help: v.help,
            nodes: v.nodes.slice(0, 4).map((n) => n.target.join(" ")),
          }));
        }"""
    )
    return [v for v in found if v["impact"] in FAILING]


def _check(page: Page, name: str, seen: dict[str, list[dict[str, Any]]]) -> None:
    seen[name] = axe_violations(page)
    print(f"axe on {name}: {len(seen[name])} serious or critical")


def test_axe_finds_no_serious_or_critical_violation_on_any_page(page: Page, server: Server) -> None:
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P03"}).json()["items"][0]["id"]
        sid = start_session(
            c, "DEMO-P03", "exoskeleton/table_to_mouth/fasf_aan", 2, "as_fast_as_possible"
        )
        end = time.monotonic() + 120
        while c.get(f"/sessions/{sid}").json()["status"] in ("configured", "running", "paused"):
            assert time.monotonic() < end
            time.sleep(0.3)
        circle = start_session(
            c, "DEMO-P03", "end_effector/circle_tracking/motion_trend", 1, "as_fast_as_possible"
        )
    seen: dict[str, list[dict[str, Any]]] = {}
    page.goto("/login")
    expect(page.get_by_role("button", name="Log in")).to_be_visible()
    _check(page, "login", seen)
    page.get_by_label("E-mail").fill("nobody@c.example")
    page.get_by_label("Password").fill("wrong-password-1")
    page.get_by_role("button", name="Log in").click()
    expect(page.get_by_test_id("login-error")).to_be_visible()
    _check(page, "login with an error", seen)
    login(page)
    pages = {
        "patients": "/patients",
        "new patient": "/patients/new",
        "patient": f"/patients/{pid}",
        "edit patient": f"/patients/{pid}/edit",
        "new session": f"/patients/{pid}/sessions/new",
        "results": f"/sessions/{sid}",
        "circle results": f"/sessions/{circle}",
        "change password": "/password",
    }
    for name, path in pages.items():
        page.goto(path)
        page.wait_for_load_state("networkidle")
        expect(page.get_by_role("heading", level=1)).to_be_visible()
        _check(page, name, seen)
    # the form's errors, shown
    page.goto("/patients/new")
    page.get_by_role("button", name=re.compile("Save|Create")).first.click()
    _check(page, "new patient with errors", seen)
    # the recorded live view (the viewer streams: the network never idles)
    page.goto(f"/sessions/{sid}/live")
    viewer = viewer_frame(page)
    expect(viewer.locator("canvas").first).to_be_visible(timeout=90_000)
    expect(page.get_by_test_id("session-status")).to_have_text(re.compile(r"\w"))
    # the viewer's own hidden keyboard field is there, named, out of the Tab order
    field = viewer.locator("input").first
    expect(field).to_be_attached(timeout=60_000)
    expect(field).to_have_attribute("aria-label", "Viewer keyboard input")
    expect(field).to_have_attribute("tabindex", "-1")
    expect(page.locator(".rerun-viewer iframe")).to_have_attribute("title", "Rerun viewer")
    _check(page, "live (recording)", seen)
    # no keyboard trap: from inside the viewer (where a click puts the focus), Tab leaves it
    field.focus()
    assert page.evaluate("!!document.activeElement?.closest('.rerun-viewer')")  # its frame
    page.keyboard.press("Tab")
    assert page.evaluate("!document.activeElement?.closest('.rerun-viewer')")
    # leave through a light page: with no GPU the viewer's drawing holds this page's main thread
    # for seconds (docs/operations.md), which is not what this test measures
    page.goto("/patients")
    page.get_by_role("button", name="Log out").click()
    login(page, ADMIN, DEMO_PASSWORD)
    page.goto("/admin/users")
    expect(page.get_by_role("heading", name="Users", exact=True)).to_be_visible()
    _check(page, "users", seen)
    bad = {name: v for name, v in seen.items() if v}
    assert not bad, bad
    # and the checker does see a serious fault where there is one: an image with no text
    page.evaluate(
        "() => { const i = document.createElement('img'); i.src = '/favicon.ico';"
        " document.querySelector('main').append(i); }"
    )
    assert "image-alt" in [v["id"] for v in axe_violations(page)]


def _tab_to(page: Page, test: str, limit: int = 80) -> None:
    """Press Tab until the focused element passes ``test`` (a JavaScript expression on ``el``)."""
    for _ in range(limit):
        page.keyboard.press("Tab")
        if page.evaluate(
            f"(() => {{ const el = document.activeElement; return Boolean({test}); }})()"
        ):
            return
    raise AssertionError(f"Tab never reached an element where {test}")


def _focused_text(page: Page) -> str:
    return str(page.evaluate("document.activeElement?.textContent ?? ''"))


def test_the_main_flow_with_the_keyboard_alone(page: Page, server: Server) -> None:
    page.set_viewport_size({"width": 1024, "height": 768})
    page.goto("/login")
    expect(page.get_by_label("E-mail")).to_be_focused()  # the first field has the focus
    page.keyboard.type(DEMO_EMAIL)
    page.keyboard.press("Tab")
    page.keyboard.type(DEMO_PASSWORD)
    page.keyboard.press("Enter")
    expect(page.get_by_role("heading", name="Patients")).to_be_visible()

    # find a patient: the search field, then the patient's link
    _tab_to(page, "el.id === 'search'")
    page.keyboard.type("DEMO-P09")
    expect(page.get_by_role("link", name="DEMO-P09")).to_be_visible()
    _tab_to(page, "el.tagName === 'A' && el.textContent.trim() === 'DEMO-P09'")
    page.keyboard.press("Enter")
    expect(page.get_by_role("heading", name=re.compile("Demo patient P09"))).to_be_visible()

    # a new session for them, started from the form
    _tab_to(page, "el.tagName === 'A' && el.textContent.trim() === 'New session'")
    page.keyboard.press("Enter")
    expect(page.get_by_role("heading", name=re.compile("New session"))).to_be_visible()
    expect(page.get_by_label("Simulated profile")).to_have_value("P09")  # the patient's own
    _tab_to(page, "el.tagName === 'BUTTON' && el.textContent.trim() === 'Create and start'")
    page.keyboard.press("Enter")
    expect(page).to_have_url(re.compile(r"/sessions/\d+/live$"))
    expect(page.get_by_test_id("session-status")).to_have_text("Running", timeout=30_000)
    shot(page, "keyboard-live-running")

    # the emergency stop: Esc, from wherever the focus is
    page.keyboard.press("Tab")
    page.keyboard.press("Escape")
    expect(page.get_by_test_id("session-status")).to_have_text("Emergency-stopped", timeout=15_000)

    # the results, reached with the keyboard
    _tab_to(page, "el.tagName === 'A' && el.textContent.trim() === 'Results'")
    page.keyboard.press("Enter")
    expect(page).to_have_url(re.compile(r"/sessions/\d+$"))
    expect(page.get_by_role("heading", level=1)).to_contain_text("Demo patient P09")
    expect(page.get_by_text("Emergency-stopped").first).to_be_visible()
    shot(page, "keyboard-results")
    # the focus shows where it is
    page.keyboard.press("Tab")
    outline = page.evaluate("getComputedStyle(document.activeElement).outlineStyle")
    assert outline != "none"


def test_axe_is_the_locked_package(tmp_path: Path) -> None:
    """The checker is the version package-lock.json names (no copy kept in the repository)."""
    import json

    lock = json.loads((ROOT / "frontend" / "package-lock.json").read_text())
    version = lock["packages"]["node_modules/axe-core"]["version"]
    assert f"axe v{version}" in AXE.read_text()[:200]


def test_a_skip_link_and_the_focus_on_the_new_page_after_navigation(
    page: Page, server: Server
) -> None:
    """Issue 32, point 7: the first Tab of a page reaches "Skip to the page's content"; after a
    link to another page the keyboard focus is on that page's content, not on its body."""
    login(page)
    page.goto("/patients")
    expect(page.get_by_role("heading", name="Patients")).to_be_visible()
    page.keyboard.press("Tab")
    skip = page.get_by_role("link", name="Skip to the page's content")
    expect(skip).to_be_focused()
    expect(skip).to_be_in_viewport()
    page.keyboard.press("Enter")
    assert page.evaluate("document.activeElement?.id") == "main"
    page.get_by_role("link", name="DEMO-P03").click()
    expect(page.get_by_role("heading", name="Demo patient P03")).to_be_visible()
    page.wait_for_timeout(200)
    assert page.evaluate("document.activeElement?.id") == "main"
