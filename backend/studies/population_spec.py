"""What a population study is (:class:`StudySpec`: who, which tasks and controllers, which sweep)
and the names of its files, apart from the running of it (:mod:`backend.studies.population`) and
its report (:mod:`backend.studies.population_report`), which both read them."""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from backend.devices.play import check_protocol
from backend.devices.registry import device_of_task
from backend.sim.population import MAX_PATIENTS
from backend.vocabulary.declare import ProtocolError

Engine = Literal["local", "ray"]
#: a sweep's points, at most (a bound: 3 parameters x 10 values is a thousand points)
MAX_SWEEP_POINTS = 1000
MAX_PROTOCOLS = 10_000_000
STUDY_FILE = "study.json"
PATIENTS_FILE = "patients.parquet"
TRIALS_DIR = "trials"


class StudyError(ValueError):
    """A study that cannot run as asked (the message says why, in one line)."""


@dataclass(frozen=True)
class SweepAxis:
    """One swept protocol parameter and its values (the device's parameter name and unit)."""

    name: str
    values: tuple[float, ...]

    @classmethod
    def parse(cls, text: str) -> SweepAxis:
        """``tau0=2.5,3.5,4.5``."""
        name, sep, rest = text.partition("=")
        name = name.strip()
        if not sep or not name or not rest.strip():
            raise StudyError(f"a sweep is NAME=V1,V2,...; got {text[:80]!r}")
        values: list[float] = []
        for part in rest.split(","):
            try:
                v = float(part)
            except ValueError:
                raise StudyError(f"sweep {name}: {part.strip()[:40]!r} is not a number") from None
            if not math.isfinite(v):
                raise StudyError(f"sweep {name}: {part.strip()[:40]!r} is not a finite number")
            if v in values:
                raise StudyError(f"sweep {name}: {v:g} is given twice")
            values.append(v)
        return cls(name, tuple(values))


Point = tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class StudySpec:
    """What a population study runs: every (patient, task, controller, sweep point)."""

    n: int
    seed: int
    tasks: tuple[str, ...]
    controllers: tuple[str, ...]
    sweep: tuple[SweepAxis, ...] = ()
    trials: int | None = None  # None: each task's default (exoskeleton: T1 + 9)

    def points(self) -> list[Point]:
        """The sweep's points (one empty point without a sweep), in a fixed order."""
        if not self.sweep:
            return [()]
        names = [a.name for a in self.sweep]
        return [
            tuple(zip(names, vals, strict=True))
            for vals in itertools.product(*(a.values for a in self.sweep))
        ]

    @property
    def point_count(self) -> int:
        """How many sweep points (counted, not built)."""
        return math.prod(len(a.values) for a in self.sweep)

    @property
    def total(self) -> int:
        return self.n * len(self.tasks) * len(self.controllers) * self.point_count

    def check(self) -> None:
        """Every protocol the study would run is valid (StudyError names the first that is not)."""
        if not 1 <= self.n <= MAX_PATIENTS:
            raise StudyError(f"--n must be from 1 to {MAX_PATIENTS}, got {self.n}")
        if not 0 <= self.seed < 2**31:
            raise StudyError(f"--seed must be from 0 to {2**31 - 1}, got {self.seed}")
        if not self.tasks or not self.controllers:
            raise StudyError("give at least one task and one controller")
        for what, items in (("task", self.tasks), ("controller", self.controllers)):
            if len(set(items)) != len(items):
                raise StudyError(f"a {what} is given twice")
        names = [a.name for a in self.sweep]
        if len(set(names)) != len(names):
            raise StudyError("a parameter is swept twice")
        if self.point_count > MAX_SWEEP_POINTS:
            raise StudyError(f"the sweep has more than {MAX_SWEEP_POINTS} points")
        if self.total > MAX_PROTOCOLS:
            raise StudyError(f"the study has more than {MAX_PROTOCOLS} protocols")
        for task in self.tasks:
            if not _known_task(task):
                raise StudyError(f"unknown task {task!r}")
            if device_of_task(task).kind != "exoskeleton":
                raise StudyError(
                    f"{task}: populations are of post-stroke patients on the exoskeleton "
                    "(pick_and_place, table_to_mouth)"
                )
        for task, controller, point in itertools.product(
            self.tasks, self.controllers, self.points()
        ):
            try:
                check_protocol(task, controller, self.trials, dict(point))
            except (ProtocolError, KeyError, ValueError) as exc:
                where = f"{task}, {controller}" + (f", {point_label(point)}" if point else "")
                raise StudyError(f"{where}: {one_line(exc)}") from None

    def to_json(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "seed": self.seed,
            "tasks": list(self.tasks),
            "controllers": list(self.controllers),
            "sweep": [{"name": a.name, "values": list(a.values)} for a in self.sweep],
            "trials": self.trials,
        }


def _known_task(task: str) -> bool:
    try:
        device_of_task(task)
    except (KeyError, ValueError):
        return False
    return True


def one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:200]


def point_label(point: Point) -> str:
    """``tau0=2.5 k=1.0``: each value exactly (repr), so two values never share a label."""
    return " ".join(f"{k}={v!r}" for k, v in point)


@dataclass
class RunStats:
    total: int
    skipped: int
    ran: int = 0
    wall_s: float = 0.0
    engine: Engine = "local"
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        rate = self.ran / self.wall_s if self.wall_s > 0 else math.nan
        return {**asdict(self), "protocols_per_s": rate}
