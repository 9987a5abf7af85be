"""What a therapist may set for each task: the fields of the new-session form.

Each field names a key of the session's ``params`` (the controller parameter objects), its
default (the papers' values, from the runner's defaults: the one source), its unit, its allowed
range exactly as the API enforces it (``check_protocol`` refuses what lies outside; a test
walks every bound), and a sentence in plain words. Relations between fields (t_healthy below
t_limit, r_s below r_m) are checked by the API when the form is submitted.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

from backend.controller.automaton import DEFAULT_RANGE_OF_MOTION, ONSET_POLICIES
from backend.controller.automaton import TASKS as PHASES_OF_TASK
from backend.services.sessions import DEVICE_OF_TASK
from backend.sim.cohort import healthy, seed1, seed2
from backend.sim.patient import EE_MODES
from backend.sim.runner import (
    EE_CONTROLLERS,
    EE_DEVICE_LIMIT_N,
    EE_PARAM_DEFAULTS,
    EXO_CONTROLLERS,
    EXO_DEVICE_LIMIT_NM,
    EXO_PARAM_DEFAULTS,
    TRIALS_RANGE,
    default_trials,
)
from backend.sim.tasks import QOM_TIME_BASES

Kind = Literal["number", "integer", "boolean", "choice", "numbers", "choices"]
Group = Literal["assistance", "scoring", "protocol", "simulation"]


@dataclass(frozen=True)
class Field:
    name: str
    label: str
    kind: Kind
    group: Group
    help: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    choices: tuple[str, ...] = ()
    nullable: bool = False  # None means "the task's default" (said in help)
    length: int | None = None  # for kind "numbers": how many values


def _scoring_fields(what: str, healthy_note: str, limit_note: str) -> list[Field]:
    """The FA thresholds of seed 1 eqs. 3-5 (a lap of the circle is scored like a trial)."""
    return [
        Field(
            "t_healthy",
            "Healthy time t_healthy",
            "number",
            "scoring",
            f"{what} that scores full marks {healthy_note}".rstrip() + ".",
            "s",
            0.0,
        ),
        Field(
            "t_limit",
            "Time limit t_limit",
            "number",
            "scoring",
            f"{what} that scores 0; an unfinished one is scored here {limit_note}".rstrip() + ".",
            "s",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "q_healthy",
            "Healthy movement error q_healthy",
            "number",
            "scoring",
            "Movement-quality error (q_rms) that scores full marks (0.1).",
            "",
            0.0,
        ),
        Field(
            "q_limit",
            "Movement error limit q_limit",
            "number",
            "scoring",
            "Movement-quality error that scores 0 (1.0).",
            "",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "n_levels",
            "Levels N",
            "integer",
            "scoring",
            "Number of functional levels; functional ability runs from 0 to N (ARAT: 4).",
            "",
            1.0,
        ),
    ]


def _exo_fields(task: str) -> list[Field]:
    phases = PHASES_OF_TASK[task]
    betas = "/".join(f"{p.beta:g}" for p in phases)
    lam = DEFAULT_RANGE_OF_MOTION[task]
    return [
        Field(
            "tau0",
            "Maximum assistance tau0",
            "number",
            "assistance",
            "Torque given at functional ability 0 (seed 1 eq. 7); less is given as the "
            "patient improves. The paper uses 3.5 Nm.",
            "N·m",
            0.0,
            EXO_DEVICE_LIMIT_NM,
            exclusive_minimum=True,
        ),
        Field(
            "k",
            "Resistance factor k",
            "number",
            "assistance",
            "1 = assistance only; 2 lets the torque turn into resistance for a patient above "
            "half the scale (eq. 7).",
            "",
            0.0,
            None,
            exclusive_minimum=True,
        ),
        Field(
            "onset",
            "Onset of assistance",
            "choice",
            "assistance",
            "after_timeout: help only once the phase's time limit beta has passed; "
            "immediate: from the start of the phase; auto: immediate when the last trial's "
            "level was 2 or more, otherwise after the time limit.",
            choices=ONSET_POLICIES,
        ),
        Field(
            "friction_feedforward",
            "Friction compensation",
            "boolean",
            "assistance",
            "Add the device's own friction torque (eq. 1) while assisting.",
        ),
        *_scoring_fields("Completion time", "(ARAT normal time, 5 s)", "(ARAT: 120 s)"),
        Field(
            "range_of_motion",
            "Range of motion lambda",
            "number",
            "protocol",
            f"The patient's full range for this task; empty = the task's default "
            f"({math.degrees(lam):.0f}° = {lam:.3f} rad).",
            "rad",
            0.0,
            math.pi,
            exclusive_minimum=True,
            nullable=True,
        ),
        Field(
            "beta",
            "Phase time limits beta",
            "numbers",
            "protocol",
            f"Seconds per phase before assistance engages ({len(phases)} phases; empty = "
            f"Table 5: {betas} s).",
            "s",
            0.0,
            None,
            exclusive_minimum=True,
            nullable=True,
            length=len(phases),
        ),
        Field(
            "hard_limit_factor",
            "Hard limit factor",
            "number",
            "protocol",
            "An unfinished phase fails after this many times beta (2).",
            "x beta",
            1.0,
            exclusive_minimum=True,
        ),
        Field(
            "rest_s",
            "Rest between trials",
            "number",
            "protocol",
            "Seconds in the rest state between trials.",
            "s",
            0.0,
        ),
        Field(
            "qom_time_base",
            "Movement-quality time base",
            "choice",
            "scoring",
            "absolute: compare with the healthy reference at the same time; normalised: at "
            "the same fraction of the movement.",
            choices=QOM_TIME_BASES,
        ),
        Field(
            "passive_kp",
            "Passive stiffness",
            "number",
            "simulation",
            "Gain of the 'passive' controller that drives the reference.",
            "N·m/rad",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "passive_kd",
            "Passive damping",
            "number",
            "simulation",
            "Damping of the 'passive' controller.",
            "N·m·s/rad",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "actuator_gain",
            "Actuator gain",
            "number",
            "simulation",
            "Scale of the simulated actuator (1 = nominal).",
            "",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "torque_noise_nm",
            "Torque sensor noise",
            "number",
            "simulation",
            "Standard deviation of the simulated torque sensor's noise.",
            "N·m",
            0.0,
        ),
        Field(
            "angle_noise_rad",
            "Angle sensor noise",
            "number",
            "simulation",
            "Standard deviation of the simulated angle sensor's noise.",
            "rad",
            0.0,
        ),
    ]


def _ee_fields() -> list[Field]:
    return [
        Field(
            "k_an_min",
            "Normal stiffness, lowest",
            "number",
            "assistance",
            "Stiffness pulling the hand back to the circle when the patient does well "
            "(seed 2 eq. 26: 50 N/m).",
            "N/m",
            0.0,
        ),
        Field(
            "k_an_max",
            "Normal stiffness, highest",
            "number",
            "assistance",
            "Stiffness when the patient strays (400 N/m).",
            "N/m",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "r_s",
            "Free band r_s",
            "number",
            "assistance",
            "Distance from the circle within which no normal force acts (15 mm).",
            "m",
            0.0,
        ),
        Field(
            "r_m",
            "Linear band r_m",
            "number",
            "assistance",
            "Distance up to which the normal force grows linearly (40 mm).",
            "m",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "a",
            "Stiffness growth a",
            "number",
            "assistance",
            "How fast stiffness grows beyond r_m (eq. 12: 50 1/m).",
            "1/m",
            0.0,
        ),
        Field(
            "k_d",
            "Normal damping K_D",
            "number",
            "assistance",
            "Damping of the normal field (eq. 13: 15 N·s/m).",
            "N·s/m",
            0.0,
        ),
        Field(
            "f_at_max",
            "Tangential assistance, most",
            "number",
            "assistance",
            "Largest force pushing the hand along the circle (eq. 14: 5 N).",
            "N",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "f_ha_max",
            "Interaction force of full trend",
            "number",
            "assistance",
            "Normal hand force taken as a full trend (eqs. 23, 27: 10 N).",
            "N",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "f_htd_max",
            "Tangential force-rate limit",
            "number",
            "assistance",
            "Largest change of the tangential force per 8 ms period (0.2 N).",
            "N",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "w_min",
            "Filter weight, lowest",
            "number",
            "assistance",
            "Weight of the oldest sample in the moving weighted mean (0.4).",
            "",
            0.0,
        ),
        Field(
            "w_max",
            "Filter weight, highest",
            "number",
            "assistance",
            "Weight of the newest sample (1.0).",
            "",
            0.0,
            exclusive_minimum=True,
        ),
        Field(
            "window_m",
            "Performance window m",
            "integer",
            "assistance",
            "Samples (8 ms each) over which performance is judged (375 = 3 s).",
            "samples",
            1.0,
        ),
        Field(
            "window_n",
            "Trend window n",
            "integer",
            "assistance",
            "Samples over which the motion trend is judged (50 = 0.4 s).",
            "samples",
            1.0,
        ),
        Field(
            "force_limit_n",
            "Force limit",
            "number",
            "protocol",
            f"The most force the device may apply (device limit {EE_DEVICE_LIMIT_N:g} N).",
            "N",
            0.0,
            EE_DEVICE_LIMIT_N,
            exclusive_minimum=True,
        ),
        Field(
            "lap_modes",
            "Patient behaviour per lap",
            "choices",
            "simulation",
            "The virtual subject's behaviour in each lap (active, poor, slacking); empty = "
            "the paper's order.",
            choices=EE_MODES,
            nullable=True,
        ),
        Field(
            "lap_time_limit_s",
            "Lap time limit",
            "number",
            "protocol",
            "Seconds after which a lap ends unfinished.",
            "s",
            0.0,
            exclusive_minimum=True,
        ),
        *_scoring_fields("Lap time", "", ""),
    ]


TASK_LABEL = {
    "pick_and_place": "Pick and place (shoulder)",
    "table_to_mouth": "Table to mouth (elbow)",
    "circle_tracking": "Circle tracking (end effector)",
}
CONTROLLER_LABEL = {
    "fasf_aan": "FASF-AAN (assistance from the fuzzy functional-ability score)",
    "ranked": "Ranked AAN (assistance from the ARAT-adapted level)",
    "motion_trend": "Motion-trend force field",
    "passive": "Passive (the device drives the movement)",
    "none": "None (device transparent)",
}


@functools.cache
def protocol_options() -> list[dict[str, Any]]:
    """Per task: device, controllers, trials, the parameter fields and the virtual patients
    (built once: it is fixed for a release; callers must not change it)."""
    out = []
    for task, label in TASK_LABEL.items():
        ee = task == "circle_tracking"
        defaults = EE_PARAM_DEFAULTS if ee else EXO_PARAM_DEFAULTS
        fields = _ee_fields() if ee else _exo_fields(task)
        cohort = seed2() if ee else [*seed1(), healthy()]
        out.append(
            {
                "task": task,
                "label": label,
                "device": DEVICE_OF_TASK[task],
                "controllers": [
                    {"name": c, "label": CONTROLLER_LABEL[c]}
                    for c in (EE_CONTROLLERS if ee else EXO_CONTROLLERS)
                ],
                "trials_default": default_trials(task),
                "trials_min": TRIALS_RANGE[0],
                "trials_max": TRIALS_RANGE[1],
                "fields": [{**asdict(f), "default": _jsonable(defaults[f.name])} for f in fields],
                "profiles": [
                    {
                        "id": p.id,
                        "description": p.description,
                        "clinical_rating": p.clinical_rating,
                        "age": p.age,
                        "sex": p.sex,
                        "weight_kg": p.weight_kg,
                        "height_m": p.height_m,
                    }
                    for p in cohort
                ],
            }
        )
    return out


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v
