"""The maximum assistance changed between trials from the live page (issue 16, point 5), in
Chromium against the real server: a value out of bounds is a message at the field and changes
nothing; a good one is stored, taken once the trial under way has ended, and shown in words on
the live page, in the results' trial table before the first trial it held for, and in the PDF."""

from __future__ import annotations

import re
import time

import pytest
from playwright.sync_api import Page, expect

from tests.e2e.conftest import api, login, shot
from tests.e2e.test_dashboard import _settled, _viewer_timing, no_horizontal_overflow
from tests.serving import Server


# a change asked during a real-time trial must meet a rest before the session ends: on a loaded
# host the session ended first (CI of 2026-12-22)
@pytest.mark.timing
def test_the_maximum_assistance_changes_for_the_remaining_trials(
    page: Page, server: Server
) -> None:
    page.set_viewport_size({"width": 1024, "height": 768})
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P12"}).json()["items"][0]["id"]
        body = {"patient_id": pid, "device": "exoskeleton", "task": "table_to_mouth"}
        body |= {"controller": "fasf_aan", "trials": 4, "speed": 6.0, "sim_profile": "P12"}
        sid = int(c.post("/sessions", json=body).json()["id"])
        assert c.post(f"/sessions/{sid}/start").status_code == 202
    login(page)
    page.goto(f"/sessions/{sid}/live")
    # the page opened directly: its own viewer starts meanwhile and focuses its own keyboard
    # field; the focus goes back to where the therapist put it (here: the setting's field)
    section = page.get_by_test_id("between-trials")
    field = section.get_by_label("Maximum assistance")
    field.focus()
    _viewer_timing(page)
    _settled(page)
    expect(field).to_be_focused()
    expect(section.get_by_role("heading", name="For the trials still to come")).to_be_visible()
    expect(section).to_contain_text("Now 3.5 N·m")
    # out of bounds: a message at the field, nothing sent
    field.fill("25")
    section.get_by_role("button", name="Change").click()
    alert = section.get_by_role("alert")
    expect(alert).to_have_text(
        "Maximum assistance must be more than 0 and at most 10 N·m: 25 is too high"
    )
    expect(alert).to_be_in_viewport()  # beside the field, scrolled into view
    expect(field).to_be_focused()
    with api(server) as c:
        assert c.get(f"/sessions/{sid}/changes").json() == []
    field.fill("2,5")  # a decimal comma, as many therapists type it
    button = section.locator("form button[type=submit]")
    button.click()
    expect(button).to_be_focused()  # the focus stays where the therapist left it
    expect(alert).to_have_count(0)
    changes = section.get_by_test_id("changes")
    expect(changes).to_contain_text("Maximum assistance: ")
    expect(changes).to_contain_text(
        re.compile(r"3\.5 N·m → 2\.5 N·m from trial [1-4]"), timeout=90_000
    )
    expect(section).to_contain_text("Now 2.5 N·m")
    shot(page, "live-between-trials")
    no_horizontal_overflow(page)
    with api(server) as c:
        (change,) = c.get(f"/sessions/{sid}/changes").json()
        first = change["from_trial"]
        # once the first trial it holds for is under way, the therapist ends the session
        end = time.monotonic() + 120
        while not any(t["index"] == first for t in c.get(f"/sessions/{sid}/trials").json()):
            assert time.monotonic() < end, f"trial {first} never started"
            time.sleep(0.25)
        c.post(f"/sessions/{sid}/stop")  # (409 if it has just completed)
        while c.get(f"/sessions/{sid}").json()["status"] not in ("stopped", "completed"):
            assert time.monotonic() < end, "the session did not stop"
            time.sleep(0.25)
    page.goto(f"/sessions/{sid}")
    table = page.get_by_test_id("trials-table")
    row = table.get_by_test_id("change-row")
    expect(row).to_have_count(1)
    expect(row).to_contain_text("From here: maximum assistance 3.5 N·m → 2.5 N·m, changed by")
    # the row stands just before the first trial the change held for
    following = row.locator("xpath=following-sibling::tr[1]")
    expect(following.locator("td").first).to_have_text(f"T{first}")
    expect(page.get_by_test_id("changes")).to_contain_text(f"from trial {first}")
    no_horizontal_overflow(page)
    shot(page, "results-with-a-change")
