"""The one closed loop of the code base: it plays a whole protocol on a simulated device.

Per control period: read the sensors from the :class:`~backend.sim.plant.Plant` -> safety checks ->
controller -> safety limit -> apply -> advance the plant (architecture.md, "Data flow"). The
service's session runtime drives this same loop through :class:`LoopHooks` (pacing, a stop /
e-stop flag, a sample sink, events and trial results as they happen).

Public entry point: :func:`run_protocol`.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from array import array
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.controller.automaton import (
    AutomatonOutput,
    AutomatonParams,
    PhaseSpec,
    TaskAutomaton,
)
from backend.controller.errors import require_nonnegative, require_positive
from backend.controller.fasf import (
    FASFParams,
    arat_qom_level,
    arat_time_level,
    functional_ability,
    ranked_level,
)
from backend.controller.fasf_aan import FasfAanController, FasfAanParams
from backend.controller.motion_trend import MotionTrendController, MotionTrendParams
from backend.safety import SafetyEnvelope, SafetyLimits, SafetyStop
from backend.sim import cohort
from backend.sim.actuators import FaultInjector
from backend.sim.patient import EE_MODES, VirtualPatient
from backend.sim.plant import EndEffectorPlant, ExoskeletonPlant
from backend.sim.tasks import (
    ALL_TASKS,
    EXO_TASKS,
    QOM_TIME_BASES,
    CircleTask,
    ExoTask,
    exo_task,
)

CONTROLLERS = ("fasf_aan", "ranked", "motion_trend", "passive", "none")
EXO_CONTROLLERS = ("fasf_aan", "ranked", "passive", "none")
EE_CONTROLLERS = ("motion_trend", "passive", "none")
CONTROLLER_VERSION = "1"
EXO_DEVICE_LIMIT_NM = 10.0
EE_DEVICE_LIMIT_N = 40.0
EXO_RANGE_TOLERANCE = math.radians(2.0)
STATE_CODE = {f"Q{i}": i for i in range(7)}
REST_KP = 8.0  # Nm/rad, the device's return to the start pose between trials
REST_KD = 2.0  # Nm s/rad
REST_SETTLE_S = (
    1.0  # the last second of the rest the device is idle, so the next trial starts clean
)


class ProtocolError(ValueError):
    """A protocol request that cannot be played (unknown task, controller or parameter)."""


class StopFlag:
    """Set from another thread to stop the loop, read every tick: ``"stop"``, ``"estop"``, or
    ``"protective"`` (a protective stop asked for by the caller, e.g. its writer fell behind)."""

    __slots__ = ("kind", "reason", "who")

    def __init__(self) -> None:
        self.kind: str | None = None
        self.who = "operator"
        self.reason = ""

    def stop(self) -> None:
        if self.kind != "estop":
            self.kind = "stop"

    def estop(self, who: str = "operator") -> None:
        self.kind = "estop"
        self.who = who

    def protective(self, reason: str) -> None:
        if self.kind is None:
            self.kind = "protective"
            self.reason = reason

    def clear_protective(self) -> None:
        """Forget a protective request once the operator has resumed (stop and e-stop stay)."""
        if self.kind == "protective":
            self.kind = None
            self.reason = ""


#: receives a trial's (or lap's) new samples, by trial or lap number; False if it cannot keep up
Sink = Callable[[int, dict[str, NDArray[np.float64]]], bool]


@dataclass
class LoopHooks:
    """How the caller takes part in the loop; every hook is optional.

    - ``pace(t)``: called every control period with the simulated time (s); may sleep to follow
      the wall clock. ``None``: as fast as possible.
    - ``stop``: a :class:`StopFlag`, checked every period.
    - ``sink(trial_index, block)``: receives about every ``sink_period_s`` the new samples of the
      trial in progress as numpy arrays; returning False (e.g. a full queue) is a protective stop.
    - ``on_event(event_dict)``, ``on_trial(trial)``, ``on_lap(lap)``: as they happen.
    - ``on_progress(done, total)``: trials or laps finished.
    - ``on_protective_stop(reason)``: after a protective stop the device holds (zero assistance,
      simulated time stands still) and the loop calls this from its own thread; it may block
      until the operator decides and returns True to go on (the stop is cleared) or False to end.
      Without it a protective stop ends the protocol. An emergency stop always ends it.
    """

    pace: Callable[[float], None] | None = None
    stop: StopFlag | None = None
    sink: Sink | None = None
    sink_period_s: float = 0.1
    on_event: Callable[[dict[str, Any]], None] | None = None
    on_trial: Callable[[TrialRecord], None] | None = None
    on_lap: Callable[[LapRecord], None] | None = None
    on_progress: Callable[[int, int], None] | None = None
    on_protective_stop: Callable[[str], bool] | None = None
    tick_budget_s: float | None = None


#: the per-trial results (the stored and exported names), in order
RESULT_FIELDS = (
    "kind",
    "completed",
    "completion_time_s",
    "q_rms",
    "theta_t",
    "theta_p",
    "fa",
    "time_level",
    "qom_level",
    "ranked_level",
    "tau_aan_nm",
    "mean_torque_nm",
    "peak_torque_nm",
    "torque_pct",
    "mean_torque_trial_nm",
    "assisted_time_s",
)


@dataclass
class TrialRecord:
    """One trial's result (names as the API's)."""

    index: int
    kind: str
    completed: bool
    completion_time_s: float
    q_rms: float
    theta_t: float
    theta_p: float
    fa: float
    time_level: int
    qom_level: int
    ranked_level: int
    tau_aan_nm: float | None
    mean_torque_nm: float | None
    peak_torque_nm: float | None
    torque_pct: float | None
    mean_torque_trial_nm: float | None
    assisted_time_s: float
    t_start: float
    events: list[dict[str, Any]] = field(default_factory=list)
    phases: list[dict[str, Any]] = field(default_factory=list)
    signals: dict[str, NDArray[np.float64]] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "signals"}


@dataclass
class LapRecord:
    """One lap of circle tracking: mean-norm metrics (mm, N) and the paper's mean-squared ones."""

    index: int
    mode: str
    duration_s: float
    completed: bool
    mae_mm: float
    anaf_n: float
    ataf_n: float
    mean_k_ani: float
    mean_k_ati: float
    mse_mm2: float
    anaf_sq_n2: float
    ataf_sq_n2: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class ProtocolResult:
    """The outcome of :func:`run_protocol`."""

    task: str
    device: str
    patient_id: str
    controller: str
    params: dict[str, Any]
    seed: int
    status: str  # completed | stopped | e_stopped | protective_stop
    stop_reason: str | None
    provenance: dict[str, Any]
    trials: list[TrialRecord] = field(default_factory=list)
    laps: list[LapRecord] = field(default_factory=list)
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "device": self.device,
            "patient_id": self.patient_id,
            "controller": self.controller,
            "params": self.params,
            "seed": self.seed,
            "status": self.status,
            "stop_reason": self.stop_reason,
            "provenance": self.provenance,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "trials": [t.to_dict() for t in self.trials],
            "laps": [lap.to_dict() for lap in self.laps],
        }


# ---------------------------------------------------------------------------------------------
# parameters

EXO_PARAM_DEFAULTS: dict[str, Any] = {
    "tau0": 3.5,
    "k": 1.0,
    "onset": "auto",
    "t_healthy": 5.0,
    "t_limit": 120.0,
    "q_healthy": 0.1,
    "q_limit": 1.0,
    "n_levels": 4,
    "range_of_motion": None,
    "beta": None,
    "hard_limit_factor": 2.0,
    "friction_feedforward": True,
    "rest_s": 3.0,
    "passive_kp": 40.0,
    "passive_kd": 4.0,
    "actuator_gain": 1.0,
    "qom_time_base": "absolute",
    "torque_noise_nm": 0.02,
    "angle_noise_rad": 0.0005,
}
EE_PARAM_DEFAULTS: dict[str, Any] = {
    **{f.name: f.default for f in fields(MotionTrendParams)},
    "force_limit_n": EE_DEVICE_LIMIT_N,
    "lap_modes": None,
    "lap_time_limit_s": 60.0,
    "passive_stiffness_n_per_m": 300.0,
    "passive_speed_mps": 0.1,
    "force_noise_n": 0.1,
    "t_healthy": 5.0,
    "t_limit": 120.0,
    "q_healthy": 0.1,
    "q_limit": 1.0,
    "n_levels": 4,
}


def resolve_params(task: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """Defaults filled in; unknown keys refused with a message naming the known ones."""
    defaults = EE_PARAM_DEFAULTS if task == "circle_tracking" else EXO_PARAM_DEFAULTS
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise ProtocolError(
            f"unknown parameter(s) for {task}: {', '.join(unknown)}; known: "
            f"{', '.join(sorted(defaults))}"
        )
    out = dict(defaults)
    out.update(overrides)
    return out


TRIALS_RANGE = (1, 100)


def default_trials(task: str) -> int:
    """The papers' protocols: T1 + 9 trials (seed 1); six laps of the circle (seed 2, 4.1)."""
    return 6 if task == "circle_tracking" else 10


def check_protocol(
    task: str, controller: str, trials: int | None, params: dict[str, Any]
) -> tuple[int, dict[str, Any]]:
    """Validate a protocol request without running it: (trials, params with defaults).

    Raises :class:`ProtocolError` with a message naming the bad setting; values outside their
    range are refused, never clamped.
    """
    if task not in ALL_TASKS:
        raise ProtocolError(f"unknown task {task!r}; expected one of {', '.join(ALL_TASKS)}")
    if controller not in CONTROLLERS:
        raise ProtocolError(
            f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}"
        )
    allowed = EE_CONTROLLERS if task == "circle_tracking" else EXO_CONTROLLERS
    if controller not in allowed:
        raise ProtocolError(
            f"controller {controller!r} does not run {task}; use one of {', '.join(allowed)}"
        )
    if trials is None:
        trials = default_trials(task)
    lo, hi = TRIALS_RANGE
    if isinstance(trials, bool) or not isinstance(trials, int) or not lo <= trials <= hi:
        raise ProtocolError(f"trials must be an integer from {lo} to {hi}, got {trials!r}")
    p = resolve_params(task, params)
    try:
        if task == "circle_tracking":
            MotionTrendParams(**{f.name: p[f.name] for f in fields(MotionTrendParams)})
            limit = float(p["force_limit_n"])
            if not (math.isfinite(limit) and 0.0 < limit <= EE_DEVICE_LIMIT_N):
                raise ProtocolError(f"force_limit_n must be in (0, {EE_DEVICE_LIMIT_N}] N")
            modes = p["lap_modes"]
            if modes is not None and (not modes or any(m not in EE_MODES for m in modes)):
                raise ProtocolError(f"lap_modes must be a list of {', '.join(EE_MODES)}")
            _fasf_params(p)  # a lap is scored like a trial (time and movement quality)
            for name in ("lap_time_limit_s", "passive_stiffness_n_per_m", "passive_speed_mps"):
                require_positive(name, p[name], error=ProtocolError)
            require_nonnegative("force_noise_n", p["force_noise_n"], error=ProtocolError)
        else:
            tau0 = float(p["tau0"])
            if not (math.isfinite(tau0) and 0.0 < tau0 <= EXO_DEVICE_LIMIT_NM):
                raise ProtocolError(f"tau0 must be in (0, {EXO_DEVICE_LIMIT_NM}] Nm, got {tau0!r}")
            if p["qom_time_base"] not in QOM_TIME_BASES:
                raise ProtocolError(f"qom_time_base must be one of {', '.join(QOM_TIME_BASES)}")
            exo_task(task, p["range_of_motion"])
            beta = tuple(float(b) for b in p["beta"]) if p["beta"] is not None else None
            FasfAanParams(
                tau0=tau0,
                k=float(p["k"]),
                fasf=_fasf_params(p),
                automaton=AutomatonParams(
                    range_of_motion=p["range_of_motion"],
                    beta=beta,
                    hard_limit_factor=float(p["hard_limit_factor"]),
                    onset=p["onset"],
                    ntrials=trials,
                    rest_s=float(p["rest_s"]),
                ),
            )
            TaskAutomaton(task, AutomatonParams(beta=beta))
            for name in ("actuator_gain", "passive_kp", "passive_kd"):
                require_positive(name, p[name], error=ProtocolError)
            for name in ("torque_noise_nm", "angle_noise_rad"):
                require_nonnegative(name, p[name], error=ProtocolError)
    except ProtocolError:
        raise
    except (ValueError, TypeError) as exc:
        raise ProtocolError(str(exc)) from exc
    return trials, p


def exo_time_bound_s(
    trials: int, phases: tuple[PhaseSpec, ...], hard_limit_factor: float, rest_s: float
) -> float:
    """The simulated time after which the exoskeleton loop ends a protocol whatever happens:
    every phase at twice its hard limit (``hard_limit_factor * beta``), the rest, and 5 s."""
    return trials * (sum(2.0 * ph.beta for ph in phases) * hard_limit_factor + rest_s + 5.0)


#: the signals each loop records, a row a control period (stored as float64 columns)
EXO_SIGNALS = (
    "t",
    "q",
    "qd",
    "tau_ref",
    "tau_applied",
    "tau_patient",
    "state",
    "assist",
    "q_shoulder",
    "q_elbow",
)
EE_SIGNALS = (
    "t",
    "x",
    "y",
    "z",
    "d",
    "f_an",
    "f_at",
    "k_ani",
    "k_ati",
    "fh_x",
    "fh_y",
    "fh_z",
    "f_ha",
    "f_ht",
    "f_htd",
)


def session_time_bound_s(task: str, trials: int, p: dict[str, Any]) -> float:
    """The longest a checked protocol can run in simulated time (the loops stop there)."""
    if task == "circle_tracking":
        return trials * float(p["lap_time_limit_s"])
    beta = tuple(float(b) for b in p["beta"]) if p["beta"] is not None else None
    phases = TaskAutomaton(task, AutomatonParams(beta=beta)).phases
    return exo_time_bound_s(trials, phases, float(p["hard_limit_factor"]), float(p["rest_s"]))


def session_bytes_bound(task: str, trials: int, p: dict[str, Any]) -> int:
    """The most signal data (bytes, uncompressed) a checked protocol can store."""
    if task == "circle_tracking":
        rows_per_s, width = 1.0 / float(p["period"]), len(EE_SIGNALS)
    else:
        rows_per_s, width = 1000.0, len(EXO_SIGNALS)  # the exoskeleton's 1 ms tick
    return math.ceil(session_time_bound_s(task, trials, p) * rows_per_s * width * 8)


def params_hash(params: dict[str, Any]) -> str:
    blob = json.dumps(params, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def _provenance(
    controller: str, params: dict[str, Any], model_version: str, seed: int, patient: VirtualPatient
) -> dict[str, Any]:
    """What produced a result, so that any trial can be re-run offline and compared."""
    return {
        "controller": controller,
        "controller_version": CONTROLLER_VERSION,
        "params_hash": params_hash(params),
        "sim_model_version": model_version,
        "seed": seed,
        "patient": patient.to_dict(),
    }


def _resolve_patient(patient: VirtualPatient | str) -> VirtualPatient:
    if isinstance(patient, VirtualPatient):
        return patient
    try:
        return cohort.by_id(patient)
    except KeyError as exc:
        raise ProtocolError(str(exc.args[0])) from exc


# ---------------------------------------------------------------------------------------------
# controllers of the exoskeleton protocol (FASF-AAN and ranked come from backend.controller)


class _ExoController:
    """What the exoskeleton loop needs of a controller."""

    automaton: TaskAutomaton
    tau_aan: float

    def step(
        self, t: float, qs: float, qe: float, qd: float
    ) -> tuple[float, float, AutomatonOutput]:
        raise NotImplementedError

    def end_trial(self, score: Any) -> None:
        raise NotImplementedError


class _FasfAdapter(_ExoController):
    def __init__(self, task: str, params: FasfAanParams) -> None:
        self.inner = FasfAanController(task, params)
        self.automaton = self.inner.automaton
        self.tau_aan = self.inner.tau_aan

    def step(
        self, t: float, qs: float, qe: float, qd: float
    ) -> tuple[float, float, AutomatonOutput]:
        c = self.inner.step(t, qs, qe, qd)
        return c.tau_ref_shoulder, c.tau_ref_elbow, c.automaton

    def end_trial(self, score: Any) -> None:
        self.tau_aan = self.inner.end_trial(score)


class _PassiveController(_ExoController):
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

    def end_trial(self, score: Any) -> None:
        self.automaton.set_fa(score.fa)


class _NoController(_ExoController):
    def __init__(self, task: str, automaton: AutomatonParams) -> None:
        self.automaton = TaskAutomaton(task, automaton)
        self.tau_aan = 0.0

    def step(
        self, t: float, qs: float, qe: float, qd: float
    ) -> tuple[float, float, AutomatonOutput]:
        q = qs if self.automaton.joint == "shoulder" else qe
        return 0.0, 0.0, self.automaton.update(t, q)

    def end_trial(self, score: Any) -> None:
        self.automaton.set_fa(score.fa)


# ---------------------------------------------------------------------------------------------


def _event_dict(ev: Any) -> dict[str, Any]:
    return {
        "t": ev.t,
        "from_state": ev.from_state,
        "to_state": ev.to_state,
        "eps": ev.eps,
        "trial": ev.trial,
    }


def _hold(
    stop: SafetyStop | None,
    env: SafetyEnvelope,
    flag: StopFlag | None,
    hooks: LoopHooks,
    t: float,
) -> SafetyStop | None:
    """A protective stop holds the device while the caller decides (``on_protective_stop``):
    resuming clears it, anything else keeps it and ends the loop. An emergency stop asked for
    during the hold is latched over the protective one."""
    if stop is None or stop.emergency or hooks.on_protective_stop is None:
        return stop
    go_on = hooks.on_protective_stop(f"{stop.kind.value}: {stop.message}")
    if flag is not None and flag.kind == "estop":
        return env.emergency_stop(t, flag.who)
    if not go_on or (flag is not None and flag.kind == "stop"):
        return stop
    env.reset()
    if flag is not None:
        flag.clear_protective()
    return None


def _stop_status(stop: SafetyStop | None, flag: StopFlag | None) -> tuple[str, str | None]:
    if stop is not None:
        if stop.emergency:
            return "e_stopped", stop.message
        return "protective_stop", f"{stop.kind.value}: {stop.message}"
    if flag is not None and flag.kind == "stop":
        return "stopped", "stopped by operator"
    return "completed", None


def run_protocol(
    task: str,
    patient: VirtualPatient | str,
    controller: str,
    trials: int | None = None,
    seed: int = 0,
    *,
    hooks: LoopHooks | None = None,
    faults: FaultInjector | None = None,
    **params: Any,
) -> ProtocolResult:
    """Play a whole protocol headless, as fast as the machine allows (or paced by ``hooks``).

    Parameters
    ----------
    task : ``pick_and_place`` | ``table_to_mouth`` | ``circle_tracking``
    patient : a :class:`VirtualPatient` or a cohort id (``"P07"``, ``"S01"``, ``"H00"``)
    controller : ``fasf_aan`` | ``ranked`` | ``motion_trend`` | ``passive`` | ``none``
    trials : int, optional
        Exoskeleton: trials including the unassisted evaluation trial (default 10: T1 + 9).
        Circle tracking: laps (default 6: 2 active, 2 poor, 2 slacking).
    seed : int
        Seeds sensor noise and the patient: the same seed gives identical results.
    hooks : LoopHooks
        Pacing, stop flag, sample sink, callbacks.
    faults : FaultInjector
        Sensor faults to inject.
    **params
        Controller and protocol parameters (``tau0``, ``k``, ``onset``, ``t_healthy``...); defaults
        fill what is absent; unknown names raise :class:`ProtocolError`.
    """
    trials, full = check_protocol(task, controller, trials, params)
    vp = _resolve_patient(patient)
    hooks = hooks or LoopHooks()
    try:
        if task in EXO_TASKS:
            return _run_exo(task, vp, controller, trials, seed, full, hooks, faults)
        return _run_circle(vp, controller, trials, seed, full, hooks, faults)
    except ValueError as exc:
        if isinstance(exc, ProtocolError):
            raise
        raise ProtocolError(str(exc)) from exc


def _fasf_params(p: dict[str, Any]) -> FASFParams:
    return FASFParams(
        t_healthy=float(p["t_healthy"]),
        t_limit=float(p["t_limit"]),
        q_healthy=float(p["q_healthy"]),
        q_limit=float(p["q_limit"]),
        n_levels=int(p["n_levels"]),
    )


def _score(fasf: FASFParams, t: float, q_rms: float, completed: bool) -> dict[str, Any]:
    s = functional_ability(t, q_rms, fasf, completed=completed)
    return {
        "score": s,
        "q_rms": q_rms,
        "theta_t": s.theta_t,
        "theta_p": s.theta_p,
        "fa": s.fa,
        "time_level": arat_time_level(s.t),
        "qom_level": arat_qom_level(q_rms),
        "ranked_level": ranked_level(s.fa),
    }


def _run_exo(
    task_name: str,
    vp: VirtualPatient,
    controller: str,
    trials: int,
    seed: int,
    p: dict[str, Any],
    hooks: LoopHooks,
    faults: FaultInjector | None,
) -> ProtocolResult:
    wall0 = time.perf_counter()
    task = exo_task(task_name, p["range_of_motion"])
    beta = tuple(float(b) for b in p["beta"]) if p["beta"] is not None else None
    tau0 = float(p["tau0"])
    if not (math.isfinite(tau0) and 0.0 < tau0 <= EXO_DEVICE_LIMIT_NM):
        raise ProtocolError(f"tau0 must be in (0, {EXO_DEVICE_LIMIT_NM}] Nm, got {tau0!r}")
    fasf = _fasf_params(p)
    time_base = p["qom_time_base"]
    if time_base not in QOM_TIME_BASES:
        raise ProtocolError(
            f"qom_time_base must be one of {', '.join(QOM_TIME_BASES)}, got {time_base!r}"
        )
    evaluation = controller in ("fasf_aan", "ranked")
    autom = AutomatonParams(
        range_of_motion=task.range_of_motion,
        beta=beta,
        hard_limit_factor=float(p["hard_limit_factor"]),
        onset="immediate" if controller == "passive" else p["onset"],
        ntrials=trials,
        evaluation_trial=evaluation or controller == "none",
        rest_s=float(p["rest_s"]),
    )
    plant = ExoskeletonPlant(
        vp,
        task.joint,
        seed=seed,
        actuator_gain=float(p["actuator_gain"]),
        torque_noise_nm=float(p["torque_noise_nm"]),
        angle_noise_rad=float(p["angle_noise_rad"]),
        faults=faults,
    )
    plant.tau0 = tau0
    i = plant.task_index
    dof_i = plant._dof[i]
    ctrl: _ExoController
    if controller in ("fasf_aan", "ranked"):
        ctrl = _FasfAdapter(
            task_name,
            FasfAanParams(
                tau0=tau0,
                k=float(p["k"]),
                method="ranked" if controller == "ranked" else "fasf",
                friction_feedforward=bool(p["friction_feedforward"]),
                fasf=fasf,
                automaton=autom,
            ),
        )
    elif controller == "passive":
        ctrl = _PassiveController(
            task,
            autom,
            float(p["passive_kp"]),
            float(p["passive_kd"]),
            2.0,
            lambda: float(plant.data.qfrc_bias[dof_i]),
        )
    else:
        ctrl = _NoController(task_name, autom)
    limits = SafetyLimits(
        command_limit=tau0,
        device_limit=EXO_DEVICE_LIMIT_NM,
        # the mechanical stops (the elbow's lower one is the table) plus 2 deg of compliance
        position_ranges=tuple(
            (lo - EXO_RANGE_TOLERANCE, hi + EXO_RANGE_TOLERANCE) for lo, hi in plant.ranges
        ),
        max_speed=6.0,
        max_effort=EXO_DEVICE_LIMIT_NM * 1.3,
        effort_sensor_range=50.0,
        stale_after=0.02,
        frozen_ticks=50 if p["torque_noise_nm"] > 0 else 0,
        tick_budget=hooks.tick_budget_s or 1.0,
    )
    env = SafetyEnvelope(limits)
    provenance = _provenance(controller, p, plant.model_version, seed, vp)
    result = ProtocolResult(
        task_name, "exoskeleton", vp.id, controller, p, seed, "completed", None, provenance
    )

    dt = plant.dt
    max_t = exo_time_bound_s(trials, ctrl.automaton.phases, autom.hard_limit_factor, autom.rest_s)
    flag = hooks.stop
    pace = hooks.pace
    sink = hooks.sink
    sink_every = max(1, round(hooks.sink_period_s / dt))
    tick_budget = hooks.tick_budget_s

    # per-trial buffers (array('d') costs 8 bytes a sample)
    samples = _SampleRows(EXO_SIGNALS)
    phase_q: list[array[float]] = []
    trial_events: list[dict[str, Any]] = []
    trial_index = 0
    tau_for_trial = 0.0
    state_code = 0
    assist_now = False

    human = plant.human
    q_rest = plant.measure().q[i]
    stop: SafetyStop | None = None
    # the hot loop: bound methods and locals (this runs 1000 times a simulated second)
    measure, check, limit = plant.measure, env.check, env.limit
    ctrl_step, apply, advance = ctrl.step, plant.apply, plant.advance
    rest_until = autom.rest_s - REST_SETTLE_S
    assisting = controller != "none"
    while True:
        tick_start = time.perf_counter() if tick_budget else 0.0
        meas = measure()
        t = meas.t
        if flag is not None and flag.kind is not None:
            if flag.kind == "estop":
                stop = env.emergency_stop(t, flag.who)
            elif flag.kind == "protective":
                stop = env.protective_stop(t, flag.reason)
        stop = check(t, meas.stamp, meas.q, meas.qd, meas.tau) or stop
        q = meas.q
        qd_task = meas.qd[i]
        if stop is None:
            try:
                ref_s, ref_e, out = ctrl_step(t, q[0], q[1], qd_task)
            except ValueError as exc:  # a controller refusing its input is a protective stop
                stop = env.protective_stop(t, f"controller: {exc}")
                ref_s = ref_e = 0.0
                out = None
        else:
            ref_s = ref_e = 0.0
            out = None
        if (
            out is not None
            and out.state == "Q0"
            and out.trial >= 1
            and out.time_in_state < rest_until
        ):
            # between trials the device brings the arm back to the start pose (not assistance;
            # the envelope limits it like any command)
            back = REST_KP * (q_rest - q[i]) - REST_KD * qd_task
            ref_s, ref_e = (back, 0.0) if i == 0 else (0.0, back)
        cmd = limit(t, (ref_s, ref_e), q)
        apply(cmd)
        plant.assistance_hint = cmd[i]
        advance(dt)
        if out is not None:
            state_code = STATE_CODE[out.state]
            assist_now = out.assist and assisting
            for ev in out.events:
                d_ev = _event_dict(ev)
                trial_events.append(d_ev)
                if ev.from_state == "Q0" and ev.to_state != "Q6":  # a trial starts
                    trial_index = ev.trial
                    human.start_trial(trial_index)
                    tau_for_trial = (
                        0.0 if (autom.evaluation_trial and trial_index == 1) else ctrl.tau_aan
                    )
                    d_ev["tau_aan_nm"] = tau_for_trial
                    samples.reset()
                    phase_q = []
                    trial_events = [d_ev]
                if hooks.on_event:
                    hooks.on_event(d_ev)
                if ev.to_state not in ("Q0", "Q6") and ev.to_state != ev.from_state:
                    spec = out.phase
                    assert spec is not None
                    human.cue(
                        t,
                        q[i],
                        spec.direction,
                        spec.range_fraction * task.range_of_motion,
                        task.range_of_motion,
                    )
                    phase_q.append(array("d"))
                elif ev.to_state == "Q0":
                    human.rest()
            if out.phase is not None and phase_q:
                phase_q[-1].append(q[i])
        if trial_index:
            samples.add(
                (
                    t,
                    q[i],
                    qd_task,
                    cmd[i],
                    plant.applied[i],
                    plant.human_torque,
                    state_code,
                    1.0 if assist_now else 0.0,
                    q[0],
                    q[1],
                )
            )
            if (
                sink is not None
                and samples.unsent >= sink_every
                and not samples.send(sink, trial_index)
            ):
                stop = env.protective_stop(t, "the sample writer fell behind (queue full)")
        if out is not None and out.trial_completed is not None:
            samples.send(sink, trial_index)
            rec = _exo_trial_record(
                out,
                task,
                fasf,
                samples.columns(),
                phase_q,
                trial_events,
                tau_for_trial,
                tau0,
                autom,
                time_base,
            )
            ctrl.end_trial(rec.pop_score())
            result.trials.append(rec)
            if hooks.on_trial:
                hooks.on_trial(rec)
            if hooks.on_progress:
                hooks.on_progress(len(result.trials), trials)
        if pace is not None:
            pace(t)
        if tick_budget:
            stop = env.report_tick(t, time.perf_counter() - tick_start) or stop
        stop = _hold(stop, env, flag, hooks, t)
        if (out is not None and out.done) or stop is not None:
            break
        if flag is not None and flag.kind == "stop":
            break
        if t > max_t:
            stop = env.protective_stop(t, "the protocol ran past its time limit")
            break
    samples.send(sink, trial_index)
    result.status, result.stop_reason = _stop_status(stop, flag)
    result.sim_time_s = plant.t
    result.wall_time_s = time.perf_counter() - wall0
    return result


class _SampleRows:
    """A trial's (or lap's) samples: one interleaved row a tick, a column per name (one call to
    ``extend`` a tick instead of one ``append`` per signal), and how many the sink has had."""

    __slots__ = ("_rows", "_sent", "names", "width")

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = names
        self.width = len(names)
        self.reset()

    def reset(self) -> None:
        self._rows: array[float] = array("d")
        self._sent = 0

    def add(self, row: tuple[float, ...]) -> None:
        self._rows.extend(row)

    @property
    def unsent(self) -> int:
        """Rows the sink has not had yet."""
        return len(self._rows) // self.width - self._sent

    def columns(self, start: int = 0) -> dict[str, NDArray[np.float64]]:
        """The signals from row ``start`` on, a contiguous copy per name."""
        table = np.frombuffer(self._rows, dtype=np.float64).reshape(-1, self.width)[start:]
        return {n: table[:, k].copy() for k, n in enumerate(self.names)}

    def send(self, sink: Sink | None, key: int) -> bool:
        """Give the sink the rows it has not had (under ``key``); False if it refused them."""
        if sink is None or self.unsent == 0:
            return True
        block = self.columns(self._sent)
        self._sent = len(self._rows) // self.width
        return bool(sink(key, block))


class _ExoTrial(TrialRecord):
    _score: Any = None

    def pop_score(self) -> Any:
        s = self._score
        self._score = None
        return s


def _exo_trial_record(
    out: AutomatonOutput,
    task: ExoTask,
    fasf: FASFParams,
    signals: dict[str, NDArray[np.float64]],
    phase_q: list[array[float]],
    events: list[dict[str, Any]],
    tau_for_trial: float,
    tau0: float,
    autom: AutomatonParams,
    time_base: str,
) -> _ExoTrial:
    tr = out.trial_completed
    assert tr is not None
    phases_q = [np.frombuffer(a, dtype=np.float64).copy() for a in phase_q]
    q0 = float(phases_q[0][0]) if phases_q and phases_q[0].size else float(signals["q"][0])
    q_rms = task.q_rms(phases_q, q0, time_base=time_base)
    sc = _score(fasf, tr.time, q_rms, tr.completed)
    applied = (
        np.abs(signals["tau_applied"][signals["state"] > 0]) if signals["t"].size else np.zeros(0)
    )
    engaged = signals["assist"] > 0.5
    dt = float(np.median(np.diff(signals["t"]))) if signals["t"].size > 1 else 1e-3
    mean_engaged = float(np.mean(np.abs(signals["tau_applied"][engaged]))) if engaged.any() else 0.0
    evaluation = autom.evaluation_trial and tr.trial == 1
    rec = _ExoTrial(
        index=tr.trial,
        kind="evaluation"
        if (evaluation or (tau_for_trial == 0.0 and not engaged.any()))
        else "assisted",
        completed=tr.completed,
        completion_time_s=tr.time,
        q_rms=q_rms,
        theta_t=sc["theta_t"],
        theta_p=sc["theta_p"],
        fa=sc["fa"],
        time_level=sc["time_level"],
        qom_level=sc["qom_level"],
        ranked_level=sc["ranked_level"],
        tau_aan_nm=tau_for_trial,
        mean_torque_nm=mean_engaged,
        peak_torque_nm=float(applied.max()) if applied.size else 0.0,
        torque_pct=100.0 * mean_engaged / tau0,
        mean_torque_trial_nm=float(applied.mean()) if applied.size else 0.0,
        assisted_time_s=float(engaged.sum()) * dt,
        t_start=tr.t_start,
        events=list(events),
        phases=[
            {
                "state": ph.state,
                "completed": ph.completed,
                "t_start": ph.t_start,
                "duration_s": ph.duration,
                "assist_from": ph.assist_from,
            }
            for ph in tr.phases
        ],
        signals=signals,
    )
    rec._score = sc["score"]
    return rec


def _run_circle(
    vp: VirtualPatient,
    controller: str,
    laps: int,
    seed: int,
    p: dict[str, Any],
    hooks: LoopHooks,
    faults: FaultInjector | None,
) -> ProtocolResult:
    wall0 = time.perf_counter()
    modes = tuple(p["lap_modes"]) if p["lap_modes"] is not None else CircleTask().lap_modes
    if laps != len(modes):
        modes = (
            tuple(modes[k % len(modes)] for k in range(laps)) if laps > len(modes) else modes[:laps]
        )
    task = CircleTask(lap_modes=modes, lap_time_limit_s=float(p["lap_time_limit_s"]))
    mt_params = MotionTrendParams(**{f.name: p[f.name] for f in fields(MotionTrendParams)})
    force_limit = float(p["force_limit_n"])
    if not (math.isfinite(force_limit) and 0.0 < force_limit <= EE_DEVICE_LIMIT_N):
        raise ProtocolError(f"force_limit_n must be in (0, {EE_DEVICE_LIMIT_N}] N")
    plant = EndEffectorPlant(
        vp,
        task.center,
        task.radius,
        seed=seed,
        control_period=mt_params.period,
        force_noise_n=float(p["force_noise_n"]),
        faults=faults,
    )
    traj = task.trajectory()
    mt = MotionTrendController(traj, mt_params) if controller == "motion_trend" else None
    fasf = _fasf_params(p)
    cx, cy, cz = task.center
    limits = SafetyLimits(
        command_limit=force_limit,
        device_limit=EE_DEVICE_LIMIT_N,
        position_ranges=((cx - 0.4, cx + 0.4), (cy - 0.4, cy + 0.4), (cz - 0.3, cz + 0.3)),
        fade_margin=0.02,
        max_speed=1.0,
        max_effort=60.0,
        effort_sensor_range=200.0,
        stale_after=0.05,
        frozen_ticks=100 if p["force_noise_n"] > 0 else 0,
        tick_budget=hooks.tick_budget_s or 1.0,
        vector=True,
    )
    env = SafetyEnvelope(limits)
    provenance = _provenance(controller, p, plant.model_version, seed, vp)
    result = ProtocolResult(
        "circle_tracking", "end_effector", vp.id, controller, p, seed, "completed", None, provenance
    )
    dt = mt_params.period
    flag, pace, sink = hooks.stop, hooks.pace, hooks.sink
    sink_every = max(1, round(hooks.sink_period_s / dt))
    lap = 0
    plant.human.set_mode(modes[0])
    angle0 = math.atan2(plant.hand_position()[1] - cy, plant.hand_position()[0] - cx)
    prev_angle = angle0
    travelled = 0.0
    lap_start = 0.0
    samples = _SampleRows(EE_SIGNALS)  # a row a control period
    stop: SafetyStop | None = None
    ref_angle = angle0
    while lap < laps:
        meas = plant.measure()
        t = meas.t
        if flag is not None and flag.kind is not None:
            if flag.kind == "estop":
                stop = env.emergency_stop(t, flag.who)
            elif flag.kind == "protective":
                stop = env.protective_stop(t, flag.reason)
        stop = env.check(t, meas.stamp, meas.p, meas.v, meas.f_h) or stop
        f_an = f_at = (0.0, 0.0, 0.0)
        k_ani = k_ati = f_ha = f_ht = f_htd = 0.0
        if stop is None:
            try:
                if mt is not None:
                    an, at, diag = mt.step(meas.p, meas.f_h, dt)
                    f_an, f_at = tuple(an.tolist()), tuple(at.tolist())
                    k_ani, k_ati = diag.K_ani, diag.K_ati
                    f_ha, f_ht, f_htd = diag.F_ha, diag.F_ht, diag.F_htd
                elif controller == "passive":
                    ref_angle += float(p["passive_speed_mps"]) / task.radius * dt
                    target = (
                        cx + task.radius * math.cos(ref_angle),
                        cy + task.radius * math.sin(ref_angle),
                        cz,
                    )
                    kk = float(p["passive_stiffness_n_per_m"])
                    f_at = (
                        kk * (target[0] - meas.p[0]),
                        kk * (target[1] - meas.p[1]),
                        kk * (target[2] - meas.p[2]),
                    )
            except ValueError as exc:
                stop = env.protective_stop(t, f"controller: {exc}")
        total = (f_an[0] + f_at[0], f_an[1] + f_at[1], f_an[2] + f_at[2])
        cmd = env.limit(t, total, meas.p)
        norm_total = math.sqrt(sum(c * c for c in total))
        scale = (math.sqrt(sum(c * c for c in cmd)) / norm_total) if norm_total > 0 else 0.0
        plant.apply(cmd)
        plant.advance(dt)
        pos = plant.hand_position()
        p_n, _ = traj.closest_floats(pos)
        dist = math.dist(p_n, pos)
        row = (
            t,
            pos[0],
            pos[1],
            pos[2],
            dist,
            scale * math.sqrt(sum(c * c for c in f_an)),
            scale * math.sqrt(sum(c * c for c in f_at)),
            k_ani,
            k_ati,
            *meas.f_h,
            f_ha,
            f_ht,
            f_htd,
        )
        samples.add(row)
        if sink is not None and samples.unsent >= sink_every and not samples.send(sink, lap + 1):
            stop = env.protective_stop(t, "the sample writer fell behind (queue full)")
        ang = math.atan2(pos[1] - cy, pos[0] - cx)
        step_ang = (ang - prev_angle + math.pi) % (2 * math.pi) - math.pi
        prev_angle = ang
        travelled += step_ang
        lap_done = travelled >= 2 * math.pi * (lap + 1)
        timed_out = plant.t - lap_start >= task.lap_time_limit_s
        if lap_done or timed_out:
            samples.send(sink, lap + 1)  # the lap's last samples, before its record
            rec_lap, rec_trial = _lap_records(
                lap + 1,
                modes[lap],
                samples.columns(),
                lap_done,
                lap_start,
                plant.t,
                task,
                fasf,
            )
            result.laps.append(rec_lap)
            result.trials.append(rec_trial)
            if hooks.on_lap:
                hooks.on_lap(rec_lap)
            if hooks.on_trial:
                hooks.on_trial(rec_trial)
            lap += 1
            if hooks.on_progress:
                hooks.on_progress(lap, laps)
            if timed_out and not lap_done:
                travelled = 2 * math.pi * lap
            if lap < laps:
                plant.human.set_mode(modes[lap])
            lap_start = plant.t
            samples.reset()
        if pace is not None:
            pace(t)
        stop = _hold(stop, env, flag, hooks, t)
        if stop is not None or (flag is not None and flag.kind == "stop"):
            break
    if lap < laps:  # stopped during a lap: what it recorded so far
        samples.send(sink, lap + 1)
    result.status, result.stop_reason = _stop_status(stop, flag)
    result.sim_time_s = plant.t
    result.wall_time_s = time.perf_counter() - wall0
    return result


def _lap_records(
    index: int,
    mode: str,
    sig: dict[str, NDArray[np.float64]],
    completed: bool,
    t0: float,
    t1: float,
    task: CircleTask,
    fasf: FASFParams,
) -> tuple[LapRecord, TrialRecord]:
    d = sig["d"]
    f_an, f_at = sig["f_an"], sig["f_at"]
    lap = LapRecord(
        index=index,
        mode=mode,
        duration_s=t1 - t0,
        completed=completed,
        mae_mm=float(d.mean() * 1e3),
        anaf_n=float(f_an.mean()),
        ataf_n=float(f_at.mean()),
        mean_k_ani=float(sig["k_ani"].mean()),
        mean_k_ati=float(sig["k_ati"].mean()),
        mse_mm2=float(np.mean((d * 1e3) ** 2)),
        anaf_sq_n2=float(np.mean(f_an**2)),
        ataf_sq_n2=float(np.mean(f_at**2)),
    )
    q_rms = float(np.sqrt(np.mean(d**2)) / task.path_length)  # Cartesian QoM (section 1)
    sc = _score(fasf, t1 - t0, q_rms, completed)
    total = np.sqrt(f_an**2 + f_at**2)
    trial = TrialRecord(
        index=index,
        kind="assisted",
        completed=completed,
        completion_time_s=t1 - t0,
        q_rms=q_rms,
        theta_t=sc["theta_t"],
        theta_p=sc["theta_p"],
        fa=sc["fa"],
        time_level=sc["time_level"],
        qom_level=sc["qom_level"],
        ranked_level=sc["ranked_level"],
        tau_aan_nm=None,
        mean_torque_nm=None,
        peak_torque_nm=None,
        torque_pct=None,
        mean_torque_trial_nm=None,
        assisted_time_s=float(np.count_nonzero(total > 0.0)) * 0.008,
        t_start=t0,
        events=[{"t": t0, "lap": index, "mode": mode}],
        phases=[],
        signals=sig,
    )
    return lap, trial
