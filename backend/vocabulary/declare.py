"""How a device declares its settings, its results and its signals: once, with units and bounds.

- A **session parameter** is a field of a frozen dataclass (a device's protocol class, a
  :class:`ParamSet`) made with :func:`param`: its default, unit, bounds, label, a sentence in plain
  words, its group and whether a therapist sets it (``clinical``) or it is research detail
  (``advanced``). :meth:`ParamSet.parse` is the one check of a request (types, bounds, relations;
  nothing is clamped) and :meth:`ParamSet.describe` is what ``GET /protocols`` shows.
- A **result measure** is a field of a device's result dataclass made with :func:`measure`: label,
  unit, format and description. The runtime builds these objects, the database stores them, the
  API's schemas and the reports are derived from the same fields.
- A **signal** is a :class:`SignalSpec`: the name of a recorded column, its unit and description.

Standard library only (the simulator, which is compiled, and the web layers both import it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, Self

Kind = Literal["number", "integer", "boolean", "choice", "numbers", "choices"]
Group = Literal["assistance", "scoring", "protocol", "simulation"]
Level = Literal["clinical", "advanced"]

#: the most values a list parameter may hold (a session's laps or phases)
MAX_LIST = 100

#: units a person reads in another unit: stored unit -> (the unit shown, shown = stored * factor).
#: The API keeps SI (radians); the dashboard shows and takes degrees.
READ_AS: dict[str, tuple[str, float]] = {
    "rad": ("°", 180.0 / math.pi),
    "rad/s": ("°/s", 180.0 / math.pi),
    "N·m/rad": ("N·m/°", math.pi / 180.0),
    "N·m·s/rad": ("N·m·s/°", math.pi / 180.0),
}


def read_as(unit: str) -> tuple[str, float]:
    """The unit a person reads a value of ``unit`` in, and the factor to it (1 when the same)."""
    return READ_AS.get(unit, (unit, 1.0))


@dataclass(frozen=True)
class Preset:
    """Settings the papers give for a severity of impairment: the session form fills them in
    when the therapist picks the preset (the therapist sees and may change each)."""

    severity: str  # a vocabulary.kinds.Severity value
    label: str
    summary: str  # what it sets, in a therapist's words
    values: tuple[tuple[str, object], ...]  # parameter name -> value (the API's units)
    source: str  # where the values come from in the papers


class ProtocolError(ValueError):
    """A protocol request that cannot be played (unknown task, controller or parameter, or a
    value outside its bounds); the message names the setting."""


@dataclass(frozen=True)
class ParamInfo:
    """What is known of one session parameter besides its default."""

    label: str
    kind: Kind
    group: Group
    help: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    choices: tuple[str, ...] = ()
    nullable: bool = False  # None means "the task's default" (said in help)
    length: int | None = None  # kind "numbers": how many values (None: the task decides)
    level: Level = "clinical"
    choice_words: tuple[tuple[str, str], ...] = ()  # a choice as a therapist reads it
    #: the therapist may change it during a session, for the trials still to come
    between_trials: bool = False
    #: where it comes from in the papers (research detail, shown one click away from the help)
    source: str = ""
    #: beyond the papers: this project's own addition (off by default), labelled as such
    extension: bool = False

    def words(self, value: object) -> str:
        """A value of this setting as a person reads it: in the unit people read (degrees for
        radians), 4 significant digits, a choice in words, on/off, empty as the task's own."""
        if value is None:
            return "the task's own"
        if isinstance(value, bool):
            return "on" if value else "off"
        if isinstance(value, str):
            return in_words(self.choice_words, value)
        unit, factor = read_as(self.unit)
        tail = f" {unit}" if unit else ""
        if isinstance(value, list | tuple):
            return ", ".join(f"{float(x) * factor:.4g}" for x in value) + tail
        if isinstance(value, int | float):
            return f"{float(value) * factor:.4g}{tail}"
        return str(value)


def param(
    default: Any,
    label: str,
    help: str,
    *,
    group: Group,
    kind: Kind | None = None,
    unit: str = "",
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive_minimum: bool = False,
    exclusive_maximum: bool = False,
    choices: tuple[str, ...] = (),
    nullable: bool = False,
    length: int | None = None,
    level: Level = "clinical",
    choice_words: tuple[tuple[str, str], ...] = (),
    between_trials: bool = False,
    source: str = "",
    extension: bool = False,
) -> Any:
    """A dataclass field that is a session parameter (see the module docstring)."""
    if kind is None:
        if isinstance(default, bool):
            kind = "boolean"
        elif isinstance(default, int):
            kind = "integer"
        elif choices:
            kind = "choice"
        else:
            kind = "number"
    if kind in ("number", "integer", "numbers") and maximum is None:
        raise TypeError(f"{label}: a number parameter needs a maximum (no unbounded number)")
    info = ParamInfo(
        label,
        kind,
        group,
        help,
        unit,
        minimum,
        maximum,
        exclusive_minimum,
        exclusive_maximum,
        choices,
        nullable,
        length,
        level,
        choice_words,
        between_trials,
        source,
        extension,
    )
    return dataclasses.field(default=default, metadata={"param": info})


def _excerpt(v: object) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _as_float(v: object) -> float | None:
    """``v`` as a float, or None: not a number, or an integer too large for a float (JSON
    allows 400 digits; ``float()`` of it raises OverflowError)."""
    if not _is_number(v):
        return None
    try:
        return float(v)  # type: ignore[arg-type]
    except OverflowError:
        return None


def _check_number(info: ParamInfo, v: object, what: str) -> float:
    integer = info.kind == "integer"
    x = _as_float(v)
    if x is None or not math.isfinite(x) or (integer and not x.is_integer()):
        kind = "an integer" if integer else "a finite number"
        raise ProtocolError(f"{what} must be {kind}, got {_excerpt(v)}")
    lo, hi = info.minimum, info.maximum
    below = lo is not None and (x <= lo if info.exclusive_minimum else x < lo)
    above = hi is not None and (x >= hi if info.exclusive_maximum else x > hi)
    if below or above:
        lo_s = (
            "any" if lo is None else f"{lo:g}" + (" (exclusive)" if info.exclusive_minimum else "")
        )
        hi_s = f"{hi:g}" + (" (exclusive)" if info.exclusive_maximum else "")
        unit = f" {info.unit}" if info.unit else ""
        raise ProtocolError(f"{what} must lie from {lo_s} to {hi_s}{unit}, got {_excerpt(v)}")
    return x


def check_value(name: str, info: ParamInfo, v: object, length: int | None = None) -> object:
    """``v`` as the parameter's type (lists become tuples), or ProtocolError naming ``name``."""
    if v is None and info.nullable:
        return None
    if info.kind == "number":
        return _check_number(info, v, name)
    if info.kind == "integer":
        return int(_check_number(info, v, name))
    if info.kind == "numbers":
        n = length if length is not None else info.length
        if not isinstance(v, list | tuple) or (n is not None and len(v) != n) or not v:
            raise ProtocolError(f"{name} must be a list of {n} numbers")
        if len(v) > MAX_LIST:
            raise ProtocolError(f"{name} must hold at most {MAX_LIST} numbers")
        return tuple(_check_number(info, x, f"{name}[{k}]") for k, x in enumerate(v))
    if info.kind == "boolean":
        if not isinstance(v, bool):
            raise ProtocolError(f"{name} must be true or false, got {_excerpt(v)}")
        return v
    if info.kind == "choice":
        if not isinstance(v, str) or v not in info.choices:
            raise ProtocolError(f"{name} must be one of {', '.join(info.choices)}")
        return v
    # choices: a non-empty list of the choices
    if (
        not isinstance(v, list | tuple)
        or not v
        or len(v) > MAX_LIST
        or any(not isinstance(m, str) or m not in info.choices for m in v)
    ):
        raise ProtocolError(
            f"{name} must be a list of 1 to {MAX_LIST} of {', '.join(info.choices)}"
        )
    return tuple(v)


@dataclass(frozen=True)
class ParamField:
    """One parameter as ``GET /protocols`` shows it (its info, name and default)."""

    name: str
    default: object
    info: ParamInfo

    def public(self) -> dict[str, object]:
        d = dataclasses.asdict(self.info)
        d["choices"] = list(self.info.choices)
        d["choice_words"] = dict(self.info.choice_words)
        default = self.default
        shown, factor = read_as(self.info.unit)
        return {
            "name": self.name,
            **d,
            "default": list(default) if isinstance(default, tuple) else default,
            "display_unit": shown,
            "display_factor": factor,
        }


@dataclass(frozen=True)
class ParamSet:
    """Base of a device's protocol parameters: a frozen dataclass of :func:`param` fields.

    Subclasses may override :meth:`for_task` (task-dependent lengths and help) and
    :meth:`check_relations` (checks between fields, e.g. by building the controller's own
    parameter objects, whose ``ValueError`` becomes a :class:`ProtocolError`).
    """

    @classmethod
    def infos(cls, task: str) -> dict[str, ParamInfo]:
        """The parameter infos of ``task`` by name (declaration order)."""
        out = {}
        for f in dataclasses.fields(cls):
            info = f.metadata.get("param")
            if info is not None:
                out[f.name] = info
        return cls.for_task(task, out)

    @classmethod
    def for_task(cls, task: str, infos: dict[str, ParamInfo]) -> dict[str, ParamInfo]:
        return infos

    @classmethod
    def describe(cls, task: str) -> list[ParamField]:
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        return [ParamField(n, defaults[n], i) for n, i in cls.infos(task).items()]

    @classmethod
    def parse(cls, task: str, raw: Mapping[str, object], *, trials: int = 1) -> Self:
        """The parameters of a request: defaults filled in, each value of its type and within
        its bounds, the relations checked. Raises :class:`ProtocolError` naming the setting."""
        infos = cls.infos(task)
        unknown = sorted(set(raw) - set(infos))
        if unknown:
            shown = ", ".join(_excerpt(u)[:42] for u in unknown[:5])
            raise ProtocolError(
                f"unknown parameter(s) for {task}: {shown}; known: {', '.join(sorted(infos))}"
            )
        values = {n: check_value(n, infos[n], v, infos[n].length) for n, v in raw.items()}
        try:
            obj = cls(**values)
            obj.check_relations(task, trials)
        except ProtocolError:
            raise
        except (ValueError, TypeError) as exc:
            raise ProtocolError(str(exc)) from exc
        return obj

    def check_relations(self, task: str, trials: int) -> None:
        """Checks between fields (raise ValueError); none by default."""

    @classmethod
    def between_trials(cls, task: str) -> dict[str, ParamInfo]:
        """The parameters a therapist may change during a session (for the trials to come)."""
        return {n: i for n, i in cls.infos(task).items() if i.between_trials}

    def changed(self, task: str, name: str, value: object, *, trials: int = 1) -> Self:
        """These parameters with ``name`` set to ``value`` for the trials to come, checked as a
        new session's would be (bounds, relations). Raises :class:`ProtocolError` naming it."""
        if name not in self.between_trials(task):
            known = ", ".join(sorted(self.between_trials(task))) or "none"
            raise ProtocolError(
                f"{_excerpt(name)[:42]} cannot be changed during a session (what can: {known})"
            )
        return type(self).parse(task, {**self.to_dict(), name: value}, trials=trials)

    @classmethod
    def presets(cls, task: str) -> tuple[Preset, ...]:
        """The papers' settings by severity for ``task``; none by default (a paper that uses one
        setting for every patient has no presets)."""
        return ()

    def to_dict(self) -> dict[str, object]:
        """Every parameter, JSON-ready (tuples as lists), as a session stores it."""
        out: dict[str, object] = {}
        for f in dataclasses.fields(self):
            if "param" in f.metadata:
                v = getattr(self, f.name)
                out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


# -- results ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeasureInfo:
    """What is known of one result field: its words, unit and how it is shown."""

    label: str
    unit: str
    help: str  # in a therapist's words
    fmt: str  # a format spec: ".2f", "d", "s", "b" (yes/no)
    level: Level = "clinical"
    source: str = ""  # where it comes from in the papers (research detail, help text)
    #: a text measure's values in words ("in_progress" -> "not finished"); see :func:`in_words`
    words: tuple[tuple[str, str], ...] = ()


def in_words(words: tuple[tuple[str, str], ...], value: str) -> str:
    """A text measure's value as a therapist reads it: its declared words, else the code
    without underscores."""
    return dict(words).get(value, value.replace("_", " "))


def measure(
    label: str,
    unit: str,
    help: str,
    fmt: str = ".2f",
    *,
    level: Level = "clinical",
    source: str = "",
    words: tuple[tuple[str, str], ...] = (),
) -> Any:
    """A dataclass field that is a stored result (see the module docstring)."""
    info = MeasureInfo(label, unit, help, fmt, level, source, words)
    return dataclasses.field(metadata={"measure": info})


@dataclass(frozen=True)
class MeasureField:
    name: str
    type: str  # "float" | "int" | "bool" | "str"
    optional: bool
    info: MeasureInfo


_TYPES = {"float": float, "int": int, "bool": bool, "str": str}


def measures_of(cls: type) -> tuple[MeasureField, ...]:
    """The result fields of a result dataclass, in order, with their Python type's name (read
    once a class: a request's glance and the writer's rows ask for them again and again)."""
    found = _MEASURES.get(cls)
    if found is None:
        found = _MEASURES[cls] = _read_measures(cls)
    return found


_MEASURES: dict[type, tuple[MeasureField, ...]] = {}


def _read_measures(cls: type) -> tuple[MeasureField, ...]:
    out = []
    for f in dataclasses.fields(cls):
        info = f.metadata.get("measure")
        if info is None:
            continue
        ann = str(f.type).replace(" ", "")
        optional = ann.endswith("|None")
        base = ann.removesuffix("|None")
        if base not in _TYPES:
            raise TypeError(f"{cls.__name__}.{f.name}: a result is a float, int, bool or str")
        out.append(MeasureField(f.name, base, optional, info))
    return tuple(out)


def python_type(m: MeasureField) -> type:
    return _TYPES[m.type]


def result_values(obj: object) -> dict[str, object]:
    """A result object's measures by name (what the database stores)."""
    return {m.name: getattr(obj, m.name) for m in measures_of(type(obj))}


# -- reports --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReportProfile:
    """What a report singles out of a device's results, the one judgement its measures do not
    make: the headline measure (what a summary trends and the progress plot follows), whether
    higher is better, the thresholds of a trend (per trial) and of a clear change between
    sessions, the assistance measures, the measure that is a share of the device's maximum and
    the session parameter that maximum is, the level measure, and the plot of one representative
    trial (a kind of plot of ``backend.reports.plots``, its parameters, the signals it needs)."""

    headline: str | None = None
    higher_is_better: bool = True
    trend_per_trial: float = 0.0
    clear_change: float = 0.0
    assistance: tuple[str, ...] = ()
    share_of_max: str | None = None
    #: the measure that is the share of a result's time the device assisted (how long the
    #: ``share_of_max`` was given: a summary says both, so a short help is not read as a lot)
    share_of_time: str | None = None
    #: the measure that is the share of the maximum while the device assisted (said after the
    #: whole result's ``share_of_max`` and its ``share_of_time``, never instead of them)
    share_while_on: str | None = None
    level: str | None = None
    limit_param: str | None = None
    trial_plot: str | None = None  # "trial_over_time" | "lap_over_time"
    plot_params: tuple[tuple[str, object], ...] = ()
    signals: tuple[str, ...] = ()


# -- signals ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SignalSpec:
    """A recorded signal: one float64 column a control period."""

    name: str
    unit: str
    description: str
