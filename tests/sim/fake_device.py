"""A third device, registered only by the tests: a 1-DOF linear plant (a mass on a damper) and a
reaching task with a PD controller, declared in this one module the way a real device module is
(its parameters, its result, its signals, its plant and task, one ``register``). No MuJoCo."""

from __future__ import annotations

import math
from dataclasses import dataclass

from backend.devices.registry import ControllerSpec, DeviceSpec, TaskSpec, register, unregister
from backend.safety import SafetyLimits
from backend.sim.actuators import FaultInjector
from backend.sim.loop import LoopTask, Measurement, Plant
from backend.sim.patient import VirtualPatient
from backend.sim.results import TrialRecord
from backend.vocabulary.declare import ParamSet, SignalSpec, measure, param

KIND = "fake_linear"
TASK = "fake_reach"


class LinearPlant(Plant):
    """m x'' = u - b x' (+ a disturbance), integrated exactly enough with small steps."""

    def __init__(self, mass: float = 1.0, damping: float = 4.0, step: float = 0.001) -> None:
        self.mass, self.damping, self.step = mass, damping, step
        self.x = 0.0
        self.v = 0.0
        self.time = 0.0
        self.u = 0.0
        self.applied: list[tuple[float, ...]] = []
        self.nan_at: float | None = None  # the sensor reads NaN from this time on

    @property
    def t(self) -> float:
        return self.time

    def measure(self) -> Measurement:
        x = math.nan if self.nan_at is not None and self.time >= self.nan_at else self.x
        return Measurement(self.time, self.time, (x,), (self.v,), (self.u,))

    def apply(self, command: tuple[float, ...]) -> None:
        self.applied.append(command)
        self.u = command[0]

    def advance(self, dt: float) -> None:
        n = max(1, round(dt / self.step))
        h = dt / n
        for _ in range(n):
            a = (self.u - self.damping * self.v) / self.mass
            self.v += a * h
            self.x += self.v * h
            self.time += h

    def gravity_torque(self) -> tuple[float, ...]:
        return (0.0,)


@dataclass(frozen=True)
class ReachParams(ParamSet):
    target_m: float = param(
        0.2, "Target", "How far to reach.", group="protocol", unit="m", minimum=0.01, maximum=1.0
    )
    kp: float = param(
        60.0, "Stiffness", "PD gain.", group="assistance", unit="N/m", minimum=0.0, maximum=500.0
    )
    trial_limit_s: float = param(
        3.0,
        "Trial limit",
        "Seconds per trial.",
        group="protocol",
        unit="s",
        minimum=0.1,
        maximum=60.0,
    )


@dataclass(frozen=True)
class ReachResult:
    index: int = measure("Trial", "", "Trial number.", "d")
    kind: str = measure("Kind", "", "assisted.", "s")
    completed: bool = measure("Completed", "", "The target was reached.", "b")
    reach_time_s: float = measure("Reach time", "s", "Time to the target.", ".2f")


class Reach(LoopTask):
    """Reach ``target_m`` and come back to 0, ``trials`` times, under a PD controller."""

    def __init__(self, trials: int, params: ReachParams, period: float = 0.001) -> None:
        super().__init__(
            ("t", "x", "u"), period, (0.0,), trials, trials * params.trial_limit_s + 1.0
        )
        self.p = params
        self.key = 1
        self.t0 = 0.0
        self.target = params.target_m
        self.poison_at: float | None = None  # the controller answers NaN from this time on
        self.raise_at: float | None = None  # the controller raises ValueError from this time on
        self.slow_at: float | None = None  # one tick takes 5 ms of wall time
        self.ticks = 0
        self.idles = 0
        self.last_x = 0.0

    def command(self, t: float, meas: Measurement) -> tuple[float, ...]:
        self.ticks += 1
        if self.poison_at is not None and t >= self.poison_at:
            return (math.nan,)
        if self.raise_at is not None and t >= self.raise_at:
            raise ValueError("refused its input")
        if self.slow_at is not None and t >= self.slow_at:
            self.slow_at = None
            import time

            time.sleep(0.005)
        return (self.p.kp * (self.target - meas.position[0]) - 8.0 * meas.velocity[0],)

    def idle(self) -> None:
        self.idles += 1

    def observe(self, t: float, meas: Measurement, cmd: tuple[float, ...]) -> None:
        self.samples.add((t, meas.position[0], cmd[0]))
        self.last_x = meas.position[0]

    def conclude(self, t: float) -> None:
        reached = abs(self.last_x - self.target) < 0.005
        timed_out = t - self.t0 >= self.p.trial_limit_s
        if not (reached or timed_out):
            return
        index = len(self.records) + 1
        res = ReachResult(index, "assisted", reached, t - self.t0)
        self.finish_trial(TrialRecord(res, self.t0, [], [], self.samples.columns()))
        self.samples.reset()
        self.t0 = t
        self.target = 0.0 if self.target else self.p.target_m
        self.key = index + 1
        self.done = len(self.records) >= self.trials


def limits(tick_budget_s: float | None = None) -> SafetyLimits:
    return SafetyLimits(
        command_limit=20.0,
        device_limit=50.0,
        position_ranges=((-1.0, 1.5),),
        fade_margin=0.0,
        max_speed=5.0,
        max_effort=100.0,
        effort_sensor_range=200.0,
        stale_after=0.05,
        frozen_ticks=0,
        tick_budget=tick_budget_s or 1.0,
    )


def _plant(
    patient: VirtualPatient, task: str, params: ParamSet, seed: int, faults: FaultInjector | None
) -> Plant:
    return LinearPlant()


def _task(task: str, controller: str, trials: int, params: ParamSet, plant: Plant) -> LoopTask:
    assert isinstance(params, ReachParams)
    return Reach(trials, params)


SPEC = DeviceSpec(
    kind=KIND,
    label="Linear test rig",
    description="A 1-DOF linear plant for the loop's tests",
    hard_limit=50.0,
    hard_limit_unit="N",
    tasks=(TaskSpec(TASK, "Reach and return", 2),),
    controllers=(ControllerSpec("pd", "PD"),),
    params=ReachParams,
    result=ReachResult,
    result_noun="trial",
    signals=(
        SignalSpec("t", "s", "time"),
        SignalSpec("x", "m", "position"),
        SignalSpec("u", "N", "command"),
    ),
    model_version="fake-1",
    control_period_s=0.001,
    physics_step_s=0.001,
    make_plant=_plant,
    make_task=_task,
    safety_limits=lambda plant, params, budget: limits(budget),
    time_bound_s=lambda task, trials, params: trials * 4.0,
    cohort=lambda: [],
)


def registered() -> DeviceSpec:
    return register(SPEC)


def remove() -> None:
    unregister(KIND)
