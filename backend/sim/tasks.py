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

EXO_TASKS = tuple(TASKS)  # the automaton's tasks: pick_and_place, table_to_mouth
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

    def q_rms(
        self,
        phase_trajectories: list[NDArray[np.float64]],
        q_start: float = 0.0,
        *,
        time_base: str = "absolute",
        dt: float = 0.001,
    ) -> float:
        """QoM of a trial (dimensionless): each phase against the healthy movement of that phase.

        Each phase (angles in time order from its entry, one sample per ``dt`` s) is compared
        with the able-bodied movement of the same phase from the same entry angle, in units of
        the phase's own range lambda_i (so the half-range pick phase Q1 counts as much as the
        others); phases weigh equally; the result is the RMS over all.

        ``time_base``:

        - ``"absolute"`` (default, the paper's reading): on the time since the phase began; the
          healthy movement is over in about 1.3 s and then stays at the goal, so a slow movement
          is a large error. A phase the trial never reached (it ended at a failed phase) counts
          as the whole range missed (error 1).
        - ``"normalised"`` (controllers.md section 1): both resampled on normalised time, so
          slowness is not counted twice; an incomplete phase is compared up to where progress
          stopped (98 % of the furthest progress); a phase never reached counts as no movement.

        ``q_start`` is unused (phases are compared from their own entry angles).
        """
        if time_base not in QOM_TIME_BASES:
            raise ValueError(f"qom_time_base must be one of {QOM_TIME_BASES}, got {time_base!r}")
        del q_start
        msq = []
        for i, spec in enumerate(self.phases):
            lam_i = spec.range_fraction * self.range_of_motion
            mt = HEALTHY_MOVEMENT_TIME_S * math.sqrt(spec.range_fraction)
            reached = i < len(phase_trajectories) and len(phase_trajectories[i]) > 0
            traj = np.asarray(phase_trajectories[i], dtype=float) if reached else np.zeros(1)
            progress = spec.direction * (traj - traj[0]) / lam_i
            if time_base == "absolute":
                if not reached:
                    msq.append(1.0)
                    continue
                t_ref = healthy_crossing_time(mt)
                duration = max(progress.size * dt, t_ref)
                t = np.linspace(0.0, duration, 2 * PHASE_SAMPLES)
                pat = np.interp(t, np.arange(progress.size) * dt, progress)  # holds its end
                ref = healthy_progress(t, mt)
            else:
                best = float(progress.max())
                if 0.0 < best < 1.0:  # incomplete: up to where progress stopped
                    stop = int(np.argmax(progress >= 0.98 * best))
                    progress = progress[: max(stop + 1, 2)]
                idx = np.linspace(0.0, 1.0, PHASE_SAMPLES)
                pat = (
                    np.interp(idx, np.linspace(0.0, 1.0, progress.size), progress)
                    if progress.size > 1
                    else np.zeros(PHASE_SAMPLES)
                )
                ref = healthy_phase_shape(mt)
            msq.append(float(np.mean((pat - ref) ** 2)))
        return float(math.sqrt(sum(msq) / len(msq)))


QOM_TIME_BASES = ("absolute", "normalised")


def healthy_progress(
    t: NDArray[np.float64], movement_time_s: float, delay_s: float = HEALTHY_REACTION_DELAY_S
) -> NDArray[np.float64]:
    """Share of a phase's range covered by the able-bodied movement at times ``t`` (s)."""
    s = np.clip((t - delay_s) / movement_time_s, 0.0, 1.0)
    return np.minimum(OVERREACH * (10 * s**3 - 15 * s**4 + 6 * s**5), 1.0)


def healthy_crossing_time(
    movement_time_s: float, delay_s: float = HEALTHY_REACTION_DELAY_S
) -> float:
    """s. When the able-bodied movement crosses the full range (the guard completes the phase)."""
    lo, hi = 0.0, 1.0  # where OVERREACH * min_jerk(s) = 1: bisection (min_jerk is increasing)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if OVERREACH * min_jerk(mid)[0] < 1.0 else (lo, mid)
    return delay_s + hi * movement_time_s


def healthy_phase_shape(
    movement_time_s: float, delay_s: float = HEALTHY_REACTION_DELAY_S
) -> NDArray[np.float64]:
    """Share of the phase's range covered on normalised phase time, PHASE_SAMPLES points.

    A delay, then a minimum-jerk reach of ``OVERREACH`` times the range over ``movement_time_s``,
    ending where it crosses the full range (the guard completes the phase there).
    """
    total = healthy_crossing_time(movement_time_s, delay_s)
    return healthy_progress(np.linspace(0.0, total, PHASE_SAMPLES), movement_time_s, delay_s)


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

    def trajectory(self) -> CircleTrajectory:
        return CircleTrajectory(self.center, self.radius)

    @property
    def path_length(self) -> float:
        """m. The circumference, the 'range' of the Cartesian q_rms."""
        return 2.0 * math.pi * self.radius
