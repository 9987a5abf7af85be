"""The therapist's dashboard in real Chromium against the real server."""

from __future__ import annotations

import re
import time
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx
import pytest
from playwright.sync_api import Page, expect

from backend.sim.results import CircleLapResult
from backend.vocabulary.declare import measures_of
from tests.api.helpers import ENDED
from tests.e2e.conftest import DEMO_EMAIL, DEMO_PASSWORD, api, login, shot, viewer_frame
from tests.serving import Server


def no_horizontal_overflow(page: Page) -> None:
    over = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert over <= 1, f"the page is {over} px wider than the window at {page.viewport_size}"


def downloads(page: Page, *buttons: tuple[str, str, bytes]) -> None:
    """Each button downloads a file named ``...suffix`` that starts with ``magic``."""
    for button, suffix, magic in buttons:
        with page.expect_download() as dl:
            page.get_by_role("button", name=button).click()
        path = dl.value.path()
        assert dl.value.suggested_filename.endswith(suffix), dl.value.suggested_filename
        assert path is not None and path.read_bytes().startswith(magic), button


def test_a_saved_patient_is_not_shown_with_the_values_of_a_read_sent_before_the_save(
    page: Page, server: Server
) -> None:
    """The edit page re-reads the patient as it opens; on a busy host that read can come back
    after the save and showed the old weight (CI, on PostgreSQL). Here the read is held until
    the save has gone through, then let in: the page keeps the saved values."""
    from tests.api.helpers import PATIENT

    with api(server) as c:
        pid = c.post("/patients", json={**PATIENT, "mrn": "RACE-1", "weight_kg": 64.5}).json()["id"]
        # an ARAT, as every patient of this server has one (the severity tests below read all)
        when = (datetime.now(UTC) - timedelta(days=1)).isoformat()
        arat = {"instrument": "ARAT", "score": 30, "assessed_at": when}
        assert c.post(f"/patients/{pid}/assessments", json=arat).status_code == 201
    login(page)
    page.goto(f"/patients/{pid}")
    expect(page.get_by_text("64.5 kg")).to_be_visible()
    held: list[tuple[Any, Any]] = []

    def hold_reads(route: Any) -> None:
        if route.request.method == "GET":
            held.append((route, route.fetch()))  # read now (the old record), answered later
        else:
            route.continue_()

    page.route(re.compile(rf".*/api/v1/patients/{pid}$"), hold_reads)
    page.get_by_role("link", name="Edit").click()
    expect(page.get_by_label("Weight")).to_have_value("64.5")
    deadline = time.monotonic() + 10
    while not held and time.monotonic() < deadline:
        page.wait_for_timeout(50)
    assert held, "the edit page did not read the patient again"
    page.get_by_label("Weight").fill("77")
    page.get_by_role("button", name="Save changes").click()
    expect(page.get_by_role("heading", name=re.compile("RACE-1"))).to_be_visible()
    expect(page.get_by_text("77.0 kg")).to_be_visible()
    route, stale = held.pop(0)
    route.fulfill(response=stale)  # the read sent before the save arrives now
    page.wait_for_timeout(1000)
    expect(page.get_by_text("77.0 kg")).to_be_visible()
    for route, answer in held:  # the patient's page's own reads, answered now
        route.fulfill(response=answer)


def test_a_wrong_password_shows_an_error_and_the_form_works_by_keyboard(page: Page) -> None:
    page.goto("/patients")  # not logged in: the login page
    expect(page).to_have_url(re.compile(r"/login"))
    page.keyboard.type(DEMO_EMAIL)  # the e-mail field has the focus
    page.keyboard.press("Tab")
    page.keyboard.type("not-the-password")
    page.keyboard.press("Enter")
    expect(page.get_by_test_id("login-error")).to_have_text("Wrong e-mail or password.")
    shot(page, "login-error")
    page.get_by_label("Password").fill("")
    page.get_by_role("button", name="Log in").click()
    expect(page.get_by_test_id("login-error")).to_contain_text("Enter your e-mail and password")


@pytest.mark.both_databases
def test_create_patient_run_table_to_mouth_fast_and_see_results(page: Page, server: Server) -> None:
    login(page)
    expect(page.get_by_role("heading", name="Patients")).to_be_visible()
    expect(page.get_by_test_id("patients-table")).to_contain_text("DEMO-P07")
    page.get_by_label("Search by MRN or name").fill("DEMO-P1")
    expect(page.get_by_test_id("patients-table")).not_to_contain_text("DEMO-P07")
    shot(page, "patients")

    page.get_by_role("link", name="New patient").click()
    page.get_by_label("Medical record number (MRN)").fill("BR-0001")
    page.get_by_label("Name or initials").fill("A. B.")
    page.get_by_label("Birth year").fill("1957")
    page.get_by_label("Sex").select_option("female")
    page.get_by_label("Weight").fill("500")  # out of range: refused in the form
    page.get_by_label("Height").fill("165")
    page.get_by_label("Affected side").select_option("right")
    page.get_by_label("Time since onset").fill("7")
    page.get_by_label("Diagnosis").fill("ischaemic stroke, right hemiparesis")
    page.get_by_label("Simulated profile").select_option("P07")
    page.get_by_role("button", name="Create patient").click()
    expect(page.locator("#weight_kg-error")).to_have_text("Weight must be from 20 to 300 kg")
    expect(page.get_by_label("Weight")).to_be_focused()
    shot(page, "patient-form-error")
    page.get_by_label("Weight").fill("64.5")
    page.get_by_role("button", name="Create patient").click()
    expect(page.get_by_role("heading", name=re.compile("A. B."))).to_be_visible()
    expect(page.get_by_text("64.5 kg")).to_be_visible()

    # edit: the MRN is fixed, the weight changes
    page.get_by_role("link", name="Edit").click()
    expect(page.get_by_label("Medical record number (MRN)")).to_be_disabled()
    page.get_by_label("Weight").fill("66")
    page.get_by_role("button", name="Save changes").click()
    expect(page.get_by_text("66.0 kg")).to_be_visible()

    # a clinical assessment
    page.get_by_label("Score").fill("31")
    page.get_by_role("button", name="Add assessment").click()
    expect(page.get_by_test_id("assessments-table")).to_contain_text("31 / 57")
    shot(page, "patient")

    page.get_by_role("link", name="New session").click()
    page.get_by_label("Task").select_option("table_to_mouth")
    expect(page.get_by_label("Maximum assistance")).to_have_value("3.5")  # paper default
    tau0 = page.get_by_test_id("param-tau0")
    expect(tau0).to_contain_text("who could not do the task at all")  # in words
    expect(tau0.locator("p.hint")).not_to_contain_text("eq.")  # the paper, one click away:
    tau0.get_by_text("Source", exact=True).click()
    expect(tau0.locator("details")).to_contain_text("seed 1 eq. 7")
    # whose session it is, and the patient's own simulated profile preselected
    expect(page.get_by_role("heading", name="New session for A. B. (MRN BR-0001)")).to_be_visible()
    expect(page.get_by_label("Simulated profile")).to_have_value("P07")
    expect(page.get_by_test_id("profile-warning")).to_have_count(0)
    page.get_by_label("Number of trials").fill("3")
    # the simulation's settings: in Advanced
    page.get_by_test_id("research-settings").locator(":scope > summary").click()
    page.get_by_label("Speed").select_option("as_fast_as_possible")
    shot(page, "new-session")
    page.get_by_role("button", name="Create and start").click()

    expect(page).to_have_url(re.compile(r"/sessions/\d+/live"))
    expect(page.get_by_role("heading", level=1)).to_contain_text("A. B. (MRN BR-0001)")
    expect(page.get_by_test_id("session-status")).to_have_text("Completed", timeout=120_000)
    shot(page, "live-finished")
    page.get_by_role("link", name="Results").click()
    expect(page.get_by_role("heading", level=1)).to_contain_text("A. B. (MRN BR-0001)")
    table = page.get_by_test_id("trials-table")
    expect(table.locator("tbody tr")).to_have_count(3)
    expect(table).to_contain_text("evaluation")
    expect(table.locator("thead")).to_contain_text("Functional ability (0-4)")
    # the research detail (advanced measures) is one click away, closed at first
    detail = page.get_by_test_id("research-detail")
    expect(page.get_by_test_id("research-table")).not_to_be_visible()
    detail.locator("summary").click()
    expect(page.get_by_test_id("research-table")).to_contain_text("Movement error")
    for chart in ("fa-chart", "assist-chart", "trial-angle-chart", "trial-torque-chart"):
        expect(page.get_by_test_id(chart).locator("canvas")).to_be_visible(timeout=30_000)
    # FA explained in words beside its chart; the assistance axis to the session's maximum
    expect(page.get_by_test_id("fa-chart").get_by_test_id("chart-explain")).to_have_text(
        "Functional ability (0-4): 0: could not do the task; 4: as fast and as accurate as the "
        "healthy reference (the ARAT's 0-3 levels of time and of movement quality, combined)."
    )
    expect(page.get_by_test_id("assist-chart").get_by_test_id("chart-explain")).to_contain_text(
        "the most the device could give in this session, 3.5 N·m."
    )
    shot(page, "results")
    # every export of the session page downloads (the token goes in a header, not the URL)
    downloads(
        page,
        ("Report (PDF)", "-report.pdf", b"%PDF-"),
        ("Trials (CSV)", "-trials.csv", b"session_id,trial_id"),
        ("Rerun recording (.rrd)", ".rrd", b"RRF"),
        ("Trial 3 signals (CSV)", "-signals.csv", b"t [s]"),
        ("Trial 3 signals (Parquet)", "-signals.parquet", b"PAR1"),
    )

    # another trial's signals on demand
    table.locator("tbody tr").first.get_by_role("button", name="Show signals").click()
    expect(page.get_by_role("heading", name="Trial 1 over time")).to_be_visible()
    expect(page.get_by_test_id("trial-angle-chart").locator("canvas")).to_be_visible()
    # the numbers on the page are the API's
    sid = int(page.url.rstrip("/").split("/")[-1])
    with api(server) as c:
        trials = c.get(f"/sessions/{sid}/trials").json()
    assert len(trials) == 3
    for t in trials:
        if t["fa"] is not None:
            expect(table).to_contain_text(f"{t['fa']:.2f}")
    # back on the patient page the session and the progress plots are there
    page.get_by_role("link", name="Back to the patient").click()
    expect(page.get_by_test_id("sessions-table")).to_contain_text("Completed")
    # the session's mean FA, from the patient's trials (GET /patients/{id}/trials)
    fas = [t["fa"] for t in trials if t["fa"] is not None]
    expect(page.get_by_test_id("sessions-table")).to_contain_text(f"{sum(fas) / len(fas):.2f}")
    expect(page.get_by_test_id("patient-fa-chart").locator("canvas")).to_be_visible()
    downloads(
        page,
        ("Progress report (PDF)", "-progress.pdf", b"%PDF-"),
        ("FHIR bundle", "-fhir.json", b"{"),
    )


#: what only an exoskeleton trial has: none of it belongs on a circle-tracking session's page
EXO_WORDS: tuple[str, ...] = (
    "Functional ability",
    "FA (",
    "tau_AAN",
    "q_rms",
    "theta",
    "ARAT",
    "evaluation",
)
EXO_WORDS += ("T1 is the unassisted", "Trial 1", "Assistance set", "joint angle", "N·m")


#: a lap's simulated behaviour in the words the results show (its declaration's)
MODE_WORDS = dict(
    next(m for m in measures_of(CircleLapResult) if m.name == "subject_mode").info.words
)


def start_session(c: httpx.Client, mrn: str, protocol: str, trials: int, speed: str) -> int:
    """A session of the demo patient ``mrn`` (its virtual patient of the same number for the
    exoskeleton, S01 for the end effector), ``protocol`` as "device/task/controller", started."""
    pid = c.get("/patients", params={"q": mrn}).json()["items"][0]["id"]
    device, task, controller = protocol.split("/")
    profile = "S01" if device == "end_effector" else mrn.removeprefix("DEMO-")
    body = {"patient_id": pid, "device": device, "task": task, "controller": controller}
    body |= {"trials": trials, "speed": speed, "sim_profile": profile}
    sid = int(c.post("/sessions", json=body).json()["id"])
    assert c.post(f"/sessions/{sid}/start").status_code == 202
    return sid


def _wait_completed(c: httpx.Client, sid: int, timeout_s: float = 120.0) -> None:
    end = time.monotonic() + timeout_s
    row: dict[str, Any] = {}
    while time.monotonic() < end:
        row = c.get(f"/sessions/{sid}").json()
        if row["status"] == "completed":
            return
        if row["status"] in ENDED:  # ended otherwise: it will not complete
            break
        time.sleep(0.2)
    raise AssertionError(
        f"session {sid} did not complete: {row.get('status')} ({row.get('status_reason')})"
    )


def test_a_circle_tracking_sessions_results_show_lap_measures(page: Page, server: Server) -> None:
    with api(server) as c:
        circle = "end_effector/circle_tracking/motion_trend"
        sid = start_session(c, "DEMO-P03", circle, 3, "as_fast_as_possible")
        _wait_completed(c, sid)
        laps = c.get(f"/sessions/{sid}/trials").json()
    assert [t["device"] for t in laps] == ["end_effector"] * 3
    login(page)
    page.goto(f"/sessions/{sid}")
    table = page.get_by_test_id("trials-table")
    expect(table.locator("tbody tr")).to_have_count(3)
    head = table.locator("thead")
    for words in ("Lap", "Lap time (s)", "How the simulated", "Mean distance from the path (mm)"):
        expect(head).to_contain_text(words)
    for words in ("Largest distance from the path (mm)", "Mean guiding force (N)"):
        expect(head).to_contain_text(words)
    expect(head).to_contain_text("Mean pushing force (N)")
    expect(table.locator("caption")).to_have_text("Per-lap results")
    for t in laps:  # the numbers are the API's, in the declared formats
        row = table.locator("tbody tr").nth(t["index"] - 1)
        expect(row).to_contain_text(f"L{t['index']}")
        expect(row).to_contain_text(MODE_WORDS[t["subject_mode"]])  # in words
        expect(row).to_contain_text(f"{t['mae_mm']:.1f}")
        expect(row).to_contain_text(f"{t['anaf_n']:.2f}")
    # the assistance per lap is drawn (the guiding and pushing forces), and the lap's signals
    for chart in ("mae_mm-chart", "assist-chart", "trial-distance-chart", "trial-force-chart"):
        expect(page.get_by_test_id(chart).locator("canvas")).to_be_visible(timeout=30_000)
    expect(page.get_by_test_id("assist-chart")).to_contain_text("Assistance per lap")
    expect(page.get_by_role("heading", name="Lap 3 over time")).to_be_visible()
    expect(page.get_by_role("button", name="Lap 3 signals (CSV)")).to_be_visible()
    # research detail: closed, one click away
    expect(page.get_by_test_id("research-table")).not_to_be_visible()
    page.get_by_test_id("research-detail").locator("summary").click()
    expect(page.get_by_test_id("research-table")).to_contain_text("MAE as in the paper (mm²)")
    shot(page, "results-circle-tracking")
    text = page.locator("main").inner_text() if page.locator("main").count() else ""
    text = text or page.locator("body").inner_text()
    for words in EXO_WORDS:
        assert words not in text, f"{words!r} on a circle-tracking session's results page"
    # the session's status page speaks of laps and the last lap's own measures
    page.goto(f"/sessions/{sid}/live")
    expect(page.get_by_test_id("trial")).to_have_text("Lap 3 of 3")
    expect(page.get_by_test_id("last-fa")).to_have_text(f"{laps[-1]['mae_mm']:.1f} mm")
    status_text = page.get_by_label("Session status").inner_text()
    assert "FA" not in status_text and "tau_AAN" not in status_text
    page.goto(f"/sessions/{sid}")
    # and on the patient's page the laps have their own series
    page.get_by_role("link", name="Back to the patient").click()
    expect(page.get_by_test_id("patient-mae_mm-chart").locator("canvas")).to_be_visible()
    mean = sum(t["mae_mm"] for t in laps) / len(laps)
    expect(page.get_by_test_id("sessions-table")).to_contain_text(
        f"{mean:.1f} mm mean distance from the path"
    )


def test_the_session_form_is_for_the_right_patient_and_warns_before_another_profile(
    page: Page, server: Server
) -> None:
    """DEMO-P05's form preselects P05 (not P07 for everyone); another profile needs a
    confirmation, and the session's pages then say whose it is and that the profile differs."""
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P05"}).json()["items"][0]["id"]
        before = len(c.get("/sessions", params={"patient_id": pid}).json())
    login(page)
    page.goto(f"/patients/{pid}")
    expect(page.get_by_test_id("patient-sim-profile")).to_have_text("P05")
    page.get_by_role("link", name="New session").click()
    expect(
        page.get_by_role("heading", name="New session for Demo patient P05 (MRN DEMO-P05)")
    ).to_be_visible()
    profile = page.get_by_label("Simulated profile")
    for task in ("table_to_mouth", "pick_and_place"):
        page.get_by_label("Task").select_option(task)
        expect(profile).to_have_value("P05")
    expect(page.get_by_test_id("profile-warning")).to_have_count(0)
    profile.select_option("P07")
    warning = page.get_by_test_id("profile-warning")
    expect(warning).to_contain_text("the session will simulate P07, not P05")
    shot(page, "new-session-other-profile")
    page.get_by_role("button", name="Create only").click()  # not confirmed: refused
    expect(warning).to_contain_text("Confirm that this session runs with P07")
    expect(page).to_have_url(re.compile(r"/sessions/new$"))
    with api(server) as c:
        assert len(c.get("/sessions", params={"patient_id": pid}).json()) == before
    # the circle task's device does not offer P05: nothing is preselected, a choice is asked
    page.get_by_label("Task").select_option("circle_tracking")
    expect(profile).to_have_value("")
    expect(page.locator("#profile-hint")).to_contain_text("P05, is not one the end effector offers")
    page.get_by_label("Task").select_option("pick_and_place")
    expect(profile).to_have_value("P05")
    profile.select_option("P07")
    page.get_by_label("Run this session with P07 anyway").check()
    page.get_by_role("button", name="Create only").click()
    expect(page).to_have_url(re.compile(r"/sessions/\d+/live"))
    title = page.get_by_role("heading", level=1)
    expect(title).to_contain_text("Demo patient P05 (MRN DEMO-P05)")
    expect(title).to_contain_text("simulated profile P07 (not the patient's own, P05)")
    sid = int(page.url.split("/")[-2])
    with api(server) as c:
        s = c.get(f"/sessions/{sid}").json()
        assert (s["sim_profile"], s["patient_sim_profile"]) == ("P07", "P05")
    page.goto(f"/sessions/{sid}")
    expect(page.get_by_role("heading", level=1)).to_contain_text("Demo patient P05 (MRN DEMO-P05)")


def test_a_severe_patients_failed_trials_stand_out_and_the_cycle_is_named(
    page: Page, server: Server
) -> None:
    """DEMO-P12 (seed 1's severe pattern): the trials it did not complete are marked in the
    table, the summary says which and that the results alternate; the clinical columns fit at
    1024 px, the research ones one click away."""
    with api(server) as c:
        sid = start_session(
            c, "DEMO-P12", "exoskeleton/table_to_mouth/fasf_aan", 6, "as_fast_as_possible"
        )
        _wait_completed(c, sid, timeout_s=240)
        trials = c.get(f"/sessions/{sid}/trials").json()
        failed = [t["index"] for t in trials if t["completed"] is False]
        summary = c.get(f"/sessions/{sid}/summary").json()
    assert failed and summary["failed_trials"] == failed and summary["alternating"]
    login(page)
    page.set_viewport_size({"width": 1024, "height": 768})
    page.goto(f"/sessions/{sid}")
    table = page.get_by_test_id("trials-table")
    expect(table.locator("tbody tr[data-failed]")).to_have_count(len(failed))
    expect(table.locator("tbody tr[data-failed]").first).to_contain_text("not completed")
    head = table.locator("thead")
    for words in (
        "Functional ability",
        "Assistance given",
        "Assistance on",
        "% of max",
        "% of trial",
    ):
        expect(head).to_contain_text(words)
    for words in ("Movement error", "Time score", "Assistance set", "Peak torque"):
        expect(head).not_to_contain_text(words)
    text = page.get_by_test_id("session-summary")
    expect(text).to_contain_text(f"{len(failed)} of 6 trials were not completed")
    expect(text).to_contain_text("failed and completed by turns")
    page.wait_for_load_state("networkidle")
    no_horizontal_overflow(page)
    box = table.get_by_role("button", name="Show signals").first.bounding_box()
    assert box is not None and box["x"] + box["width"] <= 1024
    shot(page, "results-severe-1024")


def _has_colour(page: Page, test_id: str, rgb: tuple[int, int, int]) -> bool:
    """Whether the chart's canvas has a pixel of about this colour (a marker drawn)."""
    found = (
        page.get_by_test_id(test_id)
        .locator("canvas")
        .evaluate(
            """(c, [r, g, b]) => {
            const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
            const near = (i) =>
                [r, g, b].every((v, k) => Math.abs(d[i + k] - v) < 12);
            for (let i = 0; i < d.length; i += 4) if (near(i)) return true;
            return false;
        }""",
            list(rgb),
        )
    )
    return bool(found)


def test_severity_and_progress_by_session_date_at_a_glance(page: Page, server: Server) -> None:
    """DEMO-P03: an ARAT and a WMFT on one day, a completed and a stopped session. The list
    shows its severity (from the ARAT), latest ARAT and session; the patient page plots one
    point per session by date and both scores on the same time axis, both markers visible."""
    # yesterday: after the demo's own ARAT (it comes with one, DEMO_ARAT_DAYS_AGO before)
    day = (datetime.now(UTC) - timedelta(days=1)).replace(hour=9, minute=0, second=0)
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P03"}).json()["items"][0]["id"]
        for instrument, score in (("ARAT", 33), ("WMFT", 33)):  # one marker over the other
            r = c.post(
                f"/patients/{pid}/assessments",
                json={
                    "instrument": instrument,
                    "score": score,
                    "assessed_at": day.strftime("%Y-%m-%dT%H:%M:%SZ"),
                },
            )
            assert r.status_code == 201, r.text
        done = start_session(
            c, "DEMO-P03", "exoskeleton/table_to_mouth/fasf_aan", 3, "as_fast_as_possible"
        )
        _wait_completed(c, done)
        stopped = start_session(c, "DEMO-P03", "exoskeleton/table_to_mouth/fasf_aan", 3, "realtime")
        time.sleep(1.0)
        assert c.post(f"/sessions/{stopped}/stop").status_code in (200, 202)
        prog = c.get(f"/patients/{pid}/progress").json()
    statuses = {p["session_id"]: p["status"] for p in prog["sessions"]}
    assert statuses[done] == "completed"
    login(page)
    page.get_by_label("Search by MRN or name").fill("DEMO-P03")
    row = page.get_by_test_id("patients-table").locator("tbody tr").first
    expect(row).to_contain_text("Moderate")
    expect(row).to_contain_text("33")
    expect(row).to_contain_text("2026")
    page.get_by_test_id("severity-help").locator("summary").click()
    expect(page.get_by_test_id("severity-help")).to_contain_text(
        "0\u201321 severe, 22\u201342 moderate"
    )
    shot(page, "patients-at-a-glance")
    row.get_by_role("link", name="DEMO-P03").click()
    expect(page.get_by_role("heading", name="Progress by session date")).to_be_visible()
    fa = page.get_by_test_id("patient-fa-chart")
    expect(fa.locator("canvas")).to_be_visible(timeout=30_000)
    expect(fa.get_by_test_id("chart-explain")).to_contain_text("0: could not do the task")
    scores = page.get_by_test_id("patient-assessments-chart")
    expect(scores.locator("canvas")).to_be_visible()
    assert _has_colour(page, "patient-assessments-chart", (0x2E, 0x7D, 0x32)), "no ARAT marker"
    assert _has_colour(page, "patient-assessments-chart", (0xEF, 0x6C, 0x00)), "no WMFT marker"
    expect(page.get_by_test_id("assessments-table")).to_contain_text(
        re.compile(rf"{day:%b} {day.day}, {day.year}|{day.day} {day:%b} {day.year}")  # locale
    )
    expect(page.get_by_test_id("assessments-table")).not_to_contain_text("12:00")
    shot(page, "patient-progress-by-date")


def test_assessments_are_whole_points_on_a_date_and_corrected_or_voided_with_a_reason(
    page: Page, server: Server
) -> None:
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P09"}).json()["items"][0]["id"]
    login(page)
    page.goto(f"/patients/{pid}")
    form = page.get_by_role("form", name="New assessment")
    form.get_by_label("Instrument").select_option("WMFT")
    form.get_by_label("Score").fill("41.5")
    form.get_by_role("button", name="Add assessment").click()
    expect(form.get_by_role("alert")).to_contain_text("whole number of points from 0 to 75")
    form.get_by_label("Score").fill("41")
    form.get_by_label("Date").fill("2026-12-02")
    form.get_by_role("button", name="Add assessment").click()
    table = page.get_by_test_id("assessments-table")
    row = table.locator("tbody tr", has_text="41 / 75")
    expect(row).to_contain_text(re.compile(r"Dec 2, 2026|2 Dec 2026"))
    row.get_by_role("button", name="Correct").click()
    change = row.get_by_role("form")
    change.get_by_label("Corrected score").fill("14")
    change.get_by_role("button", name="Save correction").click()
    expect(change.get_by_role("alert")).to_contain_text("Say why")
    change.get_by_label("Reason").fill("typed 41 for 14")
    change.get_by_role("button", name="Save correction").click()
    expect(table.locator("tbody tr[data-status=corrected]")).to_contain_text("41 / 75")
    current = table.locator("tbody tr[data-status=current]", has_text="14 / 75")
    expect(current).to_contain_text("corrects an earlier entry")
    current.get_by_role("button", name="Void").click()
    current.get_by_label("Reason").fill("wrong patient")
    current.get_by_role("button", name="Void entry").click()
    voided = table.locator("tbody tr[data-status=voided]")
    expect(voided).to_contain_text("voided: wrong patient")
    shot(page, "patient-assessments-corrected")
    with api(server) as c:
        got = {a["score"]: a["status"] for a in c.get(f"/patients/{pid}/assessments").json()}
    assert got == {41: "corrected", 14: "voided", 38: "current"}  # 38: the demo's own ARAT


def test_an_invalid_tau0_is_refused_in_the_form(page: Page, server: Server) -> None:
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P05"}).json()["items"][0]["id"]
        before = len(c.get("/sessions", params={"patient_id": pid}).json())
    login(page)
    page.goto(f"/patients/{pid}/sessions/new")
    page.get_by_label("Task").select_option("table_to_mouth")
    page.get_by_label("Maximum assistance").fill("25")
    err = page.locator("#param-tau0-error")
    expect(err).to_have_text(
        "Maximum assistance must be more than 0 and at most 10 N·m: 25 is too high"
    )
    page.get_by_role("button", name="Create and start").click()
    expect(page).to_have_url(re.compile(r"/sessions/new$"))
    expect(page.get_by_label("Maximum assistance")).to_be_focused()
    shot(page, "new-session-invalid-tau0")
    page.get_by_label("Maximum assistance").fill("abc")
    expect(err).to_contain_text("must be a number")
    with api(server) as c:
        assert len(c.get("/sessions", params={"patient_id": pid}).json()) == before


def _viewer_timing(page: Page, timeout_s: float = 90.0) -> dict[str, float]:
    """What the viewer reported of its start (ms since the page opened), once the recording's
    first frame is on the screen. Polled: the page's CSP allows no eval, which Playwright's
    wait_for_function needs."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        t = page.evaluate("() => window.__viewerTiming || null")
        if t and t.get("first_frame_ms"):
            return dict(t)
        time.sleep(0.1)
    raise AssertionError("the viewer did not open the recording")


def _settled(page: Page, within_s: float = 1.0, timeout_s: float = 90.0) -> float:
    """Wait until the page answers within ``within_s`` again; how long it took (s).

    The first viewer of a page load renders through SwiftShader here (no GPU): compiling its
    shaders holds the page's main thread for 8-16 s after the recording opens, and a click
    meanwhile waits for it (on a machine with a GPU it is a fraction of a second). The live
    page opened from the dashboard adopts a viewer made ready in the background instead."""
    t0 = end = time.monotonic()
    end += timeout_s
    quick = 0
    while quick < 3:
        assert time.monotonic() < end, f"the page did not answer within {within_s} s again"
        t = time.monotonic()
        page.evaluate("() => 1")
        quick = quick + 1 if time.monotonic() - t < within_s else 0
        time.sleep(0.1)
    return time.monotonic() - t0


#: the live session's recording open in the viewer after opening its page from the dashboard
#: (issue 13's "first frame" as that issue measured it: the viewer has the data and opens it)
TARGET_FIRST_FRAME_MS = 2000.0
#: the frame itself on the screen: drawn here by SwiftShader on the CPU (no GPU), whose first
#: draw of the arm's 3D view and plots takes 1-3 s on these shared 2-core machines (a GPU draws
#: it in milliseconds); bounded so that a regression of the drawing is seen
SOFTWARE_DRAWN_FRAME_MS = 5000.0


def _open_from_the_patients_list(page: Page, sid: int) -> dict[str, float]:
    """Open the running session's live page the way a therapist does: from the patients list
    (the dashboard has made a viewer ready in the background meanwhile), through the banner's
    link. What the viewer reported, in ms after the click."""
    page.get_by_role("navigation", name="Main").get_by_role("link", name="Patients").click()
    expect(page.get_by_role("heading", name="Patients")).to_be_visible()
    end = time.monotonic() + 60
    while not page.evaluate("() => window.__viewerWarm === true"):
        assert time.monotonic() < end, "the viewer was not made ready in the background"
        time.sleep(0.1)
    # the spare leaves no trace on the page: wholly transparent, inert, hidden from assistive
    # technology, behind everything (issue 30, point 6; before: a faint 640x400 rectangle)
    shelf = page.locator(".rerun-shelf")
    expect(shelf).to_have_count(1)
    assert shelf.evaluate("e => getComputedStyle(e).opacity") == "0"
    assert shelf.evaluate("e => e.inert && e.getAttribute('aria-hidden') === 'true'")
    shot(page, "patients-with-a-spare-viewer")
    t_open = page.evaluate("() => { window.__viewerTiming = null; return performance.now(); }")
    page.get_by_role("region", name=re.compile("emergency", re.I)).get_by_role(
        "link", name=f"Session {sid}"
    ).click()
    opened = _viewer_timing(page)
    adopted = page.evaluate("() => window.__viewerAdopted === true")
    assert adopted, "the live page started a viewer of its own instead of the one made ready"
    return {k: v - t_open for k, v in opened.items()}


# SQLite only: the viewer reads the session's recording, not the database, and the e-stop's
# path on PostgreSQL is test_estop's (the banner, Ctrl+Shift+E, the latency); on both this test
# alone took ~200 s of CI
def test_live_session_shows_the_rerun_viewer_and_the_emergency_stop_works(
    page: Page, server: Server
) -> None:
    page.set_viewport_size({"width": 1024, "height": 768})  # the tablet size
    with api(server) as c:
        sid = start_session(c, "DEMO-P05", "exoskeleton/table_to_mouth/fasf_aan", 10, "realtime")
    login(page)
    # every request the page makes, and what the viewer reports of its start
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    console: list[str] = []
    page.on("console", lambda m: console.append(f"{m.type}: {m.text}"))
    page.goto(f"/sessions/{sid}/live")
    expect(page.get_by_test_id("session-status")).to_have_text("Running")
    expect(page.get_by_test_id("estop")).to_be_enabled()  # before the viewer has loaded
    expect(page.get_by_test_id("state")).to_have_attribute("data-state", re.compile(r"^Q[0-6]$"))
    expect(page.get_by_test_id("state")).not_to_contain_text(re.compile(r"Q[0-6]"))  # words only
    expect(page.get_by_test_id("trial")).to_contain_text("of 10")
    # the Rerun web viewer renders (WebGL through SwiftShader) in its own frame: this service's
    # page, sandboxed to scripts alone (a process of its own: it never holds this page)
    viewer = viewer_frame(page)
    expect(viewer.locator("canvas").first).to_be_visible(timeout=90_000)
    timing = _viewer_timing(page)
    print(f"live viewer (first open, cold cache): {timing}")
    time.sleep(3.0)  # let it draw a few frames of the live stream
    shot(page, "live-running")
    no_horizontal_overflow(page)
    frames = page.locator("iframe")
    assert frames.count() == 1 and frames.get_attribute("sandbox") == "allow-scripts"
    assert "/frame.html#" in (frames.get_attribute("src") or "")  # with its nonce
    foreign = sorted({u for u in requests if not u.startswith(server.base)})
    assert foreign == [], f"requests to other hosts: {foreign}"
    # the viewer decoded every piece of the stream it was given
    undecoded = [m for m in console if "Failed to decode" in m or "Not an RRD file" in m]
    assert undecoded == [], undecoded[:3]

    # the way a therapist opens it: from the patients list (the dashboard has made the viewer
    # ready in the background meanwhile), through the banner's link to the running session
    # three times, as a therapist would: the figure is their median (one open on these shared
    # machines varies from 1.1 to 2.3 s with what the browser draws meanwhile)
    opens = [_open_from_the_patients_list(page, sid) for _ in range(3)]
    for warm in opens:
        print(f"live viewer (opened from the patients list, ms after the click): {warm}")
    opened = sorted(w["recording_open_ms"] for w in opens)
    firsts = sorted(w["first_frame_ms"] for w in opens)
    print(
        f"live viewer opened from the dashboard, median of 3: recording open {opened[1]:.0f} ms "
        f"(target 2000), its frame on the screen {firsts[1]:.0f} ms (SwiftShader)"
    )
    page.reload()  # a reload keeps the page
    expect(page.get_by_test_id("session-status")).to_have_text("Running")
    _viewer_timing(page)
    print(f"the page answered again {_settled(page):.1f} s after the reloaded viewer opened")
    page.get_by_role("button", name="Pause").click()
    expect(page.get_by_test_id("session-status")).to_have_text("Paused")
    page.get_by_role("button", name="Resume").click()
    expect(page.get_by_test_id("session-status")).to_have_text("Running")
    canvas = viewer.locator("canvas").first
    expect(canvas).to_be_visible(timeout=90_000)
    time.sleep(2.0)
    canvas.click(position={"x": 200, "y": 150})  # the keyboard focus is inside the viewer now
    assert page.evaluate("document.activeElement?.tagName") == "IFRAME"
    page.evaluate("document.querySelector('.rerun-viewer iframe').dataset.kept = 'yes'")
    page.keyboard.press("Escape")  # the emergency-stop shortcut, heard from inside the viewer
    expect(page.get_by_test_id("session-status")).to_have_text("Emergency-stopped", timeout=15_000)
    # the last picture stays: the same viewer, its recording ended, no new viewer started
    time.sleep(2.0)
    expect(page.locator(".rerun-viewer iframe")).to_have_attribute("data-kept", "yes")
    expect(page.locator(".viewer-loading")).to_have_count(0)
    expect(page.get_by_test_id("state")).to_have_count(0)  # an ended session is in no state
    expect(page.get_by_test_id("reason")).to_contain_text("emergency stop by Demo")  # a name
    expect(page.get_by_test_id("trial")).to_contain_text("cut short")  # the trial it ended in
    shot(page, "live-e-stopped")
    with api(server) as c:
        s = c.get(f"/sessions/{sid}").json()
        assert s["status"] == "e_stopped"
        viewer_info = c.get(f"/sessions/{sid}/viewer").json()
    assert viewer_info["mode"] == "recording"  # a finished session shows its saved recording
    page.reload()
    expect(page.get_by_text("The session's saved recording.")).to_be_visible()
    expect(viewer.locator("canvas").first).to_be_visible(timeout=90_000)
    _viewer_timing(page)
    _settled(page)
    shot(page, "live-recording")
    foreign = sorted({u for u in requests if not u.startswith(server.base)})
    assert foreign == [], f"requests to other hosts: {foreign}"
    # the live recording open in the viewer within 2 s of opening its page from the dashboard
    # (the median of three opens; the first load of all, before the dashboard has made the
    # viewer ready, is printed above), and the frame drawn on the CPU within 5 s
    assert opened[1] < TARGET_FIRST_FRAME_MS, opens
    assert firsts[1] < SOFTWARE_DRAWN_FRAME_MS, opens


def test_an_expired_token_returns_to_the_same_page_after_login(page: Page, server: Server) -> None:
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P03"}).json()["items"][0]["id"]
    login(page)
    page.goto(f"/patients/{pid}")
    expect(page.get_by_role("heading", name=re.compile("DEMO-P03"))).to_be_visible()
    page.evaluate("sessionStorage.setItem('reachassist.token', 'expired.or.forged')")
    page.reload()
    expect(page).to_have_url(re.compile(r"/login\?expired=1"))
    expect(page.get_by_text("Your session expired")).to_be_visible()
    page.get_by_label("E-mail").fill(DEMO_EMAIL)
    page.get_by_label("Password").fill(DEMO_PASSWORD)
    page.get_by_role("button", name="Log in").click()
    expect(page).to_have_url(re.compile(rf"/patients/{pid}$"))
    page.get_by_role("button", name="Log out").click()
    expect(page).to_have_url(re.compile(r"/login$"))


def test_no_layout_break_at_1280x800_and_1024x768(page: Page, server: Server) -> None:
    with api(server) as c:
        pid = c.get("/patients", params={"q": "DEMO-P07"}).json()["items"][0]["id"]
        done = [s for s in c.get("/sessions").json() if s["status"] in ("completed", "e_stopped")]
    for w, h in ((1280, 800), (1024, 768)):  # the log-in page, before anyone is signed in
        page.set_viewport_size({"width": w, "height": h})
        page.goto("/login")
        expect(page.get_by_role("button", name="Log in")).to_be_visible()
        no_horizontal_overflow(page)
        shot(page, f"{w}x{h}-login")
    page.set_viewport_size({"width": 1280, "height": 800})
    login(page)
    expect(page.get_by_role("heading", name="Patients")).to_be_visible()
    pages = ["/patients", "/patients/new", f"/patients/{pid}", f"/patients/{pid}/sessions/new"]
    pages += [f"/patients/{pid}/edit", "/password"]
    pages += [f"/sessions/{s['id']}" for s in done[:1]]
    pages += [f"/sessions/{s['id']}/live" for s in done[:1]]  # the recorded view
    for w, h in ((1280, 800), (1024, 768)):
        page.set_viewport_size({"width": w, "height": h})
        for path in pages:
            page.goto(path)
            if path.endswith("/live"):  # the viewer streams: the network never idles
                expect(page.get_by_test_id("rerun-viewer")).to_be_visible()
            else:
                page.wait_for_load_state("networkidle")
            no_horizontal_overflow(page)
            # and no list of patients or sessions scrolls sideways inside its box either
            for table in ("patients-table", "sessions-table"):
                for box in page.locator(f".table-wrap:has([data-testid={table}])").all():
                    over = box.evaluate("e => e.scrollWidth - e.clientWidth")
                    assert over <= 1, f"{table} is {over} px wider than its box at {w} px ({path})"
            name = path.strip("/").replace("/", "-") or "root"
            shot(page, f"{w}x{h}-{name}")
    # visible focus: a focused control has an outline
    page.goto("/patients")
    page.get_by_label("Search by MRN or name").focus()
    outline = page.evaluate("getComputedStyle(document.activeElement).outlineStyle")
    assert outline != "none"


def test_a_fresh_install_shows_each_demo_patients_severity_with_its_source(
    page: Page, server: Server
) -> None:
    """Issue 32, point 2: the demo patients come with an ARAT each, so the list and each patient
    page's header say a severity, from which source, with the ARAT's band and day; where the
    simulated profile's name says another severity (the paper's case names), the page says why."""
    login(page)
    table = page.get_by_test_id("patients-table")
    expect(table).to_contain_text("DEMO-P05")
    expect(table).not_to_contain_text("not known yet")
    row = table.locator("tr", has_text="DEMO-P05")
    expect(row).to_contain_text("Severe")
    expect(row.get_by_test_id("severity-source")).to_have_text("by ARAT")
    row.get_by_role("link", name="DEMO-P05").click()
    line = page.get_by_test_id("patient-severity")
    expect(line).to_contain_text("Severe")
    expect(line).to_contain_text(re.compile(r"from the ARAT 12 of 57 on \d+ \w{3} \d{4}"))
    expect(line).to_contain_text("(severe: 0-21)")
    expect(page.get_by_test_id("profile-name-note")).to_have_count(0)
    # the paper's "severe 2" is a moderate patient today (its ARAT: 27 of 57)
    page.goto("/patients")
    page.get_by_label("Search by MRN or name").fill("DEMO-C1-severe-2-T1")
    page.get_by_role("link", name="DEMO-C1-severe-2-T1").click()
    expect(page.get_by_test_id("patient-severity")).to_contain_text("Moderate")
    expect(page.get_by_test_id("profile-name-note")).to_contain_text("named after a case")
    expect(page.locator("dl.facts")).not_to_contain_text("paper")  # the diagnosis in words
    shot(page, "patient-severity-header")
