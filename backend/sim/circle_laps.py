"""Seed 2's circle tracking on the end effector as a :class:`~backend.sim.loop.LoopTask`: laps of
the circle with the motion-trend force field (normal + tangential assistance), a passive drive
round the circle, or no assistance; each lap measured by its path error and assistance forces
(eqs. 34-36).

The task sets the virtual subject's scripted behaviour for each lap itself (active, poor,
slacking). It touches the plant only through the :class:`EEPlant` seam.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from mypy_extensions import mypyc_attr
from numpy.typing import NDArray

from backend.controller.motion_trend import CircleTrajectory, MotionTrendController, norm3
from backend.sim.loop import LoopTask, Measurement, Plant
from backend.sim.params import CircleParams
from backend.sim.results import CircleLapResult, TrialRecord
from backend.sim.tasks import CircleTask
from backend.vocabulary.declare import SignalSpec

#: the signals a lap records, a row a control period (stored as float64 columns)
EE_SIGNALS = tuple(
    SignalSpec(name, unit, text)
    for name, unit, text in (
        ("t", "s", "time since the session started"),
        ("x", "m", "hand position, x"),
        ("y", "m", "hand position, y"),
        ("z", "m", "hand position, z"),
        ("d", "m", "distance of the hand from the circle"),
        ("f_an", "N", "guiding force back to the path (normal assistance)"),
        ("f_at", "N", "pushing force along the path (tangential assistance)"),
        ("k_ani", "N/m", "stiffness of the normal field"),
        ("k_ati", "1", "gain of the tangential field"),
        ("fh_x", "N", "the subject's hand force, x"),
        ("fh_y", "N", "the subject's hand force, y"),
        ("fh_z", "N", "the subject's hand force, z"),
        ("f_ha", "N", "hand force across the path (motion trend, normal)"),
        ("f_ht", "N", "hand force along the path (motion trend, tangential)"),
        ("f_htd", "N/s", "rate of the tangential hand force"),
    )
)
EE_SIGNAL_NAMES = tuple(s.name for s in EE_SIGNALS)


#: a force field this strong or more counts as assisting (N): the threshold seed 2's analysis of
#: the tangential field's fall uses (controllers.md, "falls to zero"); a stray 0.01 N is not help
ASSIST_ON_N = 0.2


class SubjectModes(Protocol):
    """What the task tells the virtual subject (``backend.sim.patient.EndEffectorPatient``)."""

    def set_mode(self, mode: str) -> None: ...


@mypyc_attr(allow_interpreted_subclasses=True)
class EEPlant(Plant):
    """The end-effector seam: a :class:`Plant` with three Cartesian channels (x, y, z of the hand
    in the base frame) that also tells where the hand is now, after the last advance (for the
    lap's progress and its path error)."""

    def hand_position(self) -> tuple[float, float, float]:
        raise NotImplementedError

    def subject(self) -> SubjectModes:
        raise NotImplementedError


def lap_modes(params: CircleParams, laps: int, default: tuple[str, ...]) -> tuple[str, ...]:
    """The subject's behaviour in each of ``laps`` laps: the given list (or the paper's order),
    repeated or cut to length."""
    modes = params.lap_modes if params.lap_modes is not None else default
    if laps > len(modes):
        return tuple(modes[k % len(modes)] for k in range(laps))
    return tuple(modes[:laps])


def circle_time_bound_s(laps: int, lap_time_limit_s: float) -> float:
    """Every lap at its time limit, and a second of slack per lap (a lap ends on the first
    control period past its limit)."""
    return laps * (lap_time_limit_s + 1.0)


class CircleLaps(LoopTask):
    """Seed 2's laps of the circle (see the module docstring)."""

    def __init__(
        self,
        task: CircleTask,
        controller: str,
        laps: int,
        params: CircleParams,
        plant: EEPlant,
    ) -> None:
        self.mt_params = params.motion_trend
        super().__init__(
            EE_SIGNAL_NAMES,
            self.mt_params.period,
            (0.0, 0.0, 0.0),
            laps,
            circle_time_bound_s(laps, task.lap_time_limit_s),
        )
        self.task_def = task
        self.modes = task.lap_modes
        self.traj: CircleTrajectory = task.trajectory()
        self.mt = (
            MotionTrendController(self.traj, self.mt_params)
            if controller == "motion_trend"
            else None
        )
        self.passive = controller == "passive"
        self.kind = "unassisted" if controller == "none" else "assisted"
        self.passive_speed = params.passive_speed_mps
        self.passive_k = params.passive_stiffness_n_per_m
        self.plant = plant
        self.subject = plant.subject()
        cx, cy, _ = task.center
        self.subject.set_mode(self.modes[0])
        p0 = plant.hand_position()
        angle0 = math.atan2(p0[1] - cy, p0[0] - cx)
        self.prev_angle = angle0
        self.ref_angle = angle0
        self.travelled = 0.0
        self.lap = 0
        self.lap_start = 0.0
        self.key = 1
        self._clear()

    def _clear(self) -> None:
        self.f_an: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.f_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.k_ani = self.k_ati = self.f_ha = self.f_ht = self.f_htd = 0.0
        self.total: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def command(self, t: float, meas: Measurement) -> tuple[float, ...]:
        self._clear()
        p = meas.position
        if self.mt is not None:
            an, at, diag = self.mt.step(
                (p[0], p[1], p[2]), (meas.effort[0], meas.effort[1], meas.effort[2]), self.period
            )
            self.f_an = an
            self.f_at = at
            self.k_ani, self.k_ati = diag.K_ani, diag.K_ati
            self.f_ha, self.f_ht, self.f_htd = diag.F_ha, diag.F_ht, diag.F_htd
        elif self.passive:
            task = self.task_def
            cx, cy, cz = task.center
            self.ref_angle += self.passive_speed / task.radius * self.period
            target = (
                cx + task.radius * math.cos(self.ref_angle),
                cy + task.radius * math.sin(self.ref_angle),
                cz,
            )
            kk = self.passive_k
            self.f_at = (kk * (target[0] - p[0]), kk * (target[1] - p[1]), kk * (target[2] - p[2]))
        f_an, f_at = self.f_an, self.f_at
        self.total = (f_an[0] + f_at[0], f_an[1] + f_at[1], f_an[2] + f_at[2])
        return self.total

    def idle(self) -> None:
        self._clear()

    def observe(self, t: float, meas: Measurement, cmd: tuple[float, ...]) -> None:
        total = self.total
        norm_total = norm3(total)
        scale = (norm3((cmd[0], cmd[1], cmd[2])) / norm_total) if norm_total > 0 else 0.0
        pos = self.plant.hand_position()
        p_n, _ = self.traj.closest_floats(pos)
        dist = math.dist(p_n, pos)
        fh = meas.effort
        self.samples.add(
            (
                t,
                pos[0],
                pos[1],
                pos[2],
                dist,
                scale * norm3(self.f_an),
                scale * norm3(self.f_at),
                self.k_ani,
                self.k_ati,
                fh[0],
                fh[1],
                fh[2],
                self.f_ha,
                self.f_ht,
                self.f_htd,
            )
        )
        task = self.task_def
        cx, cy, _ = task.center
        ang = math.atan2(pos[1] - cy, pos[0] - cx)
        step_ang = (ang - self.prev_angle + math.pi) % (2 * math.pi) - math.pi
        self.prev_angle = ang
        self.travelled += step_ang

    def conclude(self, t: float) -> None:
        lap = self.lap
        lap_done = self.travelled >= 2 * math.pi * (lap + 1)
        now = self.plant.t
        timed_out = now - self.lap_start >= self.task_def.lap_time_limit_s
        if not (lap_done or timed_out):
            return
        self.samples.send(self.hooks.sink, self.key)  # the lap's last samples, before its record
        rec = self._record(self.samples.columns(), lap_done, now)
        self.finish_trial(rec)
        self.lap = lap = lap + 1
        if timed_out and not lap_done:
            self.travelled = 2 * math.pi * lap
        if lap < self.trials:
            self.subject.set_mode(self.modes[lap])
        else:
            self.done = True
        self.lap_start = now
        self.samples.reset()
        self.key = lap + 1

    def _record(
        self, sig: dict[str, NDArray[np.float64]], completed: bool, t1: float
    ) -> TrialRecord:
        d = sig["d"]
        f_an, f_at = sig["f_an"], sig["f_at"]
        total = np.sqrt(f_an**2 + f_at**2)
        index = self.lap + 1
        result = CircleLapResult(
            index=index,
            kind=self.kind,
            completed=completed,
            lap_time_s=t1 - self.lap_start,
            subject_mode=self.modes[self.lap],
            mae_mm=float(d.mean() * 1e3),
            max_deviation_mm=float(d.max() * 1e3) if d.size else 0.0,
            anaf_n=float(f_an.mean()),
            ataf_n=float(f_at.mean()),
            mse_mm2=float(np.mean((d * 1e3) ** 2)),
            anaf_sq_n2=float(np.mean(f_an**2)),
            ataf_sq_n2=float(np.mean(f_at**2)),
            mean_k_ani=float(sig["k_ani"].mean()),
            mean_k_ati=float(sig["k_ati"].mean()),
            assisted_time_s=float(np.count_nonzero(total >= ASSIST_ON_N)) * self.period,
            assisted_time_pct=(
                100.0 * float(np.count_nonzero(total >= ASSIST_ON_N)) / total.size
                if total.size
                else 0.0
            ),
        )
        return TrialRecord(result, self.lap_start, [], [], sig)
