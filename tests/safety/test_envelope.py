"""The safety envelope holds for every input, NaN included (controllers.md section 8)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from backend.safety import SafetyEnvelope, SafetyLimits, StopKind

RANGES = ((-1.0, 1.5), (0.0, 2.4))


def exo(**kw: object) -> SafetyEnvelope:
    args: dict[str, object] = {
        "command_limit": 3.5,
        "device_limit": 10.0,
        "position_ranges": RANGES,
    }
    args.update(kw)
    return SafetyEnvelope(SafetyLimits(**args))  # type: ignore[arg-type]


anything = st.floats(allow_nan=True, allow_infinity=True)
inside = st.tuples(st.floats(-1.0, 1.5), st.floats(0.0, 2.4))


@given(st.tuples(anything, anything), st.tuples(anything, anything))
def test_command_never_exceeds_limits(command: tuple[float, float], q: tuple[float, float]) -> None:
    env = exo()
    out = env.limit(0.0, command, q)
    assert all(math.isfinite(c) and abs(c) <= 3.5 for c in out)


@given(st.tuples(anything, anything, anything), st.floats(1.0, 40.0))
def test_vector_command_norm_never_exceeds_limit(f: tuple[float, ...], cap: float) -> None:
    env = SafetyEnvelope(
        SafetyLimits(
            command_limit=cap,
            device_limit=40.0,
            position_ranges=((-1, 1), (-1, 1), (-1, 1)),
            vector=True,
        )
    )
    out = env.limit(0.0, f, (0.0, 0.0, 0.0))
    assert all(math.isfinite(c) for c in out)
    assert math.sqrt(sum(c * c for c in out)) <= cap * (1 + 1e-12)


@given(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), inside)
def test_finite_command_within_limit_passes_unchanged_away_from_limits(
    command: tuple[float, float], q: tuple[float, float]
) -> None:
    env = exo(fade_margin=0.0)
    out = env.limit(0.0, command, q)
    assert out == tuple(max(-3.5, min(3.5, c)) for c in command)


def test_session_limit_above_device_limit_refused() -> None:
    with pytest.raises(ValueError, match="hard limit"):
        SafetyLimits(command_limit=12.0, device_limit=10.0, position_ranges=RANGES)


def test_assistance_toward_a_limit_fades_and_away_is_kept() -> None:
    env = exo()  # 5 deg margin
    m = env.limits.fade_margin
    hi = RANGES[0][1]
    assert env.limit(0.0, (2.0, 0.0), (hi - m / 2, 1.0))[0] == pytest.approx(1.0)
    assert env.limit(0.0, (2.0, 0.0), (hi, 1.0))[0] == 0.0
    assert env.limit(0.0, (-2.0, 0.0), (hi, 1.0))[0] == -2.0  # away from the limit: kept
    assert env.limit(0.0, (0.0, -2.0), (0.0, 0.0))[1] == 0.0  # at the lower limit


def test_past_the_limit_the_device_holds() -> None:
    env = exo()
    stop = env.check(1.0, 1.0, (1.6, 1.0), (0.0, 0.0), (0.0, 0.0))
    assert stop is not None
    assert stop.kind is StopKind.POSITION_LIMIT
    assert env.limit(1.0, (-2.0, 1.0), (1.6, 1.0)) == (0.0, 0.0)


@pytest.mark.parametrize(
    ("q", "qd", "tau", "stamp", "kind"),
    [
        ((math.nan, 1.0), (0.0, 0.0), (0.0, 0.0), 0.0, StopKind.NON_FINITE_SENSOR),
        ((0.0, 1.0), (math.inf, 0.0), (0.0, 0.0), 0.0, StopKind.NON_FINITE_SENSOR),
        ((0.0, 1.0), (0.0, 0.0), (0.0, -math.inf), 0.0, StopKind.NON_FINITE_SENSOR),
        ((0.0, 1.0), (0.0, 0.0), (0.0, 0.0), math.nan, StopKind.NON_FINITE_SENSOR),
        ((0.0, 1.0), (0.0, 0.0), (0.0, 0.0), -0.5, StopKind.SENSOR_STALE),
        ((0.0, 1.0), (4.0, 0.0), (0.0, 0.0), 0.0, StopKind.OVERSPEED),
        ((0.0, 1.0), (0.0, 0.0), (0.0, 20.0), 0.0, StopKind.EFFORT_LIMIT),
        ((0.0, 1.0), (0.0, 0.0), (500.0, 0.0), 0.0, StopKind.SENSOR_OUT_OF_RANGE),
        ((0.0, -0.2), (0.0, 0.0), (0.0, 0.0), 0.0, StopKind.POSITION_LIMIT),
    ],
)
def test_protective_stops(
    q: tuple[float, float],
    qd: tuple[float, float],
    tau: tuple[float, float],
    stamp: float,
    kind: StopKind,
) -> None:
    env = exo()
    stop = env.check(0.0, stamp, q, qd, tau)
    assert stop is not None
    assert stop.kind is kind
    assert stop.message
    # latched: zero assistance until reset, even for a good measurement afterwards
    assert env.check(0.001, 0.001, (0.0, 1.0), (0.0, 0.0), (0.0, 0.0)) is stop
    assert env.limit(0.001, (1.0, 1.0), (0.0, 1.0)) == (0.0, 0.0)
    env.reset()
    assert env.limit(0.002, (1.0, 1.0), (0.0, 1.0)) == (1.0, 1.0)


def test_frozen_sensor_detected() -> None:
    env = exo(frozen_ticks=10)
    for k in range(9):
        assert env.check(k * 1e-3, k * 1e-3, (0.0, 1.0), (0.0, 0.0), (0.5, 0.5)) is None
    stop = env.check(0.01, 0.01, (0.0, 1.0), (0.0, 0.0), (0.5, 0.5))
    assert stop is not None
    assert stop.kind is StopKind.SENSOR_FROZEN


def test_non_finite_command_stops() -> None:
    env = exo()
    assert env.limit(0.0, (math.nan, 0.0), (0.0, 1.0)) == (0.0, 0.0)
    assert env.stop is not None
    assert env.stop.kind is StopKind.NON_FINITE_COMMAND


def test_tick_overrun_and_emergency_stop() -> None:
    env = exo()
    assert env.report_tick(0.0, 0.001) is None
    stop = env.report_tick(0.1, 0.02)
    assert stop is not None
    assert stop.kind is StopKind.TICK_OVERRUN
    env.reset()
    e = env.emergency_stop(0.2, "therapist")
    assert e.emergency
    assert env.limit(0.2, (1.0, 1.0), (0.0, 1.0)) == (0.0, 0.0)
    with pytest.raises(RuntimeError, match="emergency"):
        env.reset()


def test_emergency_stop_overrides_a_protective_stop() -> None:
    env = exo()
    env.protective_stop(0.0, "queue full")
    assert env.emergency_stop(0.1).emergency
