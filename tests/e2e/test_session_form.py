"""The session form in a clinician's language (issue 16, point 5), in Chromium against the real
server: presets by severity from the patient's latest ARAT with the paper's values, degrees
where a person reads an angle, the research and simulation settings in an Advanced section; and
the live page saying when assistance will start while a phase waits for it."""

from __future__ import annotations

import itertools
import math
import re
import time

import pytest
from playwright.sync_api import Page, expect

from tests.e2e.conftest import DEMO_EMAIL, DEMO_PASSWORD, SHOTS, api, login, shot
from tests.e2e.test_dashboard import no_horizontal_overflow
from tests.serving import Server


def test_presets_by_severity_degrees_and_an_advanced_section(page: Page, server: Server) -> None:
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P12"}).json()["items"][0]["id"]
        r = c.post(
            f"/patients/{pid}/assessments",
            json={"instrument": "ARAT", "score": 12, "assessed_on": "2026-12-01"},
        )
        assert r.status_code == 201, r.text
    login(page)
    page.goto(f"/patients/{pid}/sessions/new")
    page.get_by_label("Task").select_option("table_to_mouth")
    presets = page.get_by_test_id("presets")
    # the latest ARAT (12 of 57) says severe: that preset is suggested and filled in, by name
    expect(presets).to_contain_text("Suggested for Demo patient P12: severe")
    expect(presets).to_contain_text("ARAT")
    expect(page.get_by_label("Severe (suggested)")).to_be_checked()
    expect(page.get_by_test_id("preset-applied")).to_contain_text("Severe preset")
    expect(page.get_by_test_id("preset-applied")).not_to_contain_text("seed 1")  # in words
    page.get_by_text("Source of the preset").click()  # where the values come from: one click
    expect(page.locator("details.source").first).to_contain_text("seed 1")
    onset = page.get_by_label("When assistance starts")
    expect(onset).to_have_value("after_timeout")
    expect(onset.locator("option:checked")).to_have_text(re.compile("After the phase's time limit"))
    expect(page.get_by_label("Maximum assistance")).to_have_value("3.5")
    # the research and simulation settings wait in the Advanced section, closed
    advanced = page.get_by_test_id("research-settings")
    expect(advanced).not_to_have_attribute("open", "")
    expect(page.get_by_label("Speed")).to_be_hidden()
    expect(page.get_by_label("Phase time limits")).to_be_hidden()
    for w, h in ((1280, 800), (1024, 768)):
        page.set_viewport_size({"width": w, "height": h})
        no_horizontal_overflow(page)
        shot(page, f"{w}x{h}-new-session-presets")
    page.set_viewport_size({"width": 1280, "height": 800})

    page.get_by_label("Mild").check()
    expect(onset).to_have_value("immediate")
    expect(page.get_by_test_id("preset-applied")).to_contain_text("Mild preset")
    onset.select_option("auto")
    expect(page.get_by_test_id("preset-applied")).to_contain_text("then changed")

    advanced.locator(":scope > summary").click()
    rom = page.get_by_label("Range of motion")
    expect(rom).to_be_visible()
    expect(page.get_by_test_id("param-range_of_motion")).to_contain_text("°")
    rom.fill("200")
    expect(page.locator("#param-range_of_motion-error")).to_contain_text("180")
    rom.fill("90")
    expect(page.locator("#param-range_of_motion-error")).to_have_count(0)
    shot(page, "1280x800-new-session-advanced")
    page.get_by_label("Speed").select_option("as_fast_as_possible")
    page.get_by_role("button", name="Create only").click()
    expect(page).to_have_url(re.compile(r"/sessions/\d+/live$"))
    sid = int(re.findall(r"/sessions/(\d+)/live", page.url)[0])
    with api(server) as c:
        s = c.get(f"/sessions/{sid}").json()
    # what the therapist set, in the API's units: 90° is pi/2 rad
    assert math.isclose(s["params"]["range_of_motion"], math.pi / 2, rel_tol=1e-9)
    assert s["params"]["onset"] == "auto" and s["params"]["tau0"] == 3.5


# a real-time phase's 6 s wait is read from the page and the socket in turn: on a loaded host
# the page's own steps took longer than the wait (CI of 2026-12-22, twice)
@pytest.mark.timing
def test_the_live_page_says_when_assistance_starts(page: Page, server: Server) -> None:
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P12"}).json()["items"][0]["id"]
        fields = {
            o["task"]: {f["name"]: f for f in o["fields"]} for o in c.get("/protocols").json()
        }
        phases = fields["table_to_mouth"]["beta"]["length"]
        body = {
            "patient_id": pid,
            "device": "exoskeleton",
            "task": "table_to_mouth",
            "controller": "fasf_aan",
            "trials": 3,
            "speed": "realtime",
            "sim_profile": "P12",
            # short phase limits: the unassisted trial 1 of a severe patient ends within 24 s
            "params": {"onset": "after_timeout", "beta": [6.0] * phases},
        }
        r = c.post("/sessions", json=body)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        assert c.post(f"/sessions/{sid}/start").status_code == 202
    login(page)
    page.goto(f"/sessions/{sid}/live")
    expect(page.get_by_test_id("session-status")).to_have_text("Running")
    countdown = page.get_by_test_id("assist-countdown")
    # trial 2: the phase waits 6 s for the patient before the device helps, and says so
    expect(countdown).to_be_visible(timeout=90_000)
    expect(page.get_by_test_id("trial")).to_contain_text("Trial 2")
    SHOTS.mkdir(parents=True, exist_ok=True)  # the status beside the viewer, at that moment
    page.locator(".live-grid").first.screenshot(path=str(SHOTS / "live-assistance-starts-in.png"))
    got = re.findall(r"starts in (\d+) s", countdown.inner_text())
    assert got and 1 <= int(got[0]) <= 6, countdown.inner_text()
    # what the page is sent counts down while the phase waits, never up within a phase (a new
    # phase starts its own count): read from the live socket itself, at its 10 Hz, since the
    # page's own drawing may lag on a machine without a GPU
    seen = _countdown_from_the_socket(server, sid, seconds=4.0)
    assert seen, "the live status never counted down"
    pairs = list(itertools.pairwise(seen))
    assert all(b[1] <= a[1] + 1e-9 for a, b in pairs if a[0] == b[0]), seen
    assert any(b[1] < a[1] for a, b in pairs if a[0] == b[0]), seen
    # then the device helps and the countdown is gone (or the patient moved in time)
    expect(countdown).to_have_count(0, timeout=15_000)
    page.keyboard.press("Escape")
    expect(page.get_by_test_id("session-status")).to_have_text("Emergency-stopped", timeout=15_000)


def _countdown_from_the_socket(server: Server, sid: int, seconds: float) -> list[tuple[str, float]]:
    """(phase, seconds left) from the session's live socket while a phase waits for its onset;
    a phase is its trial and state (the next trial's same state starts its own count, and at 10
    Hz the socket may show no other state between the two)."""
    import json

    from websockets.sync.client import connect

    token = server.login(DEMO_EMAIL, DEMO_PASSWORD)["Authorization"].split(" ", 1)[1]
    url = server.base.replace("http://", "ws://") + f"/api/v1/sessions/{sid}/live?hz=10"
    out: list[tuple[str, float]] = []
    with connect(url, open_timeout=10) as ws:
        ws.send(json.dumps({"token": token}))
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = json.loads(ws.recv(timeout=10))
            left = m.get("assist_starts_in_s")
            if left is not None:
                out.append((f"trial {m.get('trial')} {m.get('state')}", float(left)))
    return out
