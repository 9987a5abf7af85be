"""GET /protocols: the form's fields carry exactly the ranges POST /sessions enforces."""

from __future__ import annotations

import math
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.services.protocols import SESSION_LIMITS, protocol_options, validate_protocol
from backend.vocabulary.declare import ProtocolError

OPTIONS = protocol_options()
NUMERIC = [
    (o["task"], o["controllers"][0]["name"], f)
    for o in OPTIONS
    for f in o["fields"]
    if f["kind"] in ("number", "integer", "numbers")
]


def _value(f: dict[str, Any], x: float) -> Any:
    if f["kind"] == "integer":
        return int(x)
    if f["kind"] == "numbers":
        return [x] * int(f["length"])
    return x


#: a field bounded below by a partner too: the partner set to its own lowest value
PARTNER = {
    "t_limit": {"t_healthy": 0.0},
    "q_limit": {"q_healthy": 0.0},
    "k_an_max": {"k_an_min": 0.0},
    "r_m": {"r_s": 0.0},
    "w_max": {"w_min": 0.0},
}


#: a field bounded above by a partner too: the partner set to its own highest value
UPPER_PARTNER = {
    "t_healthy": {"t_limit": 600.0},  # below t_limit
    "q_healthy": {"q_limit": 10.0},
    "k_an_min": {"k_an_max": 2000.0},
    "r_s": {"r_m": 0.2},
    "w_min": {"w_max": 1.0},
}


def _ok(task: str, controller: str, params: dict[str, Any], upper: bool = False) -> bool:
    """Accepted alone (with its partner); at an upper bound with one trial, so that the
    session's total time and size (checked too) do not decide."""
    (name,) = params
    partner = (UPPER_PARTNER if upper else PARTNER).get(name, {})
    try:
        validate_protocol(task, controller, 1 if upper else None, {**partner, **params})
    except (ProtocolError, ValueError):
        return False
    return True


@pytest.mark.parametrize(("task", "controller", "field"), NUMERIC, ids=lambda v: str(v)[:40])
def test_every_numeric_bound_is_the_api_bound(
    task: str, controller: str, field: dict[str, Any]
) -> None:
    name, lo, hi = field["name"], field["minimum"], field["maximum"]
    step = 1.0 if field["kind"] == "integer" else 1e-3
    default = field["default"]
    if default is not None:
        assert _ok(task, controller, {name: default}), f"{name}: its default is refused"
    if lo is not None:
        # just outside the lower bound is refused, just inside accepted
        assert not _ok(task, controller, {name: _value(field, lo - step)}), name
        inside = lo + step if field["exclusive_minimum"] else lo
        at = _ok(task, controller, {name: _value(field, lo)})
        assert at is not field["exclusive_minimum"], f"{name}: exclusivity of {lo} is wrong"
        assert _ok(task, controller, {name: _value(field, inside)}), f"{name}={inside}"
    assert hi is not None, f"{name} has no upper bound"
    assert math.isfinite(hi), name
    if hi is not None:
        assert not _ok(task, controller, {name: _value(field, hi + step)}, upper=True), name
        at_top = _ok(task, controller, {name: _value(field, hi)}, upper=True)
        assert at_top is not field["exclusive_maximum"], f"{name}={hi}"


@pytest.mark.parametrize(
    ("task", "params", "field"),
    [
        ("table_to_mouth", {"torque_noise_nm": 1e308}, "torque_noise_nm"),
        ("table_to_mouth", {"n_levels": 10**19}, "n_levels"),
        ("table_to_mouth", {"tau0": 10**400}, "tau0"),  # too large for a float: was a 500
        ("table_to_mouth", {"n_levels": -(10**400)}, "n_levels"),
        ("table_to_mouth", {"n_levels": 4.5}, "n_levels"),
        ("table_to_mouth", {"rest_s": 1e308}, "rest_s"),
        ("table_to_mouth", {"k": float("nan")}, "k"),
        ("table_to_mouth", {"beta": [1.0, float("inf")]}, "beta[1]"),
        ("table_to_mouth", {"tau0": True}, "tau0"),
        ("circle_tracking", {"lap_modes": ["active"] * 1000}, "lap_modes"),
        ("circle_tracking", {"period": 1e-9}, "period"),
    ],
)
def test_absurd_values_are_refused_naming_the_field(
    task: str, params: dict[str, Any], field: str
) -> None:
    ctrl = "motion_trend" if task == "circle_tracking" else "fasf_aan"
    with pytest.raises(ProtocolError, match=field.replace("[", r"\[")) as err:
        validate_protocol(task, ctrl, None, params)
    assert len(str(err.value)) < 200


def test_a_session_that_could_run_too_long_is_refused() -> None:
    # each setting in range, together over the limit: 100 trials of long phases
    params = {"beta": [600.0, 600.0], "hard_limit_factor": 10.0}
    with pytest.raises(ProtocolError, match="simulated time"):
        validate_protocol("table_to_mouth", "fasf_aan", 100, params)
    proto = validate_protocol("table_to_mouth", "fasf_aan", 10, {})  # the paper's protocol fits
    assert proto.trials == 10
    assert SESSION_LIMITS.max_simulated_s == OPTIONS[0]["max_simulated_s"]
    with pytest.raises(ProtocolError, match="GiB"):
        validate_protocol(
            "circle_tracking", "motion_trend", 100, {"period": 0.001, "lap_time_limit_s": 140.0}
        )


def test_choice_fields_accept_each_choice_and_refuse_others() -> None:
    for o in OPTIONS:
        ctrl = o["controllers"][0]["name"]
        for f in o["fields"]:
            if f["kind"] == "choice":
                for c in f["choices"]:
                    assert _ok(o["task"], ctrl, {f["name"]: c})
                assert not _ok(o["task"], ctrl, {f["name"]: "no-such-choice"})
            if f["kind"] == "choices":
                assert _ok(o["task"], ctrl, {f["name"]: list(f["choices"])})
                assert not _ok(o["task"], ctrl, {f["name"]: ["no-such-mode"]})


def test_the_fields_are_the_params_keys_and_carry_units_and_words() -> None:
    from backend.devices.registry import device

    for o in OPTIONS:
        # the form is the device's parameter class: its fields, defaults and words
        defaults = device(o["device"]).params().to_dict()
        for f in o["fields"]:
            assert f["name"] in defaults
            assert f["default"] == defaults[f["name"]]
            assert len(f["help"]) > 20
            assert f["level"] in ("clinical", "advanced")
        names = {f["name"] for f in o["fields"]}
        assert names == set(defaults), "every parameter is a field, with its bounds"
        if o["device"] == "exoskeleton":
            # the list: tau0, k, N, beta, lambda, t_healthy, t_limit, q thresholds, onset
            assert {"tau0", "k", "n_levels", "beta", "range_of_motion", "t_healthy"} <= names
            assert {"t_limit", "q_healthy", "q_limit", "onset"} <= names
        else:
            assert {"k_an_min", "k_an_max", "r_s", "r_m", "f_at_max"} <= names
        assert o["profiles"] and o["controllers"]
    tau0 = next(f for f in OPTIONS[1]["fields"] if f["name"] == "tau0")
    assert tau0["unit"] == "N·m" and tau0["default"] == 3.5 and math.isclose(tau0["maximum"], 10)


def test_get_protocols_needs_a_token_and_answers_the_options(
    ctx: tuple[TestClient, dict[str, dict[str, str]], int],
) -> None:
    c, h, _ = ctx
    assert c.get("/api/v1/protocols").status_code == 401
    r = c.get("/api/v1/protocols", headers=h["t1"])
    assert r.status_code == 200
    body = r.json()
    assert [o["task"] for o in body] == ["pick_and_place", "table_to_mouth", "circle_tracking"]
    assert body[1]["trials_default"] == 10 and body[2]["trials_default"] == 6
    assert any(p["id"] == "P07" for p in body[1]["profiles"])


def test_therapists_list_a_therapist_sees_only_themselves(
    ctx: tuple[TestClient, dict[str, dict[str, str]], int],
) -> None:
    c, h, _ = ctx
    r = c.get("/api/v1/auth/therapists", headers=h["t1"])
    assert r.status_code == 200
    assert [u["email"] for u in r.json()] == ["t1@c.example"]
    assert c.get("/api/v1/auth/therapists").status_code == 401


def test_the_form_reads_degrees_and_offers_the_papers_presets(
    ctx: tuple[TestClient, dict[str, dict[str, str]], int],
) -> None:
    """Issue 16, point 5: a radian setting says it is read in degrees; beta, the range of motion
    and the QoM time base are advanced; the exoskeleton tasks offer seed 1's presets by
    severity, the circle task (one setting in seed 2) none; choices have words."""
    c, h, _ = ctx
    opts = {o["task"]: o for o in c.get("/api/v1/protocols", headers=h["t1"]).json()}
    ttm = {f["name"]: f for f in opts["table_to_mouth"]["fields"]}
    rom = ttm["range_of_motion"]
    assert rom["unit"] == "rad" and rom["display_unit"] == "°"
    assert math.isclose(rom["display_factor"], 180 / math.pi)
    assert ttm["tau0"]["display_factor"] == 1 and ttm["tau0"]["display_unit"] == "N·m"
    for name in ("beta", "range_of_motion", "qom_time_base"):
        assert ttm[name]["level"] == "advanced", name
    assert ttm["onset"]["choice_words"]["after_timeout"].startswith("After the phase's time limit")
    presets = {p["severity"]: p for p in opts["table_to_mouth"]["presets"]}
    assert set(presets) == {"severe", "moderate", "mild"}
    assert presets["severe"]["values"]["onset"] == "after_timeout"
    assert "seed 1" in presets["severe"]["source"]
    assert opts["circle_tracking"]["presets"] == []
