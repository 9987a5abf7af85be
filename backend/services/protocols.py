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
    ProtocolError,
    default_trials,
)
from backend.sim.tasks import QOM_TIME_BASES

#: the longest a phase limit, a time limit or a lap limit may be (10 min)
MAX_PHASE_S = 600.0


@dataclass(frozen=True)
class SessionLimits:
    """What one session may cost at most, whatever its settings: refused at creation when the
    configuration could exceed either (the loop's own time bound, ``session_time_bound_s``)."""

    max_simulated_s: float = 4 * 3600.0
    max_stored_bytes: int = 1024**3  # the signals as recorded, before compression


SESSION_LIMITS = SessionLimits()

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
            maximum=MAX_PHASE_S / 2,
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
            maximum=MAX_PHASE_S,
        ),
        Field(
            "q_healthy",
            "Healthy movement error q_healthy",
            "number",
            "scoring",
            "Movement-quality error (q_rms) that scores full marks (0.1).",
            "",
            0.0,
            maximum=5.0,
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
            maximum=10.0,
        ),
        Field(
            "n_levels",
            "Levels N",
            "integer",
            "scoring",
            "Number of functional levels; functional ability runs from 0 to N (ARAT: 4).",
            "",
            1.0,
            maximum=10.0,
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
            2.0,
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
            MAX_PHASE_S,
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
            maximum=10.0,
        ),
        Field(
            "rest_s",
            "Rest between trials",
            "number",
            "protocol",
            "Seconds in the rest state between trials.",
            "s",
            0.0,
            maximum=300.0,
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
            maximum=500.0,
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
            maximum=50.0,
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
            maximum=2.0,
        ),
        Field(
            "torque_noise_nm",
            "Torque sensor noise",
            "number",
            "simulation",
            "Standard deviation of the simulated torque sensor's noise.",
            "N·m",
            0.0,
            maximum=1.0,
        ),
        Field(
            "angle_noise_rad",
            "Angle sensor noise",
            "number",
            "simulation",
            "Standard deviation of the simulated angle sensor's noise.",
            "rad",
            0.0,
            maximum=0.05,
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
            maximum=2000.0,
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
            maximum=2000.0,
        ),
        Field(
            "r_s",
            "Free band r_s",
            "number",
            "assistance",
            "Distance from the circle within which no normal force acts (15 mm).",
            "m",
            0.0,
            maximum=0.1,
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
            maximum=0.2,
        ),
        Field(
            "a",
            "Stiffness growth a",
            "number",
            "assistance",
            "How fast stiffness grows beyond r_m (eq. 12: 50 1/m).",
            "1/m",
            0.0,
            maximum=500.0,
        ),
        Field(
            "k_d",
            "Normal damping K_D",
            "number",
            "assistance",
            "Damping of the normal field (eq. 13: 15 N·s/m).",
            "N·s/m",
            0.0,
            maximum=200.0,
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
            maximum=EE_DEVICE_LIMIT_N,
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
            maximum=100.0,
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
            maximum=5.0,
        ),
        Field(
            "w_min",
            "Filter weight, lowest",
            "number",
            "assistance",
            "Weight of the oldest sample in the moving weighted mean (0.4).",
            "",
            0.0,
            maximum=1.0,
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
            maximum=1.0,
        ),
        Field(
            "window_m",
            "Performance window m",
            "integer",
            "assistance",
            "Samples (8 ms each) over which performance is judged (375 = 3 s).",
            "samples",
            1.0,
            maximum=3750.0,
        ),
        Field(
            "window_n",
            "Trend window n",
            "integer",
            "assistance",
            "Samples over which the motion trend is judged (50 = 0.4 s).",
            "samples",
            1.0,
            maximum=1250.0,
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
            maximum=MAX_PHASE_S,
        ),
        Field(
            "period",
            "Control period",
            "number",
            "simulation",
            "The force field's control period Delta T (seed 2: 8 ms).",
            "s",
            0.001,
            0.05,
        ),
        Field(
            "rate_filter_s",
            "Rate filter time constant",
            "number",
            "simulation",
            "Low-pass time constant on the finite differences of distance and force (16 ms).",
            "s",
            0.0,
            1.0,
        ),
        Field(
            "passive_stiffness_n_per_m",
            "Passive stiffness",
            "number",
            "simulation",
            "Stiffness of the 'passive' controller that drives the hand round the circle.",
            "N/m",
            0.0,
            2000.0,
            exclusive_minimum=True,
        ),
        Field(
            "passive_speed_mps",
            "Passive speed",
            "number",
            "simulation",
            "Speed at which the 'passive' controller drives the hand along the circle.",
            "m/s",
            0.0,
            0.5,
            exclusive_minimum=True,
        ),
        Field(
            "force_noise_n",
            "Force sensor noise",
            "number",
            "simulation",
            "Standard deviation of the simulated force sensor's noise.",
            "N",
            0.0,
            5.0,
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
        fields = list(fields_of(task).values())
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
                "max_simulated_s": SESSION_LIMITS.max_simulated_s,
                "max_stored_bytes": SESSION_LIMITS.max_stored_bytes,
            }
        )
    return out


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


@functools.cache
def fields_of(task: str) -> dict[str, Field]:
    """The settable fields of ``task`` by name (every key of its ``params``)."""
    fs = _ee_fields() if task == "circle_tracking" else _exo_fields(task)
    return {f.name: f for f in fs}


def _excerpt(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check_number(f: Field, v: Any, what: str) -> None:
    """``v`` is a finite number within ``f``'s bounds (an integer for integer fields)."""
    integer = f.kind == "integer"
    ok_type = _is_number(v) and (not integer or float(v).is_integer())
    if not ok_type or not math.isfinite(float(v)):
        kind = "an integer" if integer else "a finite number"
        raise ProtocolError(f"{what} must be {kind}, got {_excerpt(v)}")
    x = float(v)
    lo, hi = f.minimum, f.maximum
    below = lo is not None and (x <= lo if f.exclusive_minimum else x < lo)
    above = hi is not None and (x >= hi if f.exclusive_maximum else x > hi)
    if below or above:
        lo_s = f"{lo:g}" + (" (exclusive)" if f.exclusive_minimum else "")
        hi_s = f"{hi:g}" + (" (exclusive)" if f.exclusive_maximum else "")
        unit = f" {f.unit}" if f.unit else ""
        raise ProtocolError(f"{what} must lie from {lo_s} to {hi_s}{unit}, got {_excerpt(v)}")


def check_fields(task: str, params: dict[str, Any]) -> None:
    """Every given parameter has its field's type and lies within its bounds (never clamped)."""
    known = fields_of(task)
    for name, v in params.items():
        f = known.get(name)
        if f is None:
            continue  # unknown keys: check_protocol names the known ones
        if v is None and f.nullable:
            continue
        if f.kind in ("number", "integer"):
            _check_number(f, v, name)
        elif f.kind == "numbers":
            if not isinstance(v, list | tuple) or len(v) != f.length:
                raise ProtocolError(f"{name} must be a list of {f.length} numbers")
            for k, x in enumerate(v):
                _check_number(f, x, f"{name}[{k}]")
        elif f.kind == "boolean":
            if not isinstance(v, bool):
                raise ProtocolError(f"{name} must be true or false, got {_excerpt(v)}")
        elif f.kind == "choice":
            if v not in f.choices:
                raise ProtocolError(f"{name} must be one of {', '.join(f.choices)}")
        elif f.kind == "choices" and (
            not isinstance(v, list | tuple)
            or not v
            or len(v) > TRIALS_RANGE[1]
            or any(m not in f.choices for m in v)
        ):
            raise ProtocolError(
                f"{name} must be a list of 1 to {TRIALS_RANGE[1]} of {', '.join(f.choices)}"
            )


def validate_protocol(
    task: str, controller: str, trials: int | None, params: dict[str, Any]
) -> tuple[int, dict[str, Any]]:
    """A session's protocol as the API accepts it: each field within its bounds, the
    controller's own checks (``check_protocol``), and the session's worst-case simulated time
    and stored size within ``SESSION_LIMITS``. Raises ProtocolError naming the setting."""
    from backend.sim.runner import check_protocol, session_bytes_bound, session_time_bound_s

    if task in TASK_LABEL:
        check_fields(task, params)
    n, p = check_protocol(task, controller, trials, params)
    seconds = session_time_bound_s(task, n, p)
    if seconds > SESSION_LIMITS.max_simulated_s:
        raise ProtocolError(
            f"this session could run for up to {seconds / 3600:.1f} h of simulated time; a "
            f"session may last at most {SESSION_LIMITS.max_simulated_s / 3600:g} h: fewer "
            "trials, shorter phase or lap limits, or a shorter rest"
        )
    size = session_bytes_bound(task, n, p)
    if size > SESSION_LIMITS.max_stored_bytes:
        raise ProtocolError(
            f"this session could store up to {size / 1024**3:.1f} GiB of signals; at most "
            f"{SESSION_LIMITS.max_stored_bytes / 1024**3:g} GiB: fewer trials or a longer "
            "control period"
        )
    return n, p
