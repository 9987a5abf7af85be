"""Seed 1's protocol on the exoskeleton as a :class:`~backend.sim.loop.LoopTask`: trials of
pick-and-place or table-to-mouth run by the task automaton (Table 5), with FASF-AAN, ranked,
passive or no assistance, each trial scored (FA, eqs. 3-6) and the next one's assistance set from
it (eq. 7).

The task cues the virtual patient itself (a phase starts: reach; rest: hold still) and brings the
arm back to the start pose between trials. It touches the plant only through the
:class:`ExoPlant` seam.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable
from typing import Protocol

import numpy as np
from mypy_extensions import mypyc_attr
from numpy.typing import NDArray

from backend.controller.automaton import AutomatonOutput, AutomatonParams, TaskAutomaton
from backend.controller.fasf import (
    FAScore,
    FASFParams,
    arat_qom_level,
    arat_time_level,
    functional_ability,
    ranked_level,
)
from backend.controller.fasf_aan import FasfAanController, FasfAanParams
from backend.sim.events import Event
from backend.sim.loop import LoopTask, Measurement, Plant
from backend.sim.params import ExoParams
from backend.sim.results import ExoTrialResult, TrialRecord
from backend.sim.tasks import ExoTask
from backend.vocabulary.declare import ParamSet, SignalSpec

STATE_CODE = {f"Q{i}": i for i in range(7)}
REST_KP = 8.0  # Nm/rad, the device's return to the start pose between trials
REST_KD = 2.0  # Nm s/rad
REST_SETTLE_S = 1.0  # the last second of the rest the device is idle: the next trial starts clean
PASSIVE_MOVEMENT_S = 2.0  # the passive controller's minimum-jerk reach of each phase

#: the signals a trial records, a row a control period (stored as float64 columns)
EXO_SIGNALS = tuple(
    SignalSpec(name, unit, text)
    for name, unit, text in (
        ("t", "s", "time since the session started"),
        ("q", "rad", "angle of the task's joint"),
        ("qd", "rad/s", "speed of the task's joint"),
        ("tau_ref", "N·m", "assistance torque asked of the task joint's servo"),
        ("tau_applied", "N·m", "torque the servo applied"),
        ("tau_patient", "N·m", "the patient's own torque (simulated)"),
        ("state", "1", "automaton state (0 rest ... 6 end, Table 5)"),
        ("assist", "1", "1 while assistance is engaged"),
        ("q_shoulder", "rad", "shoulder angle"),
        ("q_elbow", "rad", "elbow angle"),
    )
)
EXO_SIGNAL_NAMES = tuple(s.name for s in EXO_SIGNALS)


class ExoPatientCue(Protocol):
    """What the task tells the virtual patient (``backend.sim.patient.ExoPatient``)."""

    def start_trial(self, trial: int) -> None: ...

    def cue(
        self, t: float, q_start: float, direction: int, phase_range: float, full_range: float
    ) -> None: ...

    def rest(self) -> None: ...


@mypyc_attr(allow_interpreted_subclasses=True)
class ExoPlant(Plant):
    """The exoskeleton seam: a :class:`Plant` with two joints (shoulder, elbow), the index of the
    task's joint, its mechanical ranges, what each servo delivered last step and the patient's
    own torque (recorded, not used by any controller). ``tau0`` is the session's maximum
    assistance, which the virtual patient feels as help to come."""

    task_index: int
    ranges: tuple[tuple[float, float], ...]
    tau0: float

    def applied_torque(self) -> tuple[float, ...]:
        raise NotImplementedError

    def patient_torque(self) -> float:
        raise NotImplementedError

    def patient_cue(self) -> ExoPatientCue:
        raise NotImplementedError


class ExoController:
    """What the exoskeleton task needs of a controller."""

    automaton: TaskAutomaton
    tau_aan: float

    def step(
        self, t: float, qs: float, qe: float, qd: float
    ) -> tuple[float, float, AutomatonOutput]:
        raise NotImplementedError

    def end_trial(self, score: FAScore) -> None:
        raise NotImplementedError

    def set_tau0(self, tau0: float) -> None:
        """The maximum assistance for the trials to come (a controller that gives none ignores
        it; the safety envelope's limit follows it all the same)."""


class FasfController(ExoController):
    """FASF-AAN or ranked AAN (``backend.controller.fasf_aan``)."""

    def __init__(self, task: str, params: FasfAanParams) -> None:
        self.inner = FasfAanController(task, params)
        self.automaton = self.inner.automaton
        self.tau_aan = self.inner.tau_aan

    def step(
        self, t: float, qs: float, qe: float, qd: float
    ) -> tuple[float, float, AutomatonOutput]:
        c = self.inner.step(t, qs, qe, qd)
        return c.tau_ref_shoulder, c.tau_ref_elbow, c.automaton

    def end_trial(self, score: FAScore) -> None:
        self.tau_aan = self.inner.end_trial(score)

    def set_tau0(self, tau0: float) -> None:
        self.tau_aan = self.inner.set_tau0(tau0)


class PassiveController(ExoController):
    """The robot drives the healthy reference of each phase (PD + the model's gravity)."""

    def __init__(
        self,
        task: ExoTask,
        automaton: AutomatonParams,
        kp: float,
        kd: float,
        movement_time_s: float,
        gravity: Callable[[], float],
    ) -> None:
        self.automaton = TaskAutomaton(task.name, automaton)
        self.task = task
        self.kp, self.kd = kp, kd
        self.mt = movement_time_s
        self.gravity = gravity
        self.tau_aan = 0.0
        self._start = (0.0, 0.0, 0.0, 0)  # t0, q0, amplitude, direction
        self._shoulder = task.joint == "shoulder"

    def step(
        self, t: float, qs: float, qe: float, qd: float
    ) -> tuple[float, float, AutomatonOutput]:
        q = qs if self._shoulder else qe
        out = self.automaton.update(t, q)
        for ev in out.events:
            if ev.to_state != ev.from_state and out.phase is not None:
                spec = out.phase
                self._start = (
                    t,
                    q,
                    spec.direction * spec.range_fraction * self.automaton.range_of_motion,
                    spec.direction,
                )
        ref = 0.0
        if out.phase is not None:
            t0, q0, amp, _ = self._start
            s = min(max((t - t0) / self.mt, 0.0), 1.0)
            pos = s * s * s * (10 - 15 * s + 6 * s * s)
            vel = 30 * s * s * (1 - s) ** 2 / self.mt if s < 1.0 else 0.0
            ref = self.kp * (q0 + amp * pos - q) + self.kd * (amp * vel - qd) + self.gravity()
        return (ref, 0.0, out) if self._shoulder else (0.0, ref, out)

    def end_trial(self, score: FAScore) -> None:
        self.automaton.set_fa(score.fa)


class NoController(ExoController):
    """The device is transparent: the automaton only follows the patient."""

    def __init__(self, task: str, automaton: AutomatonParams) -> None:
        self.automaton = TaskAutomaton(task, automaton)
        self.tau_aan = 0.0

    def step(
        self, t: float, qs: float, qe: float, qd: float
    ) -> tuple[float, float, AutomatonOutput]:
        q = qs if self.automaton.joint == "shoulder" else qe
        return 0.0, 0.0, self.automaton.update(t, q)

    def end_trial(self, score: FAScore) -> None:
        self.automaton.set_fa(score.fa)


def exo_time_bound_s(
    trials: int, phases_beta: list[float], hard_limit_factor: float, rest_s: float
) -> float:
    """The simulated time after which the loop ends a protocol whatever happens: every phase at
    twice its hard limit (``hard_limit_factor * beta``), the rest, and 5 s, per trial."""
    return trials * (sum(2.0 * b for b in phases_beta) * hard_limit_factor + rest_s + 5.0)


class ExoTrials(LoopTask):
    """Seed 1's trials on the exoskeleton (see the module docstring)."""

    def __init__(
        self,
        task: ExoTask,
        controller: str,
        trials: int,
        params: ExoParams,
        plant: ExoPlant,
        period: float,
    ) -> None:
        evaluation = controller in ("fasf_aan", "ranked")
        autom = params.automaton(
            trials,
            onset="immediate" if controller == "passive" else params.onset,
            evaluation=evaluation or controller == "none",
            range_of_motion=task.range_of_motion,
        )
        self.autom = autom
        self.fasf: FASFParams = params.fasf
        self.tau0 = params.tau0
        self.time_base = params.qom_time_base
        self.task_def = task
        i = plant.task_index
        self.i = i
        ctrl: ExoController
        if evaluation:
            ctrl = FasfController(
                task.name,
                FasfAanParams(
                    tau0=params.tau0,
                    k=params.k,
                    method="ranked" if controller == "ranked" else "fasf",
                    friction_feedforward=params.friction_feedforward,
                    fa_weight=params.fa_weight,
                    fasf=self.fasf,
                    automaton=autom,
                ),
            )
        elif controller == "passive":
            ctrl = PassiveController(
                task,
                autom,
                params.passive_kp,
                params.passive_kd,
                PASSIVE_MOVEMENT_S,
                lambda: plant.gravity_torque()[i],
            )
        else:
            ctrl = NoController(task.name, autom)
        self.ctrl = ctrl
        phases_beta = [ph.beta for ph in ctrl.automaton.phases]
        super().__init__(
            EXO_SIGNAL_NAMES,
            period,
            (0.0, 0.0),
            trials,
            exo_time_bound_s(trials, phases_beta, autom.hard_limit_factor, autom.rest_s),
        )
        self.plant = plant
        self.human = plant.patient_cue()
        self.assisting = controller != "none"
        self.rest_until = autom.rest_s - REST_SETTLE_S
        self.q_rest = plant.measure().position[i]
        self._out: AutomatonOutput | None = None
        self.phase_q: list[array[float]] = []
        self.trial_events: list[Event] = []
        self.tau_for_trial = 0.0
        self.state_code = 0
        self.assist_now = False
        self._ref = 0.0

    def command(self, t: float, meas: Measurement) -> tuple[float, ...]:
        self._out = None
        q = meas.position
        i = self.i
        qd_task = meas.velocity[i]
        ref_s, ref_e, out = self.ctrl.step(t, q[0], q[1], qd_task)
        self._out = out
        if out.state == "Q0" and out.trial >= 1 and out.time_in_state < self.rest_until:
            # between trials the device brings the arm back to the start pose (not assistance;
            # the envelope limits it like any command)
            back = REST_KP * (self.q_rest - q[i]) - REST_KD * qd_task
            ref_s, ref_e = (back, 0.0) if i == 0 else (0.0, back)
        return (ref_s, ref_e)

    def idle(self) -> None:
        self._out = None

    def between_trials(self) -> bool:
        # Q0: at rest, before a trial or between two; after the last one no trial is to come
        return self.state_code == 0 and len(self.records) < self.trials

    def adjust(self, params: ParamSet) -> None:
        assert isinstance(params, ExoParams)
        self.tau0 = params.tau0
        self.ctrl.set_tau0(params.tau0)
        self.plant.tau0 = params.tau0

    def observe(self, t: float, meas: Measurement, cmd: tuple[float, ...]) -> None:
        out = self._out
        i = self.i
        q = meas.position
        if out is not None:
            self.state_code = STATE_CODE[out.state]
            self.assist_now = out.assist and self.assisting
            for ev in out.events:
                d_ev = Event(ev.t, ev.trial, ev.from_state, ev.to_state, ev.eps)
                if ev.to_state not in ("Q0", "Q6") and ev.to_state != ev.from_state:
                    # a phase begins: when its assistance will start (the live view counts down)
                    after = self.ctrl.automaton.assist_after() if self.assisting else None
                    d_ev = Event(ev.t, ev.trial, ev.from_state, ev.to_state, ev.eps, None, after)
                if ev.from_state == "Q0" and ev.to_state != "Q6":  # a trial starts
                    self.key = ev.trial
                    self.human.start_trial(ev.trial)
                    self.tau_for_trial = (
                        0.0
                        if (self.autom.evaluation_trial and ev.trial == 1)
                        else self.ctrl.tau_aan
                    )
                    d_ev = Event(
                        ev.t,
                        ev.trial,
                        ev.from_state,
                        ev.to_state,
                        ev.eps,
                        self.tau_for_trial,
                        d_ev.assist_after_s,
                    )
                    self.samples.reset()
                    self.phase_q = []
                    self.trial_events = [d_ev]
                else:
                    self.trial_events.append(d_ev)
                self.emit(d_ev)
                if ev.to_state not in ("Q0", "Q6") and ev.to_state != ev.from_state:
                    spec = out.phase
                    assert spec is not None
                    rom = self.task_def.range_of_motion
                    self.human.cue(t, q[i], spec.direction, spec.range_fraction * rom, rom)
                    self.phase_q.append(array("d"))
                elif ev.to_state == "Q0":
                    self.human.rest()
            if out.phase is not None and self.phase_q:
                self.phase_q[-1].append(q[i])
        if self.key:
            self.samples.add(
                (
                    t,
                    q[i],
                    meas.velocity[i],
                    cmd[i],
                    self.plant.applied_torque()[i],
                    self.plant.patient_torque(),
                    float(self.state_code),
                    1.0 if self.assist_now else 0.0,
                    q[0],
                    q[1],
                )
            )

    def conclude(self, t: float) -> None:
        out = self._out
        if out is None:
            return
        if out.trial_completed is not None:
            self.samples.send(self.hooks.sink, self.key)
            rec = self._record(out)
            self.ctrl.end_trial(rec.score)
            self.finish_trial(rec)
        if out.done:
            self.done = True

    def _record(self, out: AutomatonOutput) -> TrialRecord:
        tr = out.trial_completed
        assert tr is not None
        signals = self.samples.columns()
        phases_q = [np.frombuffer(a, dtype=np.float64).copy() for a in self.phase_q]
        q0 = float(phases_q[0][0]) if phases_q and phases_q[0].size else float(signals["q"][0])
        q_rms = self.task_def.q_rms(phases_q, q0, time_base=self.time_base)
        score = functional_ability(tr.time, q_rms, self.fasf, completed=tr.completed)
        applied, engaged, dt = _assistance(signals)
        mean_engaged = (
            float(np.mean(np.abs(signals["tau_applied"][engaged]))) if engaged.any() else 0.0
        )
        # the help over the whole trial: the torque while it assisted, nothing while it did not,
        # averaged over every sample (one control period each: time-weighted)
        assistive = np.abs(signals["tau_applied"]) * engaged
        assistance_nm = float(assistive.mean()) if assistive.size else 0.0
        evaluation = self.autom.evaluation_trial and tr.trial == 1
        unassisted = evaluation or (self.tau_for_trial == 0.0 and not engaged.any())
        result = ExoTrialResult(
            index=tr.trial,
            kind="evaluation" if unassisted else "assisted",
            completed=tr.completed,
            completion_time_s=tr.time,
            q_rms=q_rms,
            theta_t=score.theta_t,
            theta_p=score.theta_p,
            fa=score.fa,
            time_level=arat_time_level(score.t),
            qom_level=arat_qom_level(q_rms),
            ranked_level=ranked_level(score.fa),
            tau_aan_nm=self.tau_for_trial,
            assistance_pct=100.0 * assistance_nm / self.tau0,
            assistance_nm=assistance_nm,
            assisted_time_s=float(engaged.sum()) * dt,
            assisted_time_pct=100.0 * float(engaged.mean()) if engaged.size else 0.0,
            torque_pct=100.0 * mean_engaged / self.tau0,
            mean_torque_nm=mean_engaged,
            peak_torque_nm=float(applied.max()) if applied.size else 0.0,
            mean_torque_trial_nm=float(applied.mean()) if applied.size else 0.0,
        )
        phases = [
            {
                "state": ph.state,
                "completed": ph.completed,
                "t_start": ph.t_start,
                "duration_s": ph.duration,
                "assist_from": ph.assist_from,
            }
            for ph in tr.phases
        ]
        return TrialRecord(result, tr.t_start, list(self.trial_events), phases, signals, score)


def _assistance(
    signals: dict[str, NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.bool_], float]:
    """|applied torque| while the automaton was in a movement state, the ticks assistance was
    engaged, and the sample period."""
    applied = (
        np.abs(signals["tau_applied"][signals["state"] > 0]) if signals["t"].size else np.zeros(0)
    )
    engaged = signals["assist"] > 0.5
    dt = float(np.median(np.diff(signals["t"]))) if signals["t"].size > 1 else 1e-3
    return applied, engaged, dt
