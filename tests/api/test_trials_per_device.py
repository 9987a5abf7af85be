"""GET /sessions/{id}/trials answers each device's own measures: a circle-tracking lap its path
error and forces (seed 2, eqs. 34-36), an exoskeleton trial today's fields; neither the other's."""

from __future__ import annotations

from backend.sim.results import CircleLapResult, ExoTrialResult
from backend.vocabulary.declare import measures_of
from tests.api.helpers import body, wait_for

LAP_FIELDS = {m.name for m in measures_of(CircleLapResult)}
EXO_FIELDS = {m.name for m in measures_of(ExoTrialResult)}
COMMON = {"index", "kind", "completed", "assisted_time_s", "assisted_time_pct"}  # both devices


def _run(c, h, pid: int, **kw: object) -> list[dict[str, object]]:  # type: ignore[no-untyped-def]
    sid = c.post("/api/v1/sessions", json=body(pid, **kw), headers=h).json()["id"]
    assert c.post(f"/api/v1/sessions/{sid}/start", headers=h).status_code == 202
    wait_for(c, h, sid, {"completed"})
    r = c.get(f"/api/v1/sessions/{sid}/trials", headers=h)
    assert r.status_code == 200
    return r.json()


def test_a_lap_is_served_with_its_own_measures(ctx: tuple) -> None:
    c, h, pid = ctx
    laps = _run(
        c,
        h["t1"],
        pid,
        device="end_effector",
        task="circle_tracking",
        controller="motion_trend",
        trials=2,
        sim_profile="S01",
    )
    assert [lap["index"] for lap in laps] == [1, 2]
    for lap in laps:
        assert lap["device"] == "end_effector"
        assert set(lap) >= LAP_FIELDS
        assert not (EXO_FIELDS - COMMON) & set(lap), "no exoskeleton field on a lap"
        assert lap["kind"] == "assisted" and lap["subject_mode"] == "active"
        assert lap["lap_time_s"] > 0 and 0 < lap["mae_mm"] <= lap["max_deviation_mm"]
        assert lap["anaf_n"] >= 0 and lap["ataf_n"] >= 0
        assert lap["mse_mm2"] >= lap["mae_mm"] ** 2 * 0.999  # mean of squares >= square of mean
    one = c.get(f"/api/v1/trials/{laps[0]['id']}", headers=h["t1"]).json()
    assert one == laps[0]


def test_an_exoskeleton_trial_keeps_its_fields(ctx: tuple) -> None:
    c, h, pid = ctx
    trials = _run(c, h["t1"], pid, trials=1)
    (t,) = trials
    assert t["device"] == "exoskeleton" and t["kind"] == "evaluation"
    assert set(t) >= EXO_FIELDS and t["fa"] is not None
    assert not (LAP_FIELDS - COMMON) & set(t)


def test_the_schema_names_each_device(ctx: tuple) -> None:
    c, _, _ = ctx
    schemas = c.get("/api/v1/openapi.json").json()["components"]["schemas"]
    lap = schemas["EndEffectorTrialPublic"]["properties"]
    assert "mae_mm" in lap and "fa" not in lap
    assert "mm" in lap["mae_mm"]["description"]
    assert "fa" in schemas["ExoskeletonTrialPublic"]["properties"]
