"""The one closed loop on a 1-DOF linear plant (tests/sim/fake_device.py): milliseconds, no
MuJoCo. Then the tick-overrun stop on both real devices, and a third device added by
registering one module."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from backend.devices.play import check_protocol, run_protocol
from backend.devices.registry import device_of_task, devices
from backend.safety import SafetyEnvelope
from backend.sim.loop import LoopHooks, StopFlag, run
from backend.sim.results import TrialRecord
from backend.vocabulary.declare import ProtocolError
from tests.sim import fake_device
from tests.sim.fake_device import LinearPlant, Reach, ReachParams, limits


def play(
    task: Reach,
    hooks: LoopHooks | None = None,
    plant: LinearPlant | None = None,
    budget: float | None = None,
) -> tuple[LinearPlant, object]:
    plant = plant or LinearPlant()
    hooks = hooks or LoopHooks()
    hooks.tick_budget_s = budget if budget is not None else hooks.tick_budget_s
    out = run(plant, task, SafetyEnvelope(limits(hooks.tick_budget_s)), hooks)
    return plant, out


def test_the_loop_plays_every_trial_in_milliseconds() -> None:
    got: list[TrialRecord] = []
    progress: list[tuple[int, int]] = []
    task = Reach(4, ReachParams())
    start = time.perf_counter()
    plant, out = play(
        task, LoopHooks(on_trial=got.append, on_progress=lambda d, n: progress.append((d, n)))
    )
    assert time.perf_counter() - start < 2.0
    assert out.status == "completed" and out.reason is None
    assert [r.result.index for r in got] == [1, 2, 3, 4]
    assert all(r.result.completed for r in got)
    assert progress == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert out.sim_time_s == pytest.approx(plant.t)
    # every tick: one measurement, one command asked for, one applied, one row recorded
    assert task.ticks == len(plant.applied) == sum(r.signals["t"].size for r in got)


def test_every_command_passes_the_envelope() -> None:
    task = Reach(1, ReachParams(kp=500.0, target_m=1.0))
    plant, _ = play(task)
    assert max(abs(c[0]) for c in plant.applied) <= 20.0  # command_limit, never more


def test_a_nan_command_stops_with_zero_applied() -> None:
    task = Reach(3, ReachParams())
    task.poison_at = 0.05
    plant, out = play(task)
    assert out.status == "protective_stop" and "non_finite_command" in (out.reason or "")
    after = [c for c in plant.applied[50:]]
    assert after and all(c == (0.0,) for c in after)
    assert all(math.isfinite(c[0]) for c in plant.applied)


def test_a_nan_measurement_stops_before_the_task_sees_it() -> None:
    task = Reach(3, ReachParams())
    plant = LinearPlant()
    plant.nan_at = 0.1
    _, out = play(task, plant=plant)
    assert out.status == "protective_stop" and (out.reason or "").startswith("non_finite_sensor")
    assert task.idles >= 1  # the stopped tick asked the task for nothing


def test_a_controller_error_is_a_protective_stop() -> None:
    task = Reach(3, ReachParams())
    task.raise_at = 0.02
    _, out = play(task)
    assert out.status == "protective_stop" and "controller: refused its input" in (out.reason or "")


def test_an_emergency_stop_ends_the_loop_at_the_next_tick() -> None:
    flag = StopFlag()
    task = Reach(3, ReachParams())

    def pace(t: float) -> None:
        if t >= 0.1:
            flag.estop("therapist")

    plant, out = play(task, LoopHooks(pace=pace, stop=flag))
    assert out.status == "e_stopped" and "therapist" in (out.reason or "")
    assert plant.applied[-1] == (0.0,)
    assert out.sim_time_s == pytest.approx(0.102, abs=0.0015)


def test_a_slow_tick_is_a_protective_stop() -> None:
    task = Reach(3, ReachParams())
    task.slow_at = 0.05
    _, out = play(task, budget=0.002)
    assert out.status == "protective_stop" and (out.reason or "").startswith("tick_overrun")


def test_a_sink_that_cannot_keep_up_stops_and_a_hold_can_resume() -> None:
    blocks: list[int] = []
    decisions: list[str] = []

    def sink(key: int, block: dict[str, np.ndarray]) -> bool:
        blocks.append(key)
        return len(blocks) != 3  # the third block is refused once

    def hold(reason: str) -> bool:
        decisions.append(reason)
        return True  # the operator resumes

    task = Reach(2, ReachParams())
    _, out = play(task, LoopHooks(sink=sink, on_protective_stop=hold))
    assert out.status == "completed"
    assert len(decisions) == 1 and "queue full" in decisions[0]


def test_the_time_bound_ends_a_protocol_that_never_finishes() -> None:
    task = Reach(1, ReachParams(target_m=0.5, kp=0.0, trial_limit_s=60.0))
    task.time_bound_s = 0.5
    _, out = play(task)
    assert out.status == "protective_stop" and "time limit" in (out.reason or "")


@pytest.mark.parametrize(
    ("task", "patient", "controller"),
    [("table_to_mouth", "P05", "fasf_aan"), ("circle_tracking", "S01", "motion_trend")],
)
def test_the_tick_overrun_stop_works_on_both_devices(
    task: str, patient: str, controller: str
) -> None:
    r = run_protocol(task, patient, controller, trials=1, hooks=LoopHooks(tick_budget_s=1e-9))
    assert r.status == "protective_stop"
    assert (r.stop_reason or "").startswith("tick_overrun")
    assert r.sim_time_s < 0.05  # the first tick


@pytest.fixture
def third_device():
    spec = fake_device.registered()
    yield spec
    fake_device.remove()


def test_a_third_device_plugs_in_by_registering_one_module(third_device: object) -> None:
    assert device_of_task("fake_reach").kind == "fake_linear"
    assert "fake_linear" in [d.kind for d in devices()]
    proto = check_protocol("fake_reach", "pd", None, {"kp": 80.0})
    assert proto.trials == 2 and proto.params_dict() == {
        "target_m": 0.2,
        "kp": 80.0,
        "trial_limit_s": 3.0,
    }
    with pytest.raises(ProtocolError, match="kp must lie from 0 to 500"):
        check_protocol("fake_reach", "pd", None, {"kp": 1e9})
    with pytest.raises(ProtocolError, match="does not run"):
        check_protocol("fake_reach", "fasf_aan", None, {})
    r = run_protocol("fake_reach", "H00", "pd", trials=2)
    assert r.status == "completed" and r.device == "fake_linear"
    assert [t.result.reach_time_s > 0 for t in r.trials] == [True, True]
    assert r.provenance["sim_model_version"] == "fake-1"


def test_the_parameter_declarations_are_bounded_and_described() -> None:
    for spec in devices():
        for task in spec.tasks:
            for f in spec.params.describe(task.name):
                info = f.info
                assert info.label and info.help and info.group
                if info.kind in ("number", "integer", "numbers"):
                    assert info.maximum is not None and math.isfinite(info.maximum)
                # the default itself passes the check
                check_protocol(task.name, spec.controllers[0].name, None, {f.name: f.default})


def test_the_sample_buffer_keeps_every_row_across_its_blocks_and_trials() -> None:
    """SampleRows (issue 31): rows across block boundaries come back exactly, from any row on;
    a shorter trial after a longer one gives back its own rows only and reuses the blocks."""
    from backend.sim.loop import BLOCK_ROWS, SampleRows

    names = ("t", "a", "b")
    rows = SampleRows(names)
    rng = np.random.default_rng(0)
    long = rng.normal(size=(3 * BLOCK_ROWS + 17, 3))
    for r in long:
        rows.add((float(r[0]), float(r[1]), float(r[2])))
    for start in (0, 1, BLOCK_ROWS - 1, BLOCK_ROWS, 2 * BLOCK_ROWS + 5, len(long) - 1, len(long)):
        got = rows.columns(start)
        for k, name in enumerate(names):
            assert np.array_equal(got[name], long[start:, k]), (name, start)
    sent: list[dict[str, np.ndarray]] = []
    assert rows.send(lambda key, block: sent.append(block) or True, 1) and rows.unsent == 0
    assert np.array_equal(np.concatenate([b["a"] for b in sent]), long[:, 1])
    blocks = list(rows._blocks)
    rows.reset()
    short = rng.normal(size=(BLOCK_ROWS + 3, 3))
    for r in short:
        rows.add((float(r[0]), float(r[1]), float(r[2])))
    assert rows.unsent == len(short)
    assert np.array_equal(rows.columns()["b"], short[:, 2])
    assert rows._blocks == blocks and all(x is y for x, y in zip(rows._blocks, blocks, strict=True))
    rows.reset()
    assert rows.columns()["t"].shape == (0,)
