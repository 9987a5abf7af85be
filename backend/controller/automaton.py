"""Hybrid finite-state automaton of the trial protocol (seed 1, Fig. 5, Tables 5-6).

States (Table 6): Q0 rest; Q1 partial shoulder adduction (pick); Q2 full shoulder abduction
(carry); Q3 full shoulder adduction (return); Q4 elbow flexion (table to mouth); Q5 elbow
extension (mouth to table); Q6 end of therapy.

Pick-and-place runs Q0 -> Q1 -> Q2 -> Q3 -> Q0, table-to-mouth Q0 -> Q4 -> Q5 -> Q0, and after the
last trial Q0 -> Q6. A phase is complete once the joint has moved its range lambda_i from the
angle on entry, in the phase's direction (Table 5: ``q - q_Qi > lambda``; the paper's guard is
signed, so a movement the wrong way does not complete a phase). If the phase is not complete
after beta seconds the intra-state jump (eps2, eps4, eps7, eps11, eps13) engages assistance for
the rest of it; after the hard limit (default 2 beta) an incomplete phase fails, which ends the
trial as not completed.

Event labels follow Table 5: eps0 rest -> first phase of a trial is written eps1 (pick-and-place) or
eps10 (table-to-mouth); eps3 Q1->Q2, eps5 Q2->Q3, eps8 Q3->Q0, eps12 Q4->Q5, eps14 Q5->Q0;
eps9 Q0->Q6. A failed phase is labelled ``fail`` (the paper has no label for it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final, Literal

from backend.controller.errors import (
    ControllerInputError,
    ControllerParameterError,
    require_count,
    require_nonnegative,
)
from backend.controller.fasf import ranked_level

__all__ = [
    "TASKS",
    "AutomatonOutput",
    "AutomatonParams",
    "OnsetPolicy",
    "PhaseResult",
    "PhaseSpec",
    "TaskAutomaton",
    "TaskName",
    "TransitionEvent",
    "TrialResult",
]

TaskName = Literal["pick_and_place", "table_to_mouth"]
OnsetPolicy = Literal["after_timeout", "immediate", "auto"]
ONSET_POLICIES: Final = ("after_timeout", "immediate", "auto")

REST: Final = "Q0"
END: Final = "Q6"


@dataclass(frozen=True, slots=True)
class PhaseSpec:
    """One movement phase of a task (Table 6).

    Attributes
    ----------
    state : str
        The automaton state, ``"Q1"`` ... ``"Q5"``.
    description : str
        The phase in words, for the therapist.
    joint : str
        ``"shoulder"`` or ``"elbow"``.
    direction : int
        +1 or -1: the sign of movement and of assistance (shoulder adduction and elbow flexion are
        positive, seed 1 section V.B.2).
    range_fraction : float
        The phase's range as a fraction of the task's range of motion lambda.
    beta : float
        s. Time limit before assistance engages (Table 5).
    eps_enter, eps_assist : str
        Table 5 labels of the guard that enters this phase and of its intra-state jump.
    """

    state: str
    description: str
    joint: str
    direction: int
    range_fraction: float
    beta: float
    eps_enter: str
    eps_assist: str


TASKS: Final[dict[str, tuple[PhaseSpec, ...]]] = {
    "pick_and_place": (
        PhaseSpec(
            "Q1", "partial shoulder adduction (pick)", "shoulder", +1, 0.5, 30.0, "eps1", "eps2"
        ),
        PhaseSpec(
            "Q2", "full shoulder abduction (carry)", "shoulder", -1, 1.0, 60.0, "eps3", "eps4"
        ),
        PhaseSpec(
            "Q3", "full shoulder adduction (return)", "shoulder", +1, 1.0, 60.0, "eps5", "eps7"
        ),
    ),
    "table_to_mouth": (
        PhaseSpec("Q4", "elbow flexion, table to mouth", "elbow", +1, 1.0, 60.0, "eps10", "eps11"),
        PhaseSpec(
            "Q5", "elbow extension, mouth to table", "elbow", -1, 1.0, 60.0, "eps12", "eps13"
        ),
    ),
}
_EPS_RETURN: Final = {"pick_and_place": "eps8", "table_to_mouth": "eps14"}
_EPS_END: Final = "eps9"

#: rad. Default task range of motion lambda (a per-patient setting).
DEFAULT_RANGE_OF_MOTION: Final = {
    "pick_and_place": math.radians(60.0),
    "table_to_mouth": math.radians(90.0),
}


@dataclass(frozen=True, slots=True)
class AutomatonParams:
    """Settings of the trial protocol (seed 1, section V.B.1 and Table 5).

    Attributes
    ----------
    range_of_motion : float or None
        rad. lambda, the task's full range of motion for this patient (> 0); None takes the task
        default (60 deg pick-and-place, 90 deg table-to-mouth).
    beta : tuple of float or None
        s. Per-phase time limits in phase order; None takes Table 5 (30/60/60 s, 60/60 s).
    hard_limit_factor : float
        An incomplete phase fails after ``hard_limit_factor * beta`` (> 1).
    onset : str
        ``after_timeout`` (assist only after beta), ``immediate`` (from the phase start) or
        ``auto``: immediate when the previous FA's ranked level is >= 2, after_timeout otherwise.
    ntrials : int
        Trials per task, the evaluation trial included (the paper: T1 ... T9).
    evaluation_trial : bool
        True: trial 1 is unassisted (the device is powered down) and only estimates FA.
    rest_s : float
        s. Time spent in Q0 between trials before the next trial starts (>= 0).
    """

    range_of_motion: float | None = None
    beta: tuple[float, ...] | None = None
    hard_limit_factor: float = 2.0
    onset: OnsetPolicy = "auto"
    ntrials: int = 9
    evaluation_trial: bool = True
    rest_s: float = 0.0

    def __post_init__(self) -> None:
        rom = self.range_of_motion
        if rom is not None and not (math.isfinite(rom) and 0.0 < rom <= math.pi):
            raise ControllerParameterError(f"range_of_motion must be in (0, pi] rad, got {rom!r}")
        if self.beta is not None and not all(math.isfinite(b) and b > 0.0 for b in self.beta):
            raise ControllerParameterError(f"every beta must be > 0 s, got {self.beta!r}")
        if not (math.isfinite(self.hard_limit_factor) and self.hard_limit_factor > 1.0):
            raise ControllerParameterError(
                f"hard_limit_factor must be > 1, got {self.hard_limit_factor!r}"
            )
        if self.onset not in ONSET_POLICIES:
            raise ControllerParameterError(
                f"onset must be one of {', '.join(ONSET_POLICIES)}, got {self.onset!r}"
            )
        require_count("ntrials", self.ntrials)
        require_nonnegative("rest_s", self.rest_s, "s")


@dataclass(frozen=True, slots=True)
class TransitionEvent:
    """One automaton transition: time (s), state left, state entered, Table 5 guard label, trial."""

    t: float
    from_state: str
    to_state: str
    eps: str
    trial: int


@dataclass(frozen=True, slots=True)
class PhaseResult:
    """The outcome of one movement phase.

    ``duration`` in s; ``assist_from`` is the time (s, trial clock of the automaton) at which
    assistance engaged in the phase, or None if it never did.
    """

    state: str
    completed: bool
    t_start: float
    duration: float
    assist_from: float | None


@dataclass(frozen=True, slots=True)
class TrialResult:
    """The outcome of one trial: all phases completed or not, and its time ``t`` in s."""

    trial: int
    completed: bool
    t_start: float
    time: float
    evaluation: bool
    phases: tuple[PhaseResult, ...]


class AutomatonOutput:
    """What the automaton says after one update. Read-only (a plain class: one is made a tick).

    Attributes
    ----------
    state : str
        Current state, ``"Q0"`` ... ``"Q6"``.
    phase : PhaseSpec or None
        The current movement phase (None in Q0 and Q6).
    trial : int
        1-based trial index (the trial in progress, or the last one in Q6).
    assist : bool
        True while assistance is engaged.
    direction : int
        +1 / -1 along the phase's movement while assisting, else 0.
    time_in_state : float
        s.
    phase_completed : PhaseResult or None
        Set on the update that ended a phase (completed or failed).
    trial_completed : TrialResult or None
        Set on the update that ended a trial.
    events : tuple of TransitionEvent
        Transitions taken during this update (usually empty).
    """

    __slots__ = (
        "assist",
        "direction",
        "events",
        "phase",
        "phase_completed",
        "state",
        "time_in_state",
        "trial",
        "trial_completed",
    )
    state: Final[str]
    phase: Final[PhaseSpec | None]
    trial: Final[int]
    assist: Final[bool]
    direction: Final[int]
    time_in_state: Final[float]
    phase_completed: Final[PhaseResult | None]
    trial_completed: Final[TrialResult | None]
    events: Final[tuple[TransitionEvent, ...]]

    def __init__(
        self,
        state: str,
        phase: PhaseSpec | None,
        trial: int,
        assist: bool,
        direction: int,
        time_in_state: float,
        phase_completed: PhaseResult | None = None,
        trial_completed: TrialResult | None = None,
        events: tuple[TransitionEvent, ...] = (),
    ) -> None:
        self.state = state
        self.phase = phase
        self.trial = trial
        self.assist = assist
        self.direction = direction
        self.time_in_state = time_in_state
        self.phase_completed = phase_completed
        self.trial_completed = trial_completed
        self.events = events

    @property
    def done(self) -> bool:
        """True once the therapy has ended (Q6)."""
        return self.state == END


@dataclass(slots=True)
class _Progress:
    trial: int = 0
    phase_index: int = -1
    t_entry: float = 0.0
    q_entry: float = 0.0
    assist_from: float | None = None
    assist_event_sent: bool = False
    trial_start: float = 0.0
    phases: list[PhaseResult] = field(default_factory=list)


class TaskAutomaton:
    """The trial protocol of one task as a hybrid automaton (seed 1, Fig. 5, Tables 5-6).

    Parameters
    ----------
    task : str
        ``"pick_and_place"`` or ``"table_to_mouth"``.
    params : AutomatonParams
        Protocol settings; defaults from the paper.

    Call :meth:`update` every control period with the time (s, monotonic) and the task joint's
    angle (rad); call :meth:`set_fa` with the FA of each finished trial so the ``auto`` onset
    policy can choose the next trial's onset. Every transition is kept in :attr:`events`.
    """

    def __init__(self, task: str, params: AutomatonParams | None = None) -> None:
        if task not in TASKS:
            raise ControllerParameterError(
                f"unknown task {task!r}; expected one of {', '.join(TASKS)}"
            )
        self.task = task
        self.params = params if params is not None else AutomatonParams()
        phases = TASKS[task]
        betas = self.params.beta
        if betas is not None:
            if len(betas) != len(phases):
                raise ControllerParameterError(
                    f"{task} has {len(phases)} phases; beta has {len(betas)} values"
                )
            phases = tuple(
                PhaseSpec(
                    p.state,
                    p.description,
                    p.joint,
                    p.direction,
                    p.range_fraction,
                    b,
                    p.eps_enter,
                    p.eps_assist,
                )
                for p, b in zip(phases, betas, strict=True)
            )
        self.phases: tuple[PhaseSpec, ...] = phases
        rom = self.params.range_of_motion
        self.range_of_motion: float = rom if rom is not None else DEFAULT_RANGE_OF_MOTION[task]
        self._ranges = tuple(p.range_fraction * self.range_of_motion for p in phases)
        self._limits = tuple(p.beta * self.params.hard_limit_factor for p in phases)
        self.events: list[TransitionEvent] = []
        self.trials: list[TrialResult] = []
        self._previous_fa: float | None = None
        self.reset()

    def reset(self) -> None:
        """Back to Q0 before trial 1, with no events and no trials."""
        self.state = REST
        self._p = _Progress()
        self._t_rest: float | None = None
        self._immediate = False
        self.events.clear()
        self.trials.clear()
        self._previous_fa = None

    @property
    def trial(self) -> int:
        return self._p.trial

    @property
    def joint(self) -> str:
        """The joint this task moves."""
        return self.phases[0].joint

    def set_fa(self, fa: float) -> None:
        """Record the FA (dimensionless, >= 0) of the trial just finished, for ``auto`` onset."""
        require_nonnegative("fa", fa, error=ControllerInputError)
        self._previous_fa = fa

    def _onset_immediate(self) -> bool:
        onset = self.params.onset
        if onset == "immediate":
            return True
        if onset == "after_timeout":
            return False
        # auto: mild patients (previous ranked level >= 2) are assisted from the phase start
        return self._previous_fa is not None and ranked_level(self._previous_fa) >= 2

    def _is_evaluation(self) -> bool:
        return self.params.evaluation_trial and self._p.trial == 1

    def assist_after(self) -> float | None:
        """When assistance engages in the current phase, in s after the phase's entry: 0 from
        its start (immediate onset), beta after it (the intra-state jump of Table 5), or None
        when it will not (an evaluation trial; not in a phase)."""
        p = self._p
        if p.phase_index < 0 or self._is_evaluation():
            return None
        return 0.0 if self._immediate else self.phases[p.phase_index].beta

    def _transition(self, t: float, to_state: str, eps: str) -> TransitionEvent:
        ev = TransitionEvent(
            t=t, from_state=self.state, to_state=to_state, eps=eps, trial=self._p.trial
        )
        self.events.append(ev)
        self.state = to_state
        return ev

    def _enter_phase(self, t: float, q: float, index: int, events: list[TransitionEvent]) -> None:
        p = self._p
        spec = self.phases[index]
        events.append(self._transition(t, spec.state, spec.eps_enter))
        p.phase_index = index
        p.t_entry = t
        p.q_entry = q
        p.assist_event_sent = False
        p.assist_from = None if (self._is_evaluation() or not self._immediate) else t

    def update(self, t: float, q: float) -> AutomatonOutput:
        """Advance the automaton to time ``t`` (s) with the task joint at angle ``q`` (rad).

        Raises ControllerInputError on a non-finite ``t`` or ``q``: the caller's safety layer stops
        the device; the automaton's state is unchanged.
        """
        if not (math.isfinite(t) and math.isfinite(q)):
            raise ControllerInputError(f"non-finite time or angle ({t!r}, {q!r})")
        p = self._p
        events: list[TransitionEvent] = []
        phase_done: PhaseResult | None = None
        trial_done: TrialResult | None = None

        if self.state == REST:
            if self._t_rest is None:
                self._t_rest = t
            if p.trial == 0 or t - self._t_rest >= self.params.rest_s:  # rest between trials
                if p.trial >= self.params.ntrials:
                    events.append(self._transition(t, END, _EPS_END))
                else:
                    p.trial += 1
                    p.trial_start = t
                    p.phases = []
                    self._immediate = self._onset_immediate()
                    self._t_rest = None
                    self._enter_phase(t, q, 0, events)
        elif self.state != END:
            i = p.phase_index
            spec = self.phases[i]
            elapsed = t - p.t_entry
            moved = spec.direction * (q - p.q_entry)
            complete = moved >= self._ranges[i]  # Table 5 guard, signed in the phase direction
            failed = not complete and elapsed >= self._limits[i]
            if complete or failed:
                phase_done = PhaseResult(spec.state, complete, p.t_entry, elapsed, p.assist_from)
                p.phases.append(phase_done)
                if complete and i + 1 < len(self.phases):
                    self._enter_phase(t, q, i + 1, events)
                else:
                    eps = _EPS_RETURN[self.task] if complete else "fail"
                    events.append(self._transition(t, REST, eps))
                    trial_done = TrialResult(
                        trial=p.trial,
                        completed=complete,
                        t_start=p.trial_start,
                        time=t - p.trial_start,
                        evaluation=self._is_evaluation(),
                        phases=tuple(p.phases),
                    )
                    self.trials.append(trial_done)
                    p.phase_index = -1
                    self._t_rest = t
            elif elapsed > spec.beta and not p.assist_event_sent:
                # intra-state jump: stay in the state, engage assistance for the rest of the phase
                p.assist_event_sent = True
                ev = TransitionEvent(t, spec.state, spec.state, spec.eps_assist, p.trial)
                self.events.append(ev)
                events.append(ev)
                if p.assist_from is None and not self._is_evaluation():
                    p.assist_from = t

        return self._output(t, phase_done, trial_done, tuple(events))

    def _output(
        self,
        t: float,
        phase_done: PhaseResult | None,
        trial_done: TrialResult | None,
        events: tuple[TransitionEvent, ...],
    ) -> AutomatonOutput:
        p = self._p
        if p.phase_index < 0:
            t_in = 0.0 if self._t_rest is None else t - self._t_rest
            return AutomatonOutput(
                self.state, None, p.trial, False, 0, t_in, phase_done, trial_done, events
            )
        spec = self.phases[p.phase_index]
        assist = p.assist_from is not None
        return AutomatonOutput(
            self.state,
            spec,
            p.trial,
            assist,
            spec.direction if assist else 0,
            t - p.t_entry,
            phase_done,
            trial_done,
            events,
        )
