"""The three tasks: pick-and-place and table-to-mouth (exoskeleton, seed 1) and circle tracking
(end effector, seed 2), each with its healthy reference trajectory for the quality of movement.

The exoskeleton tasks take their phases from the automaton (``backend.controller.automaton``):
pick-and-place moves the shoulder through Q1 (half range, adduction), Q2 (full range, abduction)
and Q3 (full range, adduction); table-to-mouth moves the elbow through Q4 (flexion) and Q5
(extension). The healthy reference of a phase is a minimum-jerk movement over the phase's range
lambda_i as an able-bodied person makes it under the same guard: a reaction delay, then a
minimum-jerk reach aimed slightly past the goal, which completes the phase when it crosses the
range. q_rms compares each phase on normalised time (controllers.md section 1), so a patient who
moves like that, only slower, scores near 0 and slowness is left to the time score.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.controller.automaton import DEFAULT_RANGE_OF_MOTION, TASKS, PhaseSpec
from backend.controller.motion_trend import CircleTrajectory
from backend.sim.patient import (
    HEALTHY_MOVEMENT_TIME_S,
    HEALTHY_REACTION_DELAY_S,
    OVERREACH,
    min_jerk,
)

EXO_TASKS = ("pick_and_place", "table_to_mouth")
ALL_TASKS = (*EXO_TASKS, "circle_tracking")
PHASE_SAMPLES = 101

#: seed 2, section 4.1: six laps, two of each mode
CIRCLE_LAP_MODES = ("active", "active", "poor", "poor", "slacking", "slacking")
CIRCLE_CENTER = (0.0, 0.500, -0.050)
CIRCLE_RADIUS = 0.120


@dataclass(frozen=True, slots=True)
class ExoTask:
    """An exoskeleton task: its phases, joint and range of motion lambda (rad)."""

    name: str
    phases: tuple[PhaseSpec, ...]
    range_of_motion: float

    @property
    def joint(self) -> str:
        return self.phases[0].joint

    @property
    def device(self) -> str:
        return "exoskeleton"

    def phase_targets(self, q_start: float) -> list[tuple[float, float]]:
        """(start, end) angle (rad) of each phase when every phase is completed exactly."""
        out = []
        q = q_start
        for p in self.phases:
            end = q + p.direction * p.range_fraction * self.range_of_motion
            out.append((q, end))
            q = end
        return out

    def reference(self, q_start: float) -> NDArray[np.float64]:
        """The healthy reference, shape (n_phases, PHASE_SAMPLES), on normalised time per phase."""
        out = []
        for (a, b), spec in zip(self.phase_targets(q_start), self.phases, strict=True):
            duration = HEALTHY_MOVEMENT_TIME_S * math.sqrt(spec.range_fraction)
            out.append(a + (b - a) * healthy_phase_shape(duration))
        return np.array(out)

    def q_rms(self, phase_trajectories: list[NDArray[np.float64]], q_start: float) -> float:
        """QoM of a trial (dimensionless): each recorded phase against the healthy reference.

        Each phase (angles in time order from its entry) is resampled on normalised time and
        compared with the healthy movement of that phase from the same entry angle, in units of
        the phase's own range lambda_i (so the half-range pick phase Q1 counts as much as the
        others). Where the patient stopped short, the missing part counts as deviation; a phase
        the trial never reached (it ended at a failed phase) counts as no movement at all
        (controllers.md section 1). ``q_start`` is the trial's start angle (used only when no
        phase was recorded).
        """
        idx = np.linspace(0.0, 1.0, PHASE_SAMPLES)
        sq = []
        for i, spec in enumerate(self.phases):
            lam_i = spec.range_fraction * self.range_of_motion
            shape = healthy_phase_shape(HEALTHY_MOVEMENT_TIME_S * math.sqrt(spec.range_fraction))
            if i < len(phase_trajectories) and len(phase_trajectories[i]) > 0:
                traj = np.asarray(phase_trajectories[i], dtype=float)
                q0 = float(traj[0])
                progress = spec.direction * (traj - q0)
                best = float(progress.max())
                if best < lam_i and best > 0.0:  # incomplete: up to where progress stopped
                    stop = int(np.argmax(progress >= 0.98 * best))
                    traj = traj[: max(stop + 1, 2)]
                q = (
                    np.interp(idx, np.linspace(0.0, 1.0, traj.size), traj)
                    if traj.size > 1
                    else np.full(PHASE_SAMPLES, q0)
                )
                moved = spec.direction * (q - q0)
            else:
                moved = np.zeros(PHASE_SAMPLES)
            sq.append(((moved - lam_i * shape) / lam_i) ** 2)
        del q_start
        return float(np.sqrt(np.mean(np.concatenate(sq))))


def healthy_phase_shape(
    movement_time_s: float, delay_s: float = HEALTHY_REACTION_DELAY_S
) -> NDArray[np.float64]:
    """Fraction of the phase's range covered on normalised phase time, PHASE_SAMPLES points.

    A delay, then a minimum-jerk reach of ``OVERREACH`` times the range over ``movement_time_s``,
    ending where it crosses the full range (the guard completes the phase there).
    """
    # where OVERREACH * min_jerk(s) = 1: bisection (min_jerk is increasing)
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if OVERREACH * min_jerk(mid)[0] < 1.0 else (lo, mid)
    total = delay_s + hi * movement_time_s
    tau = np.linspace(0.0, total, PHASE_SAMPLES)
    s = np.clip((tau - delay_s) / movement_time_s, 0.0, 1.0)
    return np.minimum(OVERREACH * (10 * s**3 - 15 * s**4 + 6 * s**5), 1.0)


def exo_task(name: str, range_of_motion: float | None = None) -> ExoTask:
    """The exoskeleton task ``name`` with range of motion lambda (rad; default per task)."""
    if name not in EXO_TASKS:
        raise ValueError(f"unknown exoskeleton task {name!r}; expected one of {EXO_TASKS}")
    lam = DEFAULT_RANGE_OF_MOTION[name] if range_of_motion is None else range_of_motion
    if not (math.isfinite(lam) and 0.0 < lam <= math.pi):
        raise ValueError(f"range_of_motion must be in (0, pi] rad, got {lam!r}")
    return ExoTask(name, TASKS[name], lam)


@dataclass(frozen=True, slots=True)
class CircleTask:
    """Circle tracking on the end effector (seed 2, section 4.1)."""

    center: tuple[float, float, float] = CIRCLE_CENTER
    radius: float = CIRCLE_RADIUS
    lap_modes: tuple[str, ...] = CIRCLE_LAP_MODES
    lap_time_limit_s: float = 60.0

    name = "circle_tracking"
    device = "end_effector"

    def trajectory(self) -> CircleTrajectory:
        return CircleTrajectory(self.center, self.radius)

    @property
    def path_length(self) -> float:
        """m. The circumference, the 'range' of the Cartesian q_rms."""
        return 2.0 * math.pi * self.radius
