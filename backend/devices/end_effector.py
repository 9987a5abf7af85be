"""The end effector (seed 2): circle tracking with the motion-trend force field, a passive drive
or no assistance, on the simulated UR5-like robot under admittance control."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from backend.devices.registry import (
    ControllerSpec,
    DeviceSpec,
    LiveReading,
    TaskSpec,
    register,
)
from backend.safety import SafetyLimits
from backend.sim.actuators import FaultInjector
from backend.sim.circle_laps import (
    EE_SIGNALS,
    CircleLaps,
    EEPlant,
    circle_time_bound_s,
    lap_modes,
)
from backend.sim.cohort import seed2
from backend.sim.loop import LoopTask, Plant
from backend.sim.models.end_effector import MODEL_VERSION
from backend.sim.params import EE_DEVICE_LIMIT_N, CircleParams
from backend.sim.patient import VirtualPatient
from backend.sim.plant import EndEffectorPlant
from backend.sim.results import CircleLapResult
from backend.sim.tasks import CIRCLE_CENTER, CIRCLE_RADIUS, CircleTask
from backend.viz.circle import CircleGeometry, CircleView
from backend.viz.views import DeviceView
from backend.vocabulary.declare import ParamSet, ReportProfile
from backend.vocabulary.kinds import Controller, Device, Task


def _params(p: ParamSet) -> CircleParams:
    assert isinstance(p, CircleParams)
    return p


def _circle(laps: int, p: CircleParams) -> CircleTask:
    return CircleTask(
        lap_modes=lap_modes(p, laps, CircleTask().lap_modes), lap_time_limit_s=p.lap_time_limit_s
    )


def make_plant(
    patient: VirtualPatient, task: str, params: ParamSet, seed: int, faults: FaultInjector | None
) -> Plant:
    p = _params(params)
    circle = CircleTask()
    return EndEffectorPlant(
        patient,
        circle.center,
        circle.radius,
        seed=seed,
        control_period=p.period,
        force_noise_n=p.force_noise_n,
        faults=faults,
    )


def make_task(task: str, controller: str, trials: int, params: ParamSet, plant: Plant) -> LoopTask:
    assert isinstance(plant, EEPlant)
    p = _params(params)
    return CircleLaps(_circle(trials, p), controller, trials, p, plant)


def safety_limits(plant: Plant, params: ParamSet, tick_budget_s: float | None) -> SafetyLimits:
    p = _params(params)
    cx, cy, cz = CircleTask().center
    return SafetyLimits(
        command_limit=p.force_limit_n,
        device_limit=EE_DEVICE_LIMIT_N,
        position_ranges=((cx - 0.4, cx + 0.4), (cy - 0.4, cy + 0.4), (cz - 0.3, cz + 0.3)),
        fade_margin=0.02,
        max_speed=1.0,
        max_effort=60.0,
        effort_sensor_range=200.0,
        stale_after=0.05,
        frozen_ticks=100 if p.force_noise_n > 0 else 0,
        tick_budget=tick_budget_s or 1.0,
        vector=True,
    )


def time_bound_s(task: str, trials: int, params: ParamSet) -> float:
    return circle_time_bound_s(trials, _params(params).lap_time_limit_s)


def view(task: str, patient_id: str, params: Mapping[str, object]) -> DeviceView:
    """The circle on the table, the hand's path, the force field against its limit."""
    circle = CircleTask()
    limit, r_s = params.get("force_limit_n"), params.get("r_s")
    return CircleView(
        CircleGeometry(circle.center, circle.radius),
        force_limit_n=float(limit) if isinstance(limit, int | float) else None,
        r_s_m=float(r_s) if isinstance(r_s, int | float) else None,
    )


def live_reading(block: Mapping[str, NDArray[np.float64]]) -> LiveReading:
    """The force field's size now (normal + tangential, N); assisting while it pushes."""
    force = float(block["f_an"][-1] + block["f_at"][-1])
    return LiveReading(force_n=force, engaged=force > 0.0)


SPEC = register(
    DeviceSpec(
        kind=Device.END_EFFECTOR,
        label="End effector",
        description="UR5-based end-effector robot (seed 2)",
        hard_limit=EE_DEVICE_LIMIT_N,
        hard_limit_unit="N",
        tasks=(
            TaskSpec(
                Task.CIRCLE_TRACKING,
                "Circle tracking (end effector)",
                6,
                "Guide the robot's handle round a circle on the table, lap after lap.",
                "Laps of the circle, each with the subject's behaviour for it; the paper uses six "
                "(two active, two poor, two slacking).",
            ),
        ),
        controllers=(
            ControllerSpec(Controller.MOTION_TREND, "Motion-trend force field"),
            ControllerSpec(Controller.PASSIVE, "Passive (the device drives the movement)"),
            ControllerSpec(Controller.NONE, "None (device transparent)"),
        ),
        params=CircleParams,
        result=CircleLapResult,
        result_noun="lap",
        signals=EE_SIGNALS,
        model_version=MODEL_VERSION,
        control_period_s=0.008,
        physics_step_s=0.001,
        make_plant=make_plant,
        make_task=make_task,
        safety_limits=safety_limits,
        time_bound_s=time_bound_s,
        cohort=seed2,
        view=view,
        view_words="the circle and the hand's path, the guiding and pushing forces, the distance "
        "from the path, each lap's subject behaviour",
        live_reading=live_reading,
        report=ReportProfile(
            headline="mae_mm",
            higher_is_better=False,
            trend_per_trial=0.5,  # mm per lap
            clear_change=1.0,  # mm
            assistance=("anaf_n", "ataf_n"),
            limit_param="force_limit_n",
            trial_plot="lap_over_time",
            plot_params=(("center", CIRCLE_CENTER), ("radius", CIRCLE_RADIUS)),
            signals=("t", "x", "y", "z", "d", "f_an", "f_at"),
        ),
    )
)
