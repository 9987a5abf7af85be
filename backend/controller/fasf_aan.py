"""The FASF-AAN controller of seed 1: automaton + FA-to-torque map + friction feed-forward.

One tick (1 ms): the automaton follows the task joint; while assistance is engaged, the task
joint's torque reference is ``direction * tau_AAN + tau_f(q, qdot)`` (eqs. 1, 7), otherwise 0. The
other joint is held transparent (reference 0 Nm). The references go through the safety envelope to
each joint's LQGi torque servo (``backend.controller.lqgi``, eqs. 13-18), which belongs to the
device's torque-controlled actuators. At each trial's end the
caller scores the trial (it owns the recorded trajectory) and hands the FA to :meth:`end_trial`,
which sets the next trial's tau_AAN ("FA ... is used to compute the assistive torque in the next
task"). Plain floats throughout the tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Final, Literal

from backend.controller.automaton import AutomatonOutput, AutomatonParams, TaskAutomaton
from backend.controller.errors import ControllerParameterError, require_positive
from backend.controller.fasf import FAScore, FASFParams, ranked_level
from backend.controller.torque_map import FrictionModel, assist_torque

__all__ = ["JOINTS", "FasfAanCommand", "FasfAanController", "FasfAanParams"]

JOINTS = ("shoulder", "elbow")
Method = Literal["fasf", "ranked"]


@dataclass(frozen=True, slots=True)
class FasfAanParams:
    """Settings of the FASF-AAN controller (seed 1).

    Attributes
    ----------
    tau0 : float
        Nm. Torque at FA = 0 (eq. 7; 3.5 Nm).
    k : float
        Resistance factor of eq. 7 (1 = assistance only, 2 = resistance allowed).
    method : str
        ``fasf``: eq. 7 on the FA itself; ``ranked``: eq. 7 on the ranked level (section V.B.4).
    friction_feedforward : bool
        Add the friction model's torque (eq. 1) to the reference while assisting.
    fa_weight : float
        In (0, 1]. The weight of the last trial's FA in the FA that eq. 7 is fed: 1 (default) is
        the paper, eq. 7 on the last trial's FA alone; below 1 (an extension of this project,
        not seed 1) eq. 7 gets an exponentially weighted mean over the trials so far,
        ``w * FA_last + (1 - w) * previous mean``, which damps a trial-to-trial overshoot.
    fasf : FASFParams
        FA thresholds and N.
    automaton : AutomatonParams
        Protocol settings (range of motion, beta, onset, trials).
    """

    tau0: float = 3.5
    k: float = 1.0
    method: Method = "fasf"
    friction_feedforward: bool = True
    fa_weight: float = 1.0
    fasf: FASFParams = field(default_factory=FASFParams)
    automaton: AutomatonParams = field(default_factory=AutomatonParams)

    def __post_init__(self) -> None:
        require_positive("tau0", self.tau0, "Nm")
        require_positive("k", self.k)
        if not (math.isfinite(self.fa_weight) and 0.0 < self.fa_weight <= 1.0):
            raise ControllerParameterError(f"fa_weight must be in (0, 1], got {self.fa_weight!r}")
        if self.method not in ("fasf", "ranked"):
            raise ControllerParameterError(f"method must be fasf or ranked, got {self.method!r}")


class FasfAanCommand:
    """One tick's output: torque references (Nm) per joint, and the automaton's output.
    Read-only (a plain class: one is made every tick)."""

    __slots__ = ("automaton", "tau_ref_elbow", "tau_ref_shoulder")
    tau_ref_shoulder: Final[float]
    tau_ref_elbow: Final[float]
    automaton: Final[AutomatonOutput]

    def __init__(
        self, tau_ref_shoulder: float, tau_ref_elbow: float, automaton: AutomatonOutput
    ) -> None:
        self.tau_ref_shoulder = tau_ref_shoulder
        self.tau_ref_elbow = tau_ref_elbow
        self.automaton = automaton


class FasfAanController:
    """FASF-AAN for one task on the 2-actuator exoskeleton.

    Parameters
    ----------
    task : str
        ``pick_and_place`` (shoulder) or ``table_to_mouth`` (elbow).
    params : FasfAanParams
    friction : dict joint -> FrictionModel, optional
        Default: Table 1's elbow and shoulder models.
    """

    def __init__(
        self,
        task: str,
        params: FasfAanParams | None = None,
        *,
        friction: dict[str, FrictionModel] | None = None,
    ) -> None:
        self.params = params if params is not None else FasfAanParams()
        self.automaton = TaskAutomaton(task, self.params.automaton)
        fr = (
            friction
            if friction is not None
            else {"shoulder": FrictionModel.shoulder(), "elbow": FrictionModel.elbow()}
        )
        self._friction = fr[self.automaton.joint]
        self._task_is_shoulder = self.automaton.joint == "shoulder"
        self.fa_history: list[float] = []
        #: the FA eq. 7 was last fed (the last trial's, or its weighted mean; None before one)
        self.fa_fed: float | None = None
        self.tau_aan = self.torque_for(0.0)  # FA = 0 until a trial has been scored

    def torque_for(self, fa: float) -> float:
        """tau_AAN (Nm) for a trial after one scored ``fa`` (eq. 7; ranked level if ranked)."""
        p = self.params
        n = p.fasf.n_levels
        effective = float(ranked_level(fa)) if p.method == "ranked" else fa
        return assist_torque(min(effective, n), p.tau0, p.k, n)  # eq. 7, seed 1

    def set_tau0(self, tau0: float) -> float:
        """The therapist's new maximum assistance (Nm) for the trials to come: the next trial's
        tau_AAN is eq. 7 with it on the last trial's FA (FA 0 before the first). Returns it."""
        self.params = replace(self.params, tau0=tau0)  # checked: > 0 and finite
        self.tau_aan = self.torque_for(self.fa_fed if self.fa_fed is not None else 0.0)
        return self.tau_aan

    def end_trial(self, score: FAScore) -> float:
        """Take the FA of the trial just finished; return the next trial's tau_AAN (Nm)."""
        self.fa_history.append(score.fa)
        w = self.params.fa_weight
        prev = self.fa_fed
        fed = score.fa if prev is None or w >= 1.0 else w * score.fa + (1.0 - w) * prev
        self.fa_fed = fed
        self.automaton.set_fa(fed)  # the "auto" onset reads the same FA
        self.tau_aan = self.torque_for(fed)
        return self.tau_aan

    def step(self, t: float, q_shoulder: float, q_elbow: float, qd_task: float) -> FasfAanCommand:
        """One tick: time (s), joint angles (rad), task-joint speed (rad/s)."""
        q_task = q_shoulder if self._task_is_shoulder else q_elbow
        out = self.automaton.update(t, q_task)
        ref = 0.0
        if out.assist:
            ref = out.direction * self.tau_aan
            if self.params.friction_feedforward:
                ref += self._friction.torque(q_task, qd_task)  # eq. 1, seed 1
        if self._task_is_shoulder:
            return FasfAanCommand(ref, 0.0, out)
        return FasfAanCommand(0.0, ref, out)
