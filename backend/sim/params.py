"""Each device's session parameters, declared once: default, unit, bounds, words, group, level.

:class:`ExoParams` (pick-and-place, table-to-mouth) and :class:`CircleParams` (circle tracking)
are what a session stores in its ``params``; ``ParamSet.parse`` is the check of a request, and
``GET /protocols`` shows ``describe()``. The defaults are the papers' values, taken from the
controller library's own parameter classes where it has them (not copied).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from backend.controller.automaton import (
    DEFAULT_RANGE_OF_MOTION,
    ONSET_POLICIES,
    TASKS,
    AutomatonParams,
    TaskAutomaton,
)
from backend.controller.fasf import FASFParams
from backend.controller.fasf_aan import FasfAanParams
from backend.controller.motion_trend import MotionTrendParams
from backend.sim.patient import EE_MODES
from backend.sim.tasks import QOM_TIME_BASES, exo_task
from backend.vocabulary.declare import ParamInfo, ParamSet, Preset, param

#: the exoskeleton's motors (N·m) and the end effector's (N): the most a command may be
EXO_DEVICE_LIMIT_NM = 10.0
EE_DEVICE_LIMIT_N = 40.0
#: the longest a phase limit, a time limit or a lap limit may be (10 min)
MAX_PHASE_S = 600.0
#: trials (or laps) a session may have
TRIALS_RANGE = (1, 100)

_FASF = FASFParams()
_MT = MotionTrendParams()


@dataclass(frozen=True)
class ExoParams(ParamSet):
    """The exoskeleton protocol of seed 1 (FASF-AAN, ranked, passive or no assistance)."""

    tau0: float = param(
        3.5,
        "Maximum assistance",
        "The most the device gives, to a patient who could not do the task at all; it gives "
        "less as the patient improves. It can be lowered or raised between trials.",
        group="assistance",
        unit="N·m",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=EXO_DEVICE_LIMIT_NM,
        between_trials=True,
        source="seed 1 eq. 7 (tau_AAN = tau0 (1 - k FA / N)); the paper uses 3.5 N·m",
    )
    k: float = param(
        1.0,
        "Resistance when doing well",
        "1: the device only helps. 2: a patient doing better than half the functional-ability "
        "scale (over 2 of 4) is resisted instead, the more the better they do.",
        group="assistance",
        source="seed 1 eq. 7",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=2.0,
    )
    onset: str = param(
        "auto",
        "When assistance starts",
        "When the device starts helping in each phase: only once the phase's time limit has "
        "passed, from the start of the phase, or by the last trial's level (from the start at "
        "level 2 or more, else after the time limit).",
        group="assistance",
        source="seed 1 section V.B",
        choices=ONSET_POLICIES,
        choice_words=(
            ("after_timeout", "After the phase's time limit (the patient tries first)"),
            ("immediate", "From the start of each phase"),
            ("auto", "By the last trial's level: from the start at level 2 or more"),
        ),
    )
    t_healthy: float = param(
        _FASF.t_healthy,
        "Healthy time",
        "Completion time that scores full marks (ARAT normal time, 5 s).",
        group="scoring",
        unit="s",
        minimum=0.0,
        maximum=MAX_PHASE_S / 2,
    )
    t_limit: float = param(
        _FASF.t_limit,
        "Time limit",
        "Completion time that scores 0; an unfinished trial is scored here (ARAT: 120 s).",
        group="scoring",
        unit="s",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=MAX_PHASE_S,
    )
    q_healthy: float = param(
        _FASF.q_healthy,
        "Healthy movement error q_healthy",
        "Movement-quality error (q_rms) that scores full marks (0.1).",
        group="scoring",
        minimum=0.0,
        maximum=5.0,
        level="advanced",
    )
    q_limit: float = param(
        _FASF.q_limit,
        "Movement error limit q_limit",
        "Movement-quality error that scores 0 (1.0).",
        group="scoring",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=10.0,
        level="advanced",
    )
    n_levels: int = param(
        _FASF.n_levels,
        "Levels N",
        "Number of functional levels; functional ability runs from 0 to N (ARAT: 4).",
        group="scoring",
        minimum=1.0,
        maximum=10.0,
        level="advanced",
    )
    range_of_motion: float | None = param(
        None,
        "Range of motion",
        "The patient's full range for this task; empty = the task's default.",
        group="protocol",
        unit="rad",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=math.pi,
        nullable=True,
        level="advanced",
    )
    beta: tuple[float, ...] | None = param(
        None,
        "Phase time limits",
        "Seconds per phase before assistance engages; empty: the task's own.",
        group="protocol",
        source="seed 1 Table 5",
        kind="numbers",
        unit="s",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=MAX_PHASE_S,
        nullable=True,
        level="advanced",
    )
    hard_limit_factor: float = param(
        2.0,
        "Hard limit factor",
        "An unfinished phase fails after this many times its time limit (2).",
        group="protocol",
        unit="x limit",
        minimum=1.0,
        exclusive_minimum=True,
        maximum=10.0,
        level="advanced",
    )
    friction_feedforward: bool = param(
        True,
        "Friction compensation",
        "Add the device's own friction torque while assisting.",
        group="assistance",
        source="seed 1 eq. 1",
        level="advanced",
    )
    fa_weight: float = param(
        1.0,
        "Weight of the last trial",
        "How much the last trial counts in the ability the next trial's help is set from. 1: "
        "the last trial alone (the published method). Less than 1: a running average over the "
        "trials so far, which steadies help that would swing between trials.",
        group="assistance",
        source="an extension of this project, not in seed 1: eq. 7 fed with an exponentially "
        "weighted FA, w FA_last + (1 - w) FA_mean",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.0,
        level="advanced",
        extension=True,
    )
    rest_s: float = param(
        3.0,
        "Rest between trials",
        "Seconds in the rest state between trials.",
        group="protocol",
        unit="s",
        minimum=0.0,
        maximum=300.0,
    )
    passive_kp: float = param(
        40.0,
        "Passive stiffness",
        "Gain of the 'passive' controller that drives the reference.",
        group="simulation",
        unit="N·m/rad",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=500.0,
        level="advanced",
    )
    passive_kd: float = param(
        4.0,
        "Passive damping",
        "Damping of the 'passive' controller.",
        group="simulation",
        unit="N·m·s/rad",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=50.0,
        level="advanced",
    )
    actuator_gain: float = param(
        1.0,
        "Actuator gain",
        "Scale of the simulated actuator (1 = nominal).",
        group="simulation",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=2.0,
        level="advanced",
    )
    qom_time_base: str = param(
        "absolute",
        "Movement-quality time base",
        "absolute: compare with the healthy reference at the same time; normalised: at the "
        "same fraction of the movement.",
        group="scoring",
        choices=QOM_TIME_BASES,
        level="advanced",
    )
    torque_noise_nm: float = param(
        0.02,
        "Torque sensor noise",
        "Standard deviation of the simulated torque sensor's noise.",
        group="simulation",
        unit="N·m",
        minimum=0.0,
        maximum=1.0,
        level="advanced",
    )
    angle_noise_rad: float = param(
        0.0005,
        "Angle sensor noise",
        "Standard deviation of the simulated angle sensor's noise.",
        group="simulation",
        unit="rad",
        minimum=0.0,
        maximum=0.05,
        level="advanced",
    )

    @classmethod
    def for_task(cls, task: str, infos: dict[str, ParamInfo]) -> dict[str, ParamInfo]:
        phases = TASKS.get(task)
        if phases is None:
            return infos
        betas = "/".join(f"{p.beta:g}" for p in phases)
        lam = DEFAULT_RANGE_OF_MOTION[task]
        out = dict(infos)
        out["beta"] = _replace(
            infos["beta"],
            length=len(phases),
            help=f"Seconds per phase before assistance engages ({len(phases)} phases; empty: "
            f"the task's own, {betas} s).",
        )
        out["range_of_motion"] = _replace(
            infos["range_of_motion"],
            help=f"The patient's full range for this task; empty = the task's default "
            f"({math.degrees(lam):.0f}°).",
        )
        return out

    @classmethod
    def presets(cls, task: str) -> tuple[Preset, ...]:
        """Seed 1's settings by severity: the same maximum (3.5 N·m, which the FA mapping of
        eq. 7 scales down as the patient does better); what differs is when assistance starts
        (sections V.B.2-5: severe patients only after a phase's time limit, mild ones from its
        start)."""
        phases = TASKS.get(task)
        if phases is None:
            return ()
        limits = "/".join(f"{p.beta:g}" for p in phases)
        full = (("tau0", 3.5), ("k", 1.0))
        src = "seed 1 sections V.B.2-V.B.5 and Table 8"
        return (
            Preset(
                "severe",
                "Severe",
                "Maximum assistance 3.5 N·m, given only once a phase's time limit "
                f"({limits} s) has passed without the movement: the patient tries first.",
                (*full, ("onset", "after_timeout")),
                src,
            ),
            Preset(
                "moderate",
                "Moderate",
                "Maximum assistance 3.5 N·m; from the start of each phase once the last trial "
                "reached functional level 2, else after the phase's time limit.",
                (*full, ("onset", "auto")),
                src,
            ),
            Preset(
                "mild",
                "Mild",
                "Maximum assistance 3.5 N·m, scaled down by the patient's functional ability, "
                "from the start of each phase (the paper's mild patients got 5-25 % of it).",
                (*full, ("onset", "immediate")),
                src,
            ),
        )

    @property
    def fasf(self) -> FASFParams:
        return FASFParams(self.t_healthy, self.t_limit, self.q_healthy, self.q_limit, self.n_levels)

    def automaton(
        self,
        trials: int,
        *,
        onset: str | None = None,
        evaluation: bool = True,
        range_of_motion: float | None = None,
    ) -> AutomatonParams:
        return AutomatonParams(
            range_of_motion=self.range_of_motion if range_of_motion is None else range_of_motion,
            beta=self.beta,
            hard_limit_factor=self.hard_limit_factor,
            onset=onset or self.onset,  # type: ignore[arg-type]
            ntrials=trials,
            evaluation_trial=evaluation,
            rest_s=self.rest_s,
        )

    def check_relations(self, task: str, trials: int) -> None:
        exo_task(task, self.range_of_motion)
        FasfAanParams(tau0=self.tau0, k=self.k, fasf=self.fasf, automaton=self.automaton(trials))
        TaskAutomaton(task, AutomatonParams(beta=self.beta))


@dataclass(frozen=True)
class CircleParams(ParamSet):
    """The end effector's circle tracking of seed 2 (motion-trend force field, passive, none)."""

    k_an_min: float = param(
        _MT.k_an_min,
        "Normal stiffness, lowest",
        "Stiffness pulling the hand back to the circle when the patient does well (50 N/m).",
        group="assistance",
        source="seed 2 eq. 26",
        unit="N/m",
        minimum=0.0,
        maximum=2000.0,
    )
    k_an_max: float = param(
        _MT.k_an_max,
        "Normal stiffness, highest",
        "Stiffness when the patient strays (400 N/m).",
        group="assistance",
        unit="N/m",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=2000.0,
    )
    r_s: float = param(
        _MT.r_s,
        "Free band",
        "Distance from the circle within which no normal force acts, in metres (the paper's: "
        "0.015 m, 15 mm).",
        group="assistance",
        unit="m",
        minimum=0.0,
        maximum=0.1,
    )
    r_m: float = param(
        _MT.r_m,
        "Linear band",
        "Distance up to which the normal force grows linearly, in metres (the paper's: 0.040 m, "
        "40 mm).",
        group="assistance",
        unit="m",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=0.2,
    )
    a: float = param(
        _MT.a,
        "Stiffness growth a",
        "How fast stiffness grows beyond the linear band (50 1/m).",
        group="assistance",
        source="seed 2 eq. 12",
        unit="1/m",
        minimum=0.0,
        maximum=500.0,
        level="advanced",
    )
    k_d: float = param(
        _MT.k_d,
        "Normal damping",
        "Damping of the normal field (15 N·s/m).",
        group="assistance",
        source="seed 2 eq. 13",
        unit="N·s/m",
        minimum=0.0,
        maximum=200.0,
        level="advanced",
    )
    f_at_max: float = param(
        _MT.f_at_max,
        "Tangential assistance, most",
        "Largest force pushing the hand along the circle (5 N).",
        group="assistance",
        source="seed 2 eq. 14",
        unit="N",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=EE_DEVICE_LIMIT_N,
    )
    f_ha_max: float = param(
        _MT.f_ha_max,
        "Interaction force of full trend",
        "Normal hand force taken as a full trend (10 N).",
        group="assistance",
        source="seed 2 eqs. 23 and 27",
        unit="N",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=100.0,
        level="advanced",
    )
    f_htd_max: float = param(
        _MT.f_htd_max,
        "Tangential force-rate limit",
        "Largest change of the tangential force per 8 ms period (0.2 N).",
        group="assistance",
        unit="N",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=5.0,
        level="advanced",
    )
    period: float = param(
        _MT.period,
        "Control period",
        "The force field's control period (8 ms).",
        group="simulation",
        source="seed 2: Delta T = 8 ms",
        unit="s",
        minimum=0.001,
        maximum=0.05,
        level="advanced",
    )
    w_min: float = param(
        _MT.w_min,
        "Filter weight, lowest",
        "Weight of the oldest sample in the moving weighted mean (0.4).",
        group="assistance",
        minimum=0.0,
        maximum=1.0,
        level="advanced",
    )
    w_max: float = param(
        _MT.w_max,
        "Filter weight, highest",
        "Weight of the newest sample (1.0).",
        group="assistance",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.0,
        level="advanced",
    )
    window_m: int = param(
        _MT.window_m,
        "Performance window m",
        "Samples (8 ms each) over which performance is judged (375 = 3 s).",
        group="assistance",
        unit="samples",
        minimum=1.0,
        maximum=3750.0,
        level="advanced",
    )
    window_n: int = param(
        _MT.window_n,
        "Trend window n",
        "Samples over which the motion trend is judged (50 = 0.4 s).",
        group="assistance",
        unit="samples",
        minimum=1.0,
        maximum=1250.0,
        level="advanced",
    )
    rate_filter_s: float = param(
        _MT.rate_filter_s,
        "Rate filter time constant",
        "Low-pass time constant on the finite differences of distance and force (16 ms).",
        group="simulation",
        unit="s",
        minimum=0.0,
        maximum=1.0,
        level="advanced",
    )
    force_limit_n: float = param(
        EE_DEVICE_LIMIT_N,
        "Force limit",
        f"The most force the device may apply (device limit {EE_DEVICE_LIMIT_N:g} N).",
        group="protocol",
        unit="N",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=EE_DEVICE_LIMIT_N,
    )
    lap_modes: tuple[str, ...] | None = param(
        None,
        "Patient behaviour per lap",
        "The virtual subject's behaviour in each lap (active, poor, slacking); empty = the "
        "paper's order.",
        group="simulation",
        kind="choices",
        choices=EE_MODES,
        nullable=True,
    )
    lap_time_limit_s: float = param(
        60.0,
        "Lap time limit",
        "Seconds after which a lap ends unfinished.",
        group="protocol",
        unit="s",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=MAX_PHASE_S,
    )
    passive_stiffness_n_per_m: float = param(
        300.0,
        "Passive stiffness",
        "Stiffness of the 'passive' controller that drives the hand round the circle.",
        group="simulation",
        unit="N/m",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=2000.0,
        level="advanced",
    )
    passive_speed_mps: float = param(
        0.1,
        "Passive speed",
        "Speed at which the 'passive' controller drives the hand along the circle.",
        group="simulation",
        unit="m/s",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=0.5,
        level="advanced",
    )
    force_noise_n: float = param(
        0.1,
        "Force sensor noise",
        "Standard deviation of the simulated force sensor's noise.",
        group="simulation",
        unit="N",
        minimum=0.0,
        maximum=5.0,
        level="advanced",
    )

    @property
    def motion_trend(self) -> MotionTrendParams:
        return MotionTrendParams(
            **{f.name: getattr(self, f.name) for f in fields(MotionTrendParams)}
        )

    def check_relations(self, task: str, trials: int) -> None:
        self.motion_trend  # noqa: B018 (its own checks: k_an_min <= k_an_max, r_s < r_m, ...)
        if self.lap_modes is not None and len(self.lap_modes) > trials:
            # a shorter list repeats (documented); a longer one would be cut without a word
            raise ValueError(
                f"lap_modes gives {len(self.lap_modes)} laps but the session has {trials}: give "
                f"at most {trials} (a shorter list repeats)"
            )


def _replace(info: ParamInfo, **changes: object) -> ParamInfo:
    from dataclasses import replace

    return replace(info, **changes)  # type: ignore[arg-type]
