"""The device registry: one :class:`DeviceSpec` per device kind, registered once.

A spec holds everything the rest of the product needs to know of a device: its tasks and
controllers (with the words a therapist reads), its parameter class, the signals it records, its
result class, its model version, its control period, and the factories of its plant, its loop
task and its safety limits. The session service, the runtime, the API's schemas, the reports and
the dashboard's forms are derived from these; nothing outside a device's own module says
``if device == ...``.

The built-in devices (``backend.devices.exoskeleton``, ``backend.devices.end_effector``) register
themselves when the registry is first asked; a test may :func:`register` its own.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from backend.vocabulary.declare import (
    MeasureField,
    ParamSet,
    ProtocolError,
    ReportProfile,
    SignalSpec,
    measures_of,
)

if TYPE_CHECKING:
    from collections.abc import Mapping

    import numpy as np
    from numpy.typing import NDArray

    from backend.safety import SafetyLimits
    from backend.sim.actuators import FaultInjector
    from backend.sim.loop import LoopTask, Plant
    from backend.sim.patient import VirtualPatient
    from backend.viz.views import DeviceView

#: the modules of the built-in devices (each calls :func:`register` once)
BUILTIN = ("backend.devices.exoskeleton", "backend.devices.end_effector")


@dataclass(frozen=True)
class TaskSpec:
    name: str
    label: str
    default_trials: int
    description: str = ""
    trials_help: str = ""  # what the number of trials (or laps) means, in plain words


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    label: str
    version: str = "1"


#: (patient, task, params, seed, faults) -> the device, ready at its start pose
PlantFactory = Callable[["VirtualPatient", str, ParamSet, int, "FaultInjector | None"], "Plant"]
#: (task, controller, trials, params, plant) -> what the loop plays
TaskFactory = Callable[[str, str, int, ParamSet, "Plant"], "LoopTask"]
#: (plant, params, tick budget s) -> the safety envelope's limits for this device
LimitsFactory = Callable[["Plant", ParamSet, float | None], "SafetyLimits"]
#: (task, trials, params) -> the longest the protocol may run in simulated time (s)
TimeBound = Callable[[str, int, ParamSet], float]
#: () -> the virtual patients offered for this device
Cohort = Callable[[], "list[VirtualPatient]"]
#: (task, virtual patient id, session params) -> what the session's recording draws
ViewFactory = Callable[[str, str, "Mapping[str, object]"], "DeviceView"]


@dataclass(frozen=True)
class LiveReading:
    """The assistance now, for the live status: a joint torque (N·m) or a force (N), and whether
    the device is assisting."""

    torque_nm: float | None = None
    force_n: float | None = None
    engaged: bool = False


#: the newest samples of a trial (one column per signal) -> the assistance now
LiveReader = Callable[["Mapping[str, NDArray[np.float64]]"], LiveReading]


def _no_reading(block: Mapping[str, NDArray[np.float64]]) -> LiveReading:
    return LiveReading()


@dataclass(frozen=True)
class DeviceSpec:
    """One device kind (see the module docstring)."""

    kind: str
    label: str
    description: str  # what the device is, in a sentence
    hard_limit: float  # the most any command may be, per channel (or in norm), in hard_limit_unit
    hard_limit_unit: str
    tasks: tuple[TaskSpec, ...]
    controllers: tuple[ControllerSpec, ...]
    params: type[ParamSet]
    result: type
    result_noun: str  # what one result is called: "trial", "lap"
    signals: tuple[SignalSpec, ...]
    model_version: str
    control_period_s: float  # default; a task's parameters may set another (seed 2's Delta T)
    physics_step_s: float
    make_plant: PlantFactory
    make_task: TaskFactory
    safety_limits: LimitsFactory
    time_bound_s: TimeBound
    cohort: Cohort
    view: ViewFactory | None = None  # None: the session has no recording
    view_words: str = ""  # what the live view shows, in a therapist's words
    live_reading: LiveReader = _no_reading
    report: ReportProfile = field(default_factory=ReportProfile)  # default: the measures only

    @property
    def substeps(self) -> int:
        """Physics steps per default control period."""
        return max(1, round(self.control_period_s / self.physics_step_s))

    @property
    def measures(self) -> tuple[MeasureField, ...]:
        return measures_of(self.result)

    def task(self, name: str) -> TaskSpec:
        for t in self.tasks:
            if t.name == name:
                return t
        raise ProtocolError(f"the {self.kind} has no task {str(name)!r}")

    def controller(self, name: str) -> ControllerSpec:
        for c in self.controllers:
            if c.name == name:
                return c
        raise ProtocolError(
            f"controller {str(name)!r} does not run on the {self.kind}; use one of "
            f"{', '.join(c.name for c in self.controllers)}"
        )

    def period_of(self, params: ParamSet) -> float:
        """The control period of a session with these parameters (s)."""
        period = getattr(params, "period", None)
        return float(period) if isinstance(period, float) else self.control_period_s


_SPECS: dict[str, DeviceSpec] = {}
_lock = threading.Lock()
_loaded = False


def register(spec: DeviceSpec) -> DeviceSpec:
    """Add a device kind; its tasks must not belong to another device."""
    with _lock:
        for other in _SPECS.values():
            if other.kind == spec.kind:
                continue
            clash = {t.name for t in other.tasks} & {t.name for t in spec.tasks}
            if clash:
                raise ValueError(f"task(s) {sorted(clash)} belong to the {other.kind} already")
        _SPECS[spec.kind] = spec
    return spec


def unregister(kind: str) -> None:
    """Remove a device kind (tests' own devices)."""
    with _lock:
        _SPECS.pop(kind, None)


def _ensure_builtin() -> None:
    global _loaded
    if not _loaded:
        for name in BUILTIN:
            importlib.import_module(name)
        _loaded = True


def devices() -> tuple[DeviceSpec, ...]:
    """Every registered device, built-ins first."""
    _ensure_builtin()
    return tuple(_SPECS.values())


def device(kind: str) -> DeviceSpec:
    _ensure_builtin()
    spec = _SPECS.get(kind)
    if spec is None:
        raise ProtocolError(f"unknown device {str(kind)!r}; expected one of {', '.join(_SPECS)}")
    return spec


def device_of_task(task: str) -> DeviceSpec:
    """The device a task is played on."""
    for spec in devices():
        if any(t.name == task for t in spec.tasks):
            return spec
    known = [t.name for s in devices() for t in s.tasks]
    raise ProtocolError(f"unknown task {str(task)!r}; expected one of {', '.join(known)}")


def all_tasks() -> tuple[str, ...]:
    return tuple(t.name for s in devices() for t in s.tasks)


def all_controllers() -> tuple[str, ...]:
    out: list[str] = []
    for s in devices():
        out += [c.name for c in s.controllers if c.name not in out]
    return tuple(out)
