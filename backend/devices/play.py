"""Play a protocol by name: the registry's device, its plant, its task and its safety envelope,
run through the one closed loop (``backend.sim.loop.run``).

Public entry points: :func:`check_protocol` (a request checked without running it) and
:func:`run_protocol` (headless, as fast as the machine allows, or paced by hooks).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

from backend.devices.registry import DeviceSpec, device_of_task
from backend.safety import SafetyEnvelope
from backend.sim import cohort
from backend.sim.actuators import FaultInjector
from backend.sim.loop import LoopHooks, run
from backend.sim.patient import VirtualPatient
from backend.sim.results import TrialRecord
from backend.vocabulary.declare import ParamSet, ProtocolError

#: trials (or laps) a session may have
TRIALS_RANGE = (1, 100)


@dataclass(frozen=True)
class Protocol:
    """A checked protocol request: the device, task, controller, trial count and parameters."""

    spec: DeviceSpec
    task: str
    controller: str
    trials: int
    params: ParamSet

    def params_dict(self) -> dict[str, object]:
        return self.params.to_dict()

    @property
    def time_bound_s(self) -> float:
        """The longest this protocol can run in simulated time (the loop stops there)."""
        return self.spec.time_bound_s(self.task, self.trials, self.params)

    @property
    def bytes_bound(self) -> int:
        """The most signal data (bytes, uncompressed) it can store: a row a control period."""
        rows_per_s = 1.0 / self.spec.period_of(self.params)
        return math.ceil(self.time_bound_s * rows_per_s * len(self.spec.signals) * 8)


def check_protocol(
    task: str, controller: str, trials: int | None, params: dict[str, Any]
) -> Protocol:
    """Validate a protocol request without running it. Raises :class:`ProtocolError` naming the
    bad setting; values outside their range are refused, never clamped."""
    spec = device_of_task(task)
    spec.controller(controller)
    if trials is None:
        trials = spec.task(task).default_trials
    lo, hi = TRIALS_RANGE
    if isinstance(trials, bool) or not isinstance(trials, int) or not lo <= trials <= hi:
        raise ProtocolError(f"trials must be an integer from {lo} to {hi}, got {trials!r}")
    return Protocol(spec, task, controller, trials, spec.params.parse(task, params, trials=trials))


def params_hash(params: dict[str, Any]) -> str:
    blob = json.dumps(params, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def provenance(
    proto: Protocol, params: dict[str, Any], seed: int, patient: VirtualPatient
) -> dict[str, Any]:
    """What produced a result, so that any trial can be re-run offline and compared."""
    return {
        "controller": proto.controller,
        "controller_version": proto.spec.controller(proto.controller).version,
        "params_hash": params_hash(params),
        "sim_model_version": proto.spec.model_version,
        "seed": seed,
        "patient": patient.to_dict(),
    }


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
        }


def resolve_patient(patient: VirtualPatient | str) -> VirtualPatient:
    if isinstance(patient, VirtualPatient):
        return patient
    try:
        return cohort.by_id(patient)
    except KeyError as exc:
        raise ProtocolError(str(exc.args[0])) from exc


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
    task : a registered task (``pick_and_place``, ``table_to_mouth``, ``circle_tracking``)
    patient : a :class:`VirtualPatient` or a cohort id (``"P07"``, ``"S01"``, ``"H00"``)
    controller : one of the task's device's controllers
    trials : int, optional
        Trials (exoskeleton: the evaluation trial included; default 10: T1 + 9) or laps
        (circle tracking: default 6, 2 active, 2 poor, 2 slacking).
    seed : int
        Seeds sensor noise and the patient: the same seed gives identical results.
    hooks : LoopHooks
        Pacing, stop flag, sample sink, callbacks.
    faults : FaultInjector
        Sensor faults to inject.
    **params
        The device's protocol parameters (its :class:`ParamSet`); defaults fill what is absent;
        unknown names and values out of bounds raise :class:`ProtocolError`.
    """
    proto = check_protocol(task, controller, trials, params)
    vp = resolve_patient(patient)
    hooks = hooks or LoopHooks()
    wall0 = time.perf_counter()
    spec = proto.spec
    full = proto.params_dict()
    try:
        plant = spec.make_plant(vp, task, proto.params, seed, faults)
        loop_task = spec.make_task(task, controller, proto.trials, proto.params, plant)
        envelope = SafetyEnvelope(spec.safety_limits(plant, proto.params, hooks.tick_budget_s))
    except ValueError as exc:
        if isinstance(exc, ProtocolError):
            raise
        raise ProtocolError(str(exc)) from exc
    in_force = [proto.params]

    def apply_setting(name: str, value: float) -> float:
        """A therapist's change for the trials to come: checked as a new session's setting
        would be, then the envelope's limit and the task follow it (ValueError: refused)."""
        now = in_force[0]
        new = now.changed(task, name, value, trials=proto.trials)
        envelope.set_command_limit(
            spec.safety_limits(plant, new, hooks.tick_budget_s).command_limit
        )
        loop_task.adjust(new)
        in_force[0] = new
        old = getattr(now, name)
        return float(old)

    outcome = run(plant, loop_task, envelope, hooks, apply_setting)
    return ProtocolResult(
        task=task,
        device=spec.kind,
        patient_id=vp.id,
        controller=controller,
        params=full,
        seed=seed,
        status=outcome.status,
        stop_reason=outcome.reason,
        provenance=provenance(proto, full, seed, vp),
        trials=list(loop_task.records),
        sim_time_s=outcome.sim_time_s,
        wall_time_s=time.perf_counter() - wall0,
    )
