"""The exoskeleton (seed 1): pick-and-place (shoulder) and table-to-mouth (elbow) with FASF-AAN,
ranked AAN, passive or no assistance, on the simulated 5-DOF exoskeleton with its LQGi torque
servos."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from backend.controller.automaton import AutomatonParams, TaskAutomaton
from backend.devices.registry import (
    ControllerSpec,
    DeviceSpec,
    LiveReading,
    TaskSpec,
    register,
)
from backend.safety import SafetyLimits
from backend.sim.actuators import FaultInjector
from backend.sim.anthropometry import arm_segments
from backend.sim.cohort import by_id, case_patients, healthy, seed1
from backend.sim.exo_trials import EXO_SIGNALS, ExoPlant, ExoTrials, exo_time_bound_s
from backend.sim.loop import LoopTask, Plant
from backend.sim.models.exoskeleton import MODEL_VERSION
from backend.sim.params import EXO_DEVICE_LIMIT_NM, ExoParams
from backend.sim.patient import VirtualPatient
from backend.sim.plant import ExoskeletonPlant
from backend.sim.results import ExoTrialResult
from backend.sim.tasks import exo_task
from backend.viz.exo import ArmGeometry, ExoView
from backend.viz.views import DeviceView
from backend.vocabulary.declare import ParamSet, ReportProfile
from backend.vocabulary.kinds import Controller, Device, Task

#: the mechanical stops (the elbow's lower one is the table) plus this much compliance
RANGE_TOLERANCE_RAD = math.radians(2.0)
CONTROL_PERIOD_S = 0.001


def _params(p: ParamSet) -> ExoParams:
    assert isinstance(p, ExoParams)
    return p


def make_plant(
    patient: VirtualPatient, task: str, params: ParamSet, seed: int, faults: FaultInjector | None
) -> Plant:
    p = _params(params)
    plant = ExoskeletonPlant(
        patient,
        exo_task(task, p.range_of_motion).joint,
        seed=seed,
        actuator_gain=p.actuator_gain,
        torque_noise_nm=p.torque_noise_nm,
        angle_noise_rad=p.angle_noise_rad,
        faults=faults,
    )
    plant.tau0 = p.tau0
    return plant


def make_task(task: str, controller: str, trials: int, params: ParamSet, plant: Plant) -> LoopTask:
    assert isinstance(plant, ExoPlant)
    p = _params(params)
    return ExoTrials(
        exo_task(task, p.range_of_motion), controller, trials, p, plant, CONTROL_PERIOD_S
    )


def safety_limits(plant: Plant, params: ParamSet, tick_budget_s: float | None) -> SafetyLimits:
    assert isinstance(plant, ExoPlant)
    p = _params(params)
    return SafetyLimits(
        command_limit=p.tau0,
        device_limit=EXO_DEVICE_LIMIT_NM,
        position_ranges=tuple(
            (lo - RANGE_TOLERANCE_RAD, hi + RANGE_TOLERANCE_RAD) for lo, hi in plant.ranges
        ),
        max_speed=6.0,
        max_effort=EXO_DEVICE_LIMIT_NM * 1.3,
        effort_sensor_range=50.0,
        stale_after=0.02,
        frozen_ticks=50 if p.torque_noise_nm > 0 else 0,
        tick_budget=tick_budget_s or 1.0,
    )


def time_bound_s(task: str, trials: int, params: ParamSet) -> float:
    p = _params(params)
    phases = TaskAutomaton(task, AutomatonParams(beta=p.beta)).phases
    return exo_time_bound_s(trials, [ph.beta for ph in phases], p.hard_limit_factor, p.rest_s)


#: the shoulder's height above the floor in the exoskeleton scene (table top 0.72 m)
TABLE_TOP_M = 0.72


def view(task: str, patient_id: str, params: Mapping[str, object]) -> DeviceView:
    """The patient's arm (segment lengths from their anthropometry), torques against tau0."""
    patient = by_id(patient_id)
    seg = arm_segments(patient.weight_kg, patient.height_m)
    geom = ArmGeometry(
        seg["upper_arm"].length,
        seg["forearm"].length,
        seg["hand"].length,
        (0.0, 0.0, TABLE_TOP_M + seg["upper_arm"].length),
    )
    tau0 = params.get("tau0")
    return ExoView(geom, tau0=float(tau0) if isinstance(tau0, int | float) else None)


def live_reading(block: Mapping[str, NDArray[np.float64]]) -> LiveReading:
    """The torque the task joint's servo applied last, and whether assistance is engaged."""
    return LiveReading(torque_nm=float(block["tau_applied"][-1]), engaged=bool(block["assist"][-1]))


TRIALS_HELP = (
    "With FASF-AAN or ranked assistance the first trial is unassisted and measures the patient "
    "(T1); the device helps from the second on. The paper uses 10."
)

SPEC = register(
    DeviceSpec(
        kind=Device.EXOSKELETON,
        label="Exoskeleton",
        description="5-DOF upper-limb exoskeleton (seed 1)",
        hard_limit=EXO_DEVICE_LIMIT_NM,
        hard_limit_unit="Nm per joint",
        tasks=(
            TaskSpec(
                Task.PICK_AND_PLACE,
                "Pick and place (shoulder)",
                10,
                "Move an object across the table and back: the shoulder in three phases.",
                TRIALS_HELP,
            ),
            TaskSpec(
                Task.TABLE_TO_MOUTH,
                "Table to mouth (elbow)",
                10,
                "Bring the hand from the table to the mouth and back: the elbow in two phases.",
                TRIALS_HELP,
            ),
        ),
        controllers=(
            ControllerSpec(
                Controller.FASF_AAN, "FASF-AAN (assistance from the fuzzy functional-ability score)"
            ),
            ControllerSpec(
                Controller.RANKED, "Ranked AAN (assistance from the ARAT-adapted level)"
            ),
            ControllerSpec(Controller.PASSIVE, "Passive (the device drives the movement)"),
            ControllerSpec(Controller.NONE, "None (device transparent)"),
        ),
        params=ExoParams,
        result=ExoTrialResult,
        result_noun="trial",
        signals=EXO_SIGNALS,
        model_version=MODEL_VERSION,
        control_period_s=CONTROL_PERIOD_S,
        physics_step_s=0.001,
        make_plant=make_plant,
        make_task=make_task,
        safety_limits=safety_limits,
        time_bound_s=time_bound_s,
        cohort=lambda: [*seed1(), *case_patients(), healthy()],
        view=view,
        view_words="the arm, the assistance the device gives and the patient's own torque, the "
        "task's phase, functional ability per trial",
        live_reading=live_reading,
        report=ReportProfile(
            headline="fa",
            trend_per_trial=0.02,
            clear_change=0.1,  # on the 0-4 scale
            assistance=("assistance_nm", "tau_aan_nm"),  # the help given first, then the set
            share_of_max="assistance_pct",
            share_of_time="assisted_time_pct",
            share_while_on="torque_pct",
            level="ranked_level",
            limit_param="tau0",
            trial_plot="trial_over_time",
            signals=("t", "q", "tau_ref", "tau_applied", "tau_patient"),
        ),
    )
)
