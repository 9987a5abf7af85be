"""Changing the maximum assistance between trials (issue 16, point 5), through the real app and
session runtime on both databases: stored at once with who asked, taken by the loop when no trial
is under way, told back with the trial it holds from; bad input is a short 4xx that changes
nothing; an ended session, or another therapist's, takes no change."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest
from sqlalchemy import select

from backend.models import AuditEvent, SessionChange
from tests.api.helpers import body, wait_for

N_LEVELS = 4  # the FA scale


def _start(c, h, pid, **kw) -> int:  # type: ignore[no-untyped-def]
    sid = c.post(
        "/api/v1/sessions",
        json=body(pid, speed=10.0, trials=3, sim_profile="P01", **kw),
        headers=h["t1"],
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    return int(sid)


def test_a_lower_maximum_holds_from_the_next_trial_and_is_stored_with_who_asked(
    ctx: tuple, tmp_path: Path
) -> None:
    c, h, pid = ctx
    sid = _start(c, h, pid)
    r = c.post(
        f"/api/v1/sessions/{sid}/changes", json={"name": "tau0", "value": 2.0}, headers=h["t1"]
    )
    assert r.status_code == 202, r.text
    asked = r.json()
    assert asked["label"] == "Maximum assistance" and asked["unit"] == "N·m"
    assert asked["new_value"] == 2.0 and asked["requested_by"]
    assert asked["status"] in ("asked", "applied")
    wait_for(c, h["t1"], sid, {"completed"}, timeout=120)
    changes = c.get(f"/api/v1/sessions/{sid}/changes", headers=h["t1"]).json()
    assert len(changes) == 1
    ch = changes[0]
    assert ch["status"] == "applied", ch
    assert ch["old_value"] == 3.5 and ch["new_value"] == 2.0
    first = ch["from_trial"]
    assert first in (1, 2)  # taken at the first rest: before trial 1, or after it
    assert ch["words"] == f"3.5 N·m → 2 N·m from trial {first}"
    trials = c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    by_index = {t["index"]: t for t in trials}
    for index in range(max(first, 2), 4):  # trial 1 is the unassisted evaluation
        fa_before = by_index[index - 1]["fa"]
        assert by_index[index]["tau_aan_nm"] == pytest.approx(2.0 * (1 - fa_before / N_LEVELS))
        assert by_index[index]["mean_torque_nm"] <= 2.0 + 1e-6
    # the session's PDF: the change in the trial table, before the first trial it held for,
    # and listed with who and when
    pdf = c.get(f"/api/v1/sessions/{sid}/report.pdf", headers=h["t1"])
    assert pdf.status_code == 200
    path = tmp_path / "report.pdf"
    path.write_bytes(pdf.content)
    text = " ".join(
        subprocess.run(
            ["pdftotext", str(path), "-"], capture_output=True, text=True, check=True
        ).stdout.split()
    )
    assert "Changed during the session" in text
    assert f"Maximum assistance: 3.5 N·m → 2 N·m from trial {first}" in text
    assert "From here: maximum assistance 3.5 N·m → 2 N·m, changed by" in text
    shots = Path(__file__).resolve().parents[2] / "test-artifacts" / "screenshots"
    shots.mkdir(parents=True, exist_ok=True)
    subprocess.run(
        [
            "pdftoppm",
            "-png",
            "-r",
            "70",
            "-f",
            "1",
            "-l",
            "2",
            str(path),
            str(shots / "pdf-change"),
        ],
        check=True,
    )
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        audit = db.scalars(
            select(AuditEvent).where(
                AuditEvent.action == "change_setting", AuditEvent.resource_id == str(sid)
            )
        ).all()
        assert [(a.outcome, a.detail["value"]) for a in audit] == [("ok", 2.0)]
        row = db.get(SessionChange, ch["id"])
        assert row is not None and row.requested_by_id == audit[0].user_id


@pytest.mark.parametrize(
    ("payload", "words"),
    [
        ({"name": "tau0", "value": 25}, "must lie from 0 (exclusive) to 10"),
        ({"name": "tau0", "value": 0}, "must lie from 0 (exclusive)"),
        ({"name": "tau0", "value": -1}, "must lie"),
        ({"name": "k", "value": 2}, "cannot be changed during a session"),
        ({"name": "x" * 5000, "value": 2}, "at most 40 characters"),
        ({"name": "tau0", "value": "2"}, "valid number"),  # a number, not a text
        ({"name": "tau0"}, "Field required"),
    ],
)
def test_bad_changes_are_refused_in_words_and_change_nothing(
    ctx: tuple, payload: dict, words: str
) -> None:
    c, h, pid = ctx
    sid = _start(c, h, pid)
    try:
        r = c.post(f"/api/v1/sessions/{sid}/changes", json=payload, headers=h["t1"])
        assert r.status_code == 422, r.text
        assert len(r.content) < 2000  # never an echo of a huge body
        assert words in r.text
        assert c.get(f"/api/v1/sessions/{sid}/changes", headers=h["t1"]).json() == []
    finally:
        c.post(f"/api/v1/sessions/{sid}/stop", headers=h["t1"])


@pytest.mark.parametrize(
    "raw", [b'{"name": "tau0", "value": NaN}', b'{"name": "tau0", "value": 1e999}']
)
def test_nan_and_infinity_are_refused(ctx: tuple, raw: bytes) -> None:
    c, h, pid = ctx
    sid = _start(c, h, pid)
    try:
        hdr = {**h["t1"], "Content-Type": "application/json"}
        r = c.post(f"/api/v1/sessions/{sid}/changes", content=raw, headers=hdr)
        assert r.status_code == 422
        assert c.get(f"/api/v1/sessions/{sid}/changes", headers=h["t1"]).json() == []
    finally:
        c.post(f"/api/v1/sessions/{sid}/stop", headers=h["t1"])


def test_an_ended_session_or_another_therapists_takes_no_change(ctx: tuple) -> None:
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    change = {"name": "tau0", "value": 2.0}
    r = c.post(f"/api/v1/sessions/{sid}/changes", json=change, headers=h["t1"])
    assert r.status_code == 409 and "has not started" in r.json()["detail"]
    c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
    wait_for(c, h["t1"], sid, {"completed"})
    r = c.post(f"/api/v1/sessions/{sid}/changes", json=change, headers=h["t1"])
    assert r.status_code == 409 and "completed" in r.json()["detail"]
    assert (
        c.post(f"/api/v1/sessions/{sid}/changes", json=change, headers=h["t2"]).status_code == 404
    )
    assert c.get(f"/api/v1/sessions/{sid}/changes", headers=h["t2"]).status_code == 404
    assert c.get(f"/api/v1/sessions/{sid}/changes", headers=h["t1"]).json() == []


def test_the_end_effector_declares_no_setting_that_changes_during_a_session(ctx: tuple) -> None:
    c, h, pid = ctx
    circle = {"device": "end_effector", "task": "circle_tracking", "controller": "motion_trend"}
    sid = c.post(
        "/api/v1/sessions",
        json=body(pid, speed="realtime", sim_profile="S01", trials=2, **circle),
        headers=h["t1"],
    ).json()["id"]
    c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
    try:
        r = c.post(
            f"/api/v1/sessions/{sid}/changes", json={"name": "tau0", "value": 2}, headers=h["t1"]
        )
        assert r.status_code == 422
        assert "cannot be changed during a session (what can: none)" in r.json()["detail"]
    finally:
        c.post(f"/api/v1/sessions/{sid}/stop", headers=h["t1"])


def test_two_changes_in_one_trial_the_later_holds_and_the_earlier_is_replaced(
    ctx: tuple,
) -> None:
    """Both are taken at the trial's end, in order: only the later one ever holds, and the
    earlier one says so (not two changes "from trial 2")."""
    c, h, pid = ctx
    sid = c.post(
        "/api/v1/sessions",
        json=body(pid, speed=2.0, trials=2, sim_profile="P01"),
        headers=h["t1"],
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    manager = c.app.state.sessions  # type: ignore[attr-defined]
    deadline = time.monotonic() + 30
    while not (manager.live(sid).trial == 1 and manager.live(sid).state not in ("Q0", "")):
        assert time.monotonic() < deadline, "trial 1 never got under way"
        time.sleep(0.02)
    try:
        for value in (2.5, 2.0):
            r = c.post(
                f"/api/v1/sessions/{sid}/changes",
                json={"name": "tau0", "value": value},
                headers=h["t1"],
            )
            assert r.status_code == 202, r.text
        deadline = time.monotonic() + 60
        while True:
            changes = c.get(f"/api/v1/sessions/{sid}/changes", headers=h["t1"]).json()
            if all(ch["status"] != "asked" for ch in changes):
                break
            assert time.monotonic() < deadline, changes
            time.sleep(0.2)
    finally:
        c.post(f"/api/v1/sessions/{sid}/stop", headers=h["t1"])
    first, second = changes
    assert (first["status"], second["status"]) == ("replaced", "applied"), changes
    assert first["from_trial"] == second["from_trial"] == 2
    assert (
        first["words"] == "2.5 N·m replaced by a later change before trial 2 began (it never held)"
    )
    assert second["words"] == "3.5 N·m → 2 N·m from trial 2"
