"""Sessions through the real app on both databases: validated creation, commands, access."""

from __future__ import annotations

import json
import re
import time
from typing import Any

import pytest
from sqlalchemy import select

from backend.models import AuditEvent, Trial
from backend.services.users import create_user
from tests.api.helpers import PASSWORD, PATIENT, body, wait_for

CIRCLE = {"device": "end_effector", "task": "circle_tracking", "controller": "motion_trend"}
CIRCLE |= {"sim_profile": "S01", "trials": 2}


def test_create_with_defaults_and_run_to_completion(ctx: tuple) -> None:
    c, h, pid = ctx
    r = c.post("/api/v1/sessions", json=body(pid, params={"tau0": 3.0}), headers=h["t1"])
    assert r.status_code == 201, r.text
    s = r.json()
    assert s["status"] == "configured" and s["params"]["tau0"] == 3.0
    assert s["params"]["t_limit"] == 120.0  # defaults filled in
    assert s["sim_model_version"] == "exo-1" and len(s["params_hash"]) == 16
    r = c.post(f"/api/v1/sessions/{s['id']}/start", headers=h["t1"])
    assert r.status_code == 202 and r.json()["status"] == "running"
    done = wait_for(c, h["t1"], s["id"], {"completed"})
    assert done["ended_at"] is not None
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        trials = db.scalars(select(Trial).where(Trial.session_id == s["id"])).all()
    assert sorted(t.index for t in trials) == [1, 2]
    assert all(t.measures["fa"] is not None for t in trials)
    again = c.post(f"/api/v1/sessions/{s['id']}/start", headers=h["t1"])
    assert again.status_code == 409 and "configured" in again.json()["detail"]
    listed = c.get(f"/api/v1/sessions?patient_id={pid}", headers=h["t1"]).json()
    assert [x["id"] for x in listed] == [s["id"]]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"params": {"tau0": 25}}, "tau0 must lie"),
        ({"params": {"tau_0": 3}}, "unknown parameter"),
        ({"params": {"onset": "sometimes"}}, "onset"),
        ({"device": "end_effector"}, "runs on the exoskeleton"),
        ({"controller": "motion_trend"}, "controller 'motion_trend' does not run"),
        ({"sim_profile": "P99"}, "Input should be 'P01'"),  # the cohort ids
        ({"sim_profile": "S01"}, "S01 is not one of the exoskeleton's"),  # another device's
        (CIRCLE | {"sim_profile": "P01"}, "P01 is not one of the end effector's"),
        (CIRCLE | {"params": {"lap_modes": ["active"] * 3}}, "lap_modes gives 3 laps"),
        (CIRCLE | {"params": {"t_healthy": 5.0}}, "unknown parameter"),  # no FA for a lap
    ],
)
def test_settings_out_of_range_are_refused_not_clamped(
    ctx: tuple, changes: dict[str, Any], message: str
) -> None:
    c, h, pid = ctx
    r = c.post("/api/v1/sessions", json=body(pid, **changes), headers=h["t1"])
    assert r.status_code == 422, r.text
    assert message in str(r.json()["detail"])
    assert c.get("/api/v1/sessions", headers=h["t1"]).json() == []


def test_schema_errors_are_422(ctx: tuple) -> None:
    c, h, pid = ctx
    for bad in ({"speed": 0.0}, {"trials": 0}, {"task": "juggling"}, {"extra": 1}):
        r = c.post("/api/v1/sessions", json=body(pid, **bad), headers=h["t1"])
        assert r.status_code == 422, bad
    # a 400-digit integer, as JSON allows it (an attacker's probe: float() of it was a 500)
    raw = json.dumps(body(pid)).replace('"trials": 2', '"params": {"tau0": ' + "9" * 400 + "}")
    r = c.post(
        "/api/v1/sessions", content=raw, headers={**h["t1"], "Content-Type": "application/json"}
    )
    assert r.status_code == 422 and "tau0 must be a finite number" in r.text, r.text[:300]
    assert len(r.content) < 500  # the message, not an echo of the number


@pytest.mark.parametrize(
    ("speed", "words"),
    [
        ("5", "Input should be a valid number"),
        (0.05, "greater than or equal to 0.1"),
        (1000.5, "less than or equal to 1000"),
        (True, "must not be true"),
        ("fast", "Input should be 'realtime' or 'as_fast_as_possible'"),
    ],
)
def test_a_speed_is_a_word_or_a_number_in_its_bounds(ctx: tuple, speed: object, words: str) -> None:
    """The schema says what the API takes (a probe found it unbounded, and the string "5"
    taken): realtime, as_fast_as_possible, or a JSON number from 0.1 to 1000."""
    c, h, pid = ctx
    r = c.post("/api/v1/sessions", json=body(pid, speed=speed), headers=h["t1"])
    assert r.status_code == 422, r.text
    assert words in r.text, r.text
    schema = c.get("/api/v1/openapi.json").json()["components"]["schemas"]["SessionCreate"]
    number = next(o for o in schema["properties"]["speed"]["anyOf"] if o.get("type") == "number")
    assert (number["minimum"], number["maximum"]) == (0.1, 1000.0)
    ok = c.post("/api/v1/sessions", json=body(pid, speed=5), headers=h["t1"])
    assert ok.status_code == 201 and ok.json()["speed"] == "5.0", ok.text


def test_the_fastest_speed_factor_runs_to_its_end(ctx: tuple) -> None:
    """Found by an attacker's probe: speed 1000 (the top of the range) ended in a protective
    stop when the writer fell behind. Faster than real time the simulated world waits for its
    writer, as it does as fast as possible; in real time or slower the loop keeps the clock."""
    from backend.runtime.pacing import waits_for_the_writer

    assert waits_for_the_writer(None) and waits_for_the_writer(1000.0)
    assert not waits_for_the_writer(1.0) and not waits_for_the_writer(0.5)
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid, trials=3, speed=1000), headers=h["t1"]).json()[
        "id"
    ]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    s = wait_for(c, h["t1"], sid, {"completed", "paused", "failed", "stopped"})
    assert s["status"] == "completed", s
    assert len(c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()) == 3


def test_estop_of_a_realtime_session(ctx: tuple) -> None:
    c, h, pid = ctx
    sid = c.post(
        "/api/v1/sessions", json=body(pid, speed="realtime", sim_profile="P05"), headers=h["t1"]
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"]).status_code == 202
    time.sleep(0.5)
    r = c.post(f"/api/v1/sessions/{sid}/estop", headers=h["t1"])
    assert r.status_code == 202
    s = wait_for(c, h["t1"], sid, {"e_stopped"}, timeout=30)
    assert "t1@c.example" in (s["status_reason"] or "")
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        rows = db.scalars(
            select(AuditEvent).where(
                AuditEvent.action == "estop", AuditEvent.resource_id == str(sid)
            )
        ).all()
    # audited just after the answer (its own transaction), with the caller and the outcome
    assert [(e.user_id, e.outcome) for e in rows] == [(s["therapist_id"], "ok")]


def test_another_therapists_session_is_404(ctx: tuple) -> None:
    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    assert c.get(f"/api/v1/sessions/{sid}", headers=h["t2"]).status_code == 404
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h["t2"]).status_code == 404
    assert c.get("/api/v1/sessions", headers=h["t2"]).json() == []
    r = c.post("/api/v1/sessions", json=body(pid), headers=h["t2"])
    assert r.status_code == 404  # nor can they configure one for that patient
    assert c.post(f"/api/v1/sessions/{sid}/pause", headers=h["t1"]).status_code == 409


def test_trials_events_and_signals_in_every_format(ctx: tuple) -> None:
    import csv as csvmod
    import io

    import pyarrow.parquet as pq

    c, h, pid = ctx
    sid = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
    wait_for(c, h["t1"], sid, {"completed"})
    trials = c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    assert [t["index"] for t in trials] == [1, 2]
    first = trials[0]
    for key in ("fa", "time_level", "qom_level", "ranked_level", "tau_aan_nm", "q_rms"):
        assert first[key] is not None
    one = c.get(f"/api/v1/trials/{first['id']}", headers=h["t1"]).json()
    assert one == first
    events = c.get(f"/api/v1/trials/{first['id']}/events", headers=h["t1"]).json()
    assert events[0]["from_state"] == "Q0" and events[0]["eps"] == "eps10"
    js = c.get(f"/api/v1/trials/{first['id']}/signals?format=json", headers=h["t1"]).json()
    assert js["units"]["q"] == "rad" and len(js["columns"]["t"]) > 1000
    r = c.get(f"/api/v1/trials/{first['id']}/signals?format=csv", headers=h["t1"])
    assert r.headers["content-type"].startswith("text/csv")
    rows = list(csvmod.reader(io.StringIO(r.text)))
    assert "q [rad]" in rows[0] and "tau_applied [N.m]" in rows[0]
    qi = rows[0].index("q [rad]")
    assert [float(x[qi]) for x in rows[1:]] == js["columns"]["q"]  # CSV round-trips exactly
    r = c.get(f"/api/v1/trials/{first['id']}/signals?format=parquet", headers=h["t1"])
    table = pq.read_table(io.BytesIO(r.content))
    assert table.column("q").to_pylist() == js["columns"]["q"]
    assert (
        c.get(f"/api/v1/trials/{first['id']}/signals?format=xls", headers=h["t1"]).status_code
        == 422
    )
    assert c.get(f"/api/v1/trials/{first['id']}", headers=h["t2"]).status_code == 404
    assert c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t2"]).status_code == 404


def test_a_patients_trials_across_sessions_in_one_request(ctx: tuple) -> None:
    c, h, pid = ctx
    assert c.get(f"/api/v1/patients/{pid}/trials", headers=h["t1"]).json() == []
    sids = []
    for n in (2, 1):
        sid = c.post("/api/v1/sessions", json=body(pid, trials=n), headers=h["t1"]).json()["id"]
        c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
        wait_for(c, h["t1"], sid, {"completed"})
        sids.append(sid)
    r = c.get(f"/api/v1/patients/{pid}/trials", headers=h["t1"])
    assert r.status_code == 200
    # oldest session first, each in trial order: the per-session lists one after the other
    per_session = [
        t for sid in sids for t in c.get(f"/api/v1/sessions/{sid}/trials", headers=h["t1"]).json()
    ]
    assert r.json() == per_session
    assert [(t["session_id"], t["index"]) for t in r.json()] == [
        (sids[0], 1),
        (sids[0], 2),
        (sids[1], 1),
    ]
    assert c.get(f"/api/v1/patients/{pid}/trials", headers=h["t2"]).status_code == 404
    assert c.get(f"/api/v1/patients/{pid}/trials").status_code == 401
    assert c.get("/api/v1/patients/999999/trials", headers=h["t1"]).status_code == 404


def test_devices_show_which_session_uses_them(ctx: tuple) -> None:
    c, h, pid = ctx
    assert c.get("/api/v1/devices").status_code == 401
    devs = {d["id"]: d for d in c.get("/api/v1/devices", headers=h["t1"]).json()}
    assert set(devs) == {"exoskeleton", "end_effector"}
    assert devs["exoskeleton"]["hard_limit"] == 10.0 and devs["end_effector"]["hard_limit"] == 40
    assert devs["exoskeleton"]["in_use_by_session"] is None
    sid = c.post(
        "/api/v1/sessions", json=body(pid, speed="realtime", sim_profile="P05"), headers=h["t1"]
    ).json()["id"]
    c.post(f"/api/v1/sessions/{sid}/start", headers=h["t1"])
    devs = {d["id"]: d for d in c.get("/api/v1/devices", headers=h["t1"]).json()}
    assert devs["exoskeleton"]["in_use_by_session"] == sid
    assert devs["exoskeleton"]["units"] == 2  # the default SIM_DEVICE_UNITS
    second = c.post("/api/v1/sessions", json=body(pid, speed="realtime"), headers=h["t1"]).json()
    assert c.post(f"/api/v1/sessions/{second['id']}/start", headers=h["t1"]).status_code == 202
    devs = {d["id"]: d for d in c.get("/api/v1/devices", headers=h["t1"]).json()}
    assert devs["exoskeleton"]["in_use_by_sessions"] == [sid, second["id"]]
    assert devs["end_effector"]["in_use_by_sessions"] == []
    third = c.post("/api/v1/sessions", json=body(pid, speed="realtime"), headers=h["t1"]).json()
    r = c.post(f"/api/v1/sessions/{third['id']}/start", headers=h["t1"])
    assert r.status_code == 409 and "in use" in r.json()["detail"]
    assert c.get(f"/api/v1/sessions/{third['id']}", headers=h["t1"]).json()["status"] == (
        "configured"
    )  # refused, nothing lost
    c.post(f"/api/v1/sessions/{second['id']}/stop", headers=h["t1"])
    c.post(f"/api/v1/sessions/{sid}/stop", headers=h["t1"])
    wait_for(c, h["t1"], sid, {"stopped"}, timeout=30)


def option_fields(c, h, task: str) -> list[dict]:  # type: ignore[no-untyped-def]
    options = c.get("/api/v1/protocols", headers=h["t1"]).json()
    return next(o["fields"] for o in options if o["task"] == task)


def test_measures_speak_in_words_and_keep_the_papers_in_their_source(ctx: tuple) -> None:
    """What a therapist reads of a measure (its help) names no equation; where it comes from in
    the papers is its ``source``. A session says its assistance maximum (the "% of max")."""
    c, h, pid = ctx
    devs = {d["id"]: d for d in c.get("/api/v1/devices", headers=h["t1"]).json()}
    for d in devs.values():
        for m in d["measures"]:
            assert not re.search(r"\beqs?\.|seed \d|Table \d|Fig\.", m["help"]), m
    # the session form's settings too: the words a therapist reads, the papers in the source
    for option in c.get("/api/v1/protocols", headers=h["t1"]).json():
        for f in option["fields"]:
            text = " ".join([f["help"], *f["choice_words"].values()])
            assert not re.search(r"\beqs?\.|seed \d|Table \d|Fig\.", text), (option["task"], f)
    fields = {f["name"]: f for f in option_fields(c, h, "table_to_mouth")}
    tau0 = fields["tau0"]
    assert tau0["source"].startswith("seed 1 eq. 7")
    # the one setting beyond the papers says so, and is off by default (eq. 7 as published)
    assert [n for n, f in fields.items() if f["extension"]] == ["fa_weight"]
    weight = fields["fa_weight"]
    assert weight["default"] == 1.0 and weight["level"] == "advanced"
    assert weight["source"].startswith("an extension of this project, not in seed 1")
    fa = next(m for m in devs["exoskeleton"]["measures"] if m["name"] == "fa")
    assert fa["unit"] == "0-4" and fa["help"].startswith(
        "0: could not do the task; 4: as fast and as accurate as the healthy reference"
    )
    assert fa["source"] == "the fuzzy estimate of seed 1 eqs. 3-6"
    s = c.post("/api/v1/sessions", json=body(pid, params={"tau0": 2.5}), headers=h["t1"]).json()
    assert (s["assistance_max"], s["assistance_unit"]) == (2.5, "N·m")


def test_active_sessions_are_only_the_callers_running_or_paused_ones(ctx: tuple) -> None:
    c, h, pid = ctx
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        create_user(db, "admin@c.example", PASSWORD, "admin")
        db.commit()
    tok = c.post(
        "/api/v1/auth/token", data={"username": "admin@c.example", "password": PASSWORD}
    ).json()["access_token"]
    admin = {"Authorization": f"Bearer {tok}"}
    other = {**PATIENT, "mrn": "MRN-8", "display_name": "E. F."}
    pid2 = c.post("/api/v1/patients", json=other, headers=h["t2"]).json()["id"]

    def active(who: dict[str, str]) -> list[dict[str, Any]]:
        r = c.get("/api/v1/sessions", params={"active": "true"}, headers=who)
        assert r.status_code == 200, r.text
        return list(r.json())

    assert active(h["t1"]) == [] and active(h["t2"]) == []
    finished = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    c.post(f"/api/v1/sessions/{finished}/start", headers=h["t1"])
    wait_for(c, h["t1"], finished, {"completed"})
    configured = c.post("/api/v1/sessions", json=body(pid), headers=h["t1"]).json()["id"]
    realtime = body(pid, speed="realtime", trials=10, sim_profile="P05")
    mine = c.post("/api/v1/sessions", json=realtime, headers=h["t1"]).json()["id"]
    assert c.post(f"/api/v1/sessions/{mine}/start", headers=h["t1"]).status_code == 202
    theirs = c.post(
        "/api/v1/sessions", json={**realtime, "patient_id": pid2}, headers=h["t2"]
    ).json()["id"]
    assert c.post(f"/api/v1/sessions/{theirs}/start", headers=h["t2"]).status_code == 202
    try:
        got = active(h["t1"])
        assert [s["id"] for s in got] == [mine]  # not t2's, not the finished or configured one
        assert got[0]["status"] == "running" and got[0]["patient_id"] == pid
        assert got[0]["patient_mrn"] == "MRN-7" and got[0]["patient_display_name"] == "C. D."
        assert got[0]["task"] == "table_to_mouth"  # every field of a session item is there
        assert set(got[0]) >= {"trials", "controller", "created_at", "started_at", "therapist_id"}
        assert [s["id"] for s in active(h["t2"])] == [theirs]
        assert active(h["t2"])[0]["patient_mrn"] == "MRN-8"
        assert {s["id"] for s in active(admin)} == {mine, theirs}  # an admin sees everyone's
        # paused is still active; the filter combines with patient_id and its access rule
        assert c.post(f"/api/v1/sessions/{mine}/pause", headers=h["t1"]).status_code == 202
        assert [s["status"] for s in active(h["t1"])] == ["paused"]
        one = c.get(
            "/api/v1/sessions", params={"active": "true", "patient_id": pid}, headers=h["t1"]
        )
        assert [s["id"] for s in one.json()] == [mine]
        r = c.get("/api/v1/sessions", params={"active": "true", "patient_id": pid}, headers=h["t2"])
        assert r.status_code == 404
        # every session without the filter, each with its patient's MRN and name
        everything = c.get("/api/v1/sessions", headers=h["t1"]).json()
        assert {s["id"] for s in everything} == {finished, configured, mine}
        assert {s["patient_mrn"] for s in everything} == {"MRN-7"}
        assert (
            c.get("/api/v1/sessions", params={"active": "maybe"}, headers=h["t1"]).status_code
            == 422
        )
    finally:
        c.post(f"/api/v1/sessions/{mine}/estop", headers=h["t1"])
        c.post(f"/api/v1/sessions/{theirs}/estop", headers=h["t2"])
    wait_for(c, h["t1"], mine, {"e_stopped"}, timeout=30)
    wait_for(c, h["t2"], theirs, {"e_stopped"}, timeout=30)
    assert active(h["t1"]) == [] and active(h["t2"]) == [] and active(admin) == []
    with c.app.state.sessionmaker() as db:  # type: ignore[attr-defined]
        listed = db.scalars(
            select(AuditEvent).where(
                AuditEvent.action == "list", AuditEvent.resource_type == "session"
            )
        ).all()
    assert any((e.detail or {}).get("active") is True for e in listed)  # the access is audited


def test_the_first_two_sessions_of_a_virtual_patient_at_once_share_its_profile(ctx: Any) -> None:
    """Two sessions of a virtual patient never used before, created at the same moment (the
    soak's slots starting together): the second waits for the first's profile row and takes
    it. Before, both inserted one and the second broke the unique cohort id: a 500."""
    import threading

    from backend.devices.registry import device_of_task
    from backend.models import SimProfile
    from backend.services.sessions import _profile

    client, _h, _pid = ctx
    make = client.app.state.sessionmaker
    spec = device_of_task("pick_and_place")
    first, second = make(), make()
    try:
        mine = _profile(first, "P09", spec)  # inserted, not yet committed
        theirs: list[int] = []
        errors: list[BaseException] = []

        def other() -> None:
            try:
                theirs.append(_profile(second, "P09", spec).id)
                second.commit()
            except BaseException as exc:
                errors.append(exc)

        t = threading.Thread(target=other)
        t.start()
        time.sleep(0.5)  # the other request is waiting on this one's row
        first.commit()
        t.join(20)
        assert not t.is_alive() and errors == [], errors
        assert theirs == [mine.id]
        rows = first.scalars(select(SimProfile).where(SimProfile.cohort_id == "P09")).all()
        assert len(rows) == 1
    finally:
        first.close()
        second.close()
