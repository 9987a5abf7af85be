"""How a virtual patient responds to assistance: trials under a constant assistive torque.

A trial here is the second of a protocol (after the unassisted evaluation trial, so every point
has the same fatigue and learning): FASF-AAN's with the torque held at ``torque_nm`` whatever the
patient scores and from the start of each phase (eq. 7 with its resistance factor k taken to 0
gives tau_AAN = tau0 for any FA; the onset is ``immediate``), or at torque 0 a transparent
device.
``docs/simulator.md`` ("A graded response to assistance") shows the sweep; the full seed-1 study
sweeps every cohort patient on both tasks and the test suite a patient of each class, both
against the bounds below (:func:`check_sweep`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from backend.sim.patient import VirtualPatient

#: eq. 7's k for a constant torque: tau0 (1 - k FA / N) differs from tau0 by < 1e-8 N·m
CONSTANT_K = 1e-9
#: the sweep's torques (N·m)
SWEEP_TORQUES = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
#: by impairment class (the reference rating): the largest FA step from one torque of the sweep
#: to the next (0.5 N·m more). The able classes respond gradually. For the weakest the device's
#: own torque decides whether the forearm rises at all (their strength is a third to a half of
#: its weight), so their result turns over within about 0.5 N·m of the torque that lifts it.
MAX_FA_STEP = {3: 0.6, 2: 0.6, 1: 3.0, 0: 3.0}
#: FA may dip this much where more torque than the patient can brake speeds a phase past the
#: healthy pace (the quality of movement counts a lead on the healthy movement as deviation)
FA_DIP = 0.6
#: completion time may rise this much (s) from one torque to the next (motor noise)
TIME_RISE_S = 1.0


@dataclass(frozen=True, slots=True)
class ResponsePoint:
    """One trial of a sweep: the torque held (N·m) and what the patient did with it."""

    torque_nm: float
    completed: bool
    completion_time_s: float
    q_rms: float
    fa: float


def constant_assistance(
    task: str, patient: VirtualPatient | str, torque_nm: float, seed: int = 0
) -> ResponsePoint:
    """One trial of ``patient`` on ``task`` with ``torque_nm`` of assistance throughout."""
    from backend.devices.play import run_protocol

    if torque_nm <= 0.0:  # no help: the device transparent (trial 2, as every other point)
        r = run_protocol(task, patient, "none", trials=2, seed=seed)
    else:
        r = run_protocol(
            task,
            patient,
            "fasf_aan",
            trials=2,
            seed=seed,
            tau0=torque_nm,
            k=CONSTANT_K,
            onset="immediate",
        )
    t = r.trials[-1].result
    return ResponsePoint(torque_nm, t.completed, t.completion_time_s, t.q_rms, t.fa)


def assistance_sweep(
    task: str, patient: VirtualPatient | str, torques: Sequence[float], seed: int = 0
) -> list[ResponsePoint]:
    """:func:`constant_assistance` at each of ``torques`` (N·m, increasing)."""
    return [constant_assistance(task, patient, tau, seed) for tau in torques]


@dataclass(frozen=True, slots=True)
class SweepCheck:
    """A sweep against the bounds above: its largest FA step and dip, its largest rise of the
    completion time (a failed trial counts as never finished), and whether all hold."""

    max_fa_step: float
    max_fa_dip: float
    max_time_rise_s: float
    graded: bool


def check_sweep(points: Sequence[ResponsePoint], rating: int) -> SweepCheck:
    """``points`` (a sweep in increasing torque) of a patient of class ``rating``, checked."""
    fas = [p.fa for p in points]
    times = [p.completion_time_s if p.completed else math.inf for p in points]
    steps = [b - a for a, b in itertools.pairwise(fas)]
    rises = [b - a for a, b in itertools.pairwise(times) if math.isfinite(a)]
    step = max((abs(x) for x in steps), default=0.0)
    dip = max((-x for x in steps), default=0.0)
    rise = max(rises, default=0.0)
    helps = fas[-1] > fas[0] and times[-1] < times[0]
    ok = step <= MAX_FA_STEP[rating] and dip <= FA_DIP and rise <= TIME_RISE_S and helps
    return SweepCheck(step, max(dip, 0.0), rise, ok)
