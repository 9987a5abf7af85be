"""The compiled 1 kHz loop: the same Python modules, compiled ahead of time with mypyc.

The closed loop of ``backend.sim`` (plant, actuators, virtual patient, runner), the controllers it
calls every tick and the safety envelope are plain, fully typed Python. ``make native``
(``scripts/build_native.py``) compiles those very files with mypyc into C extensions under
``build/native/<python tag>/``; nothing is written beside the sources and no equation has a
second implementation. bench/README.md gives the speed-up.

:func:`install` runs when ``backend`` is first imported, before any of these modules. It serves
the compiled modules only when the build's manifest was made from the sources on disk now
(SHA-256 of every file of ``backend/controller``, ``backend/sim`` and ``backend/safety.py``): an
edited source is never shadowed by an older build, it runs as Python until the next
``make native``. ``REACHASSIST_NATIVE=0`` turns the compiled modules off;
``REACHASSIST_NATIVE_DIR`` points at another build (the container image builds its own).
"""

from __future__ import annotations

import copyreg
import dataclasses
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import sys
import sysconfig
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

#: the modules of the 1 kHz loop, compiled together (one mypyc group, so calls between them are C)
MODULES: tuple[str, ...] = (
    "backend.controller.errors",
    "backend.controller.torque_map",
    "backend.controller.fasf",
    "backend.controller.automaton",
    "backend.controller.fasf_aan",
    "backend.controller.lqgi",
    "backend.controller.admittance",
    "backend.controller.motion_trend",
    "backend.safety",
    "backend.sim.actuators",
    "backend.sim.patient",
    "backend.sim.loop",
    "backend.sim.exo_trials",
    "backend.sim.circle_laps",
    "backend.sim.plant",
)
#: the mypyc group: its shared library is the module ``reachassist_loop__mypyc``
GROUP = "reachassist_loop"
MANIFEST = "manifest.json"

_BACKEND = Path(__file__).resolve().parent
_ROOT = _BACKEND.parent


def build_tag() -> str:
    """The interpreter and platform a build is for, e.g. ``cpython-311-x86_64-linux-gnu``."""
    suffix = str(sysconfig.get_config_var("EXT_SUFFIX") or ".so")
    return suffix.strip(".").rsplit(".", 1)[0] or sys.implementation.cache_tag


def native_dir() -> Path:
    """Where the build for this interpreter lives (``REACHASSIST_NATIVE_DIR`` overrides)."""
    env = os.environ.get("REACHASSIST_NATIVE_DIR")
    return Path(env) if env else _ROOT / "build" / "native" / build_tag()


#: files of backend/sim that no compiled module imports (the population sampler)
_OUTSIDE_LOOP = frozenset({"population.py"})


def source_files() -> list[Path]:
    """The files a build depends on: the compiled modules and every module they are typed
    against in the controller library, the simulator and the safety envelope."""
    files = [*(_BACKEND / "controller").glob("*.py"), *(_BACKEND / "sim").rglob("*.py")]
    # drawn before a protocol, never imported by the loop: editing it leaves the build current
    files = [f for f in files if f.name not in _OUTSIDE_LOOP]
    files.append(_BACKEND / "safety.py")
    files += [_BACKEND / "vocabulary" / "declare.py", _BACKEND / "vocabulary" / "kinds.py"]
    return sorted(files)


def source_digest() -> str:
    """SHA-256 over the sources a build was made from (path and content of each)."""
    h = hashlib.sha256()
    for f in source_files():
        h.update(f.relative_to(_ROOT).as_posix().encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def extension_path(root: Path, module: str) -> Path:
    """Where a build keeps the extension module ``module`` (a dotted name)."""
    suffix = str(sysconfig.get_config_var("EXT_SUFFIX") or ".so")
    return root.joinpath(*module.split(".")).with_name(module.rsplit(".", 1)[-1] + suffix)


@dataclass(frozen=True)
class NativeStatus:
    """Whether the compiled loop is in use, and why not when it is not."""

    active: bool
    reason: str
    directory: Path

    def describe(self) -> str:
        return f"compiled loop: {'on' if self.active else 'off'} ({self.reason})"


def _rebuild(cls: type[Any], fields: dict[str, Any]) -> Any:
    return cls(**fields)


def _reduce_frozen(obj: Any) -> tuple[Any, ...]:
    return _rebuild, (type(obj), {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)})


def _register_pickling(module: ModuleType) -> None:
    """Frozen dataclasses compiled by mypyc do not unpickle (their ``__setattr__`` refuses the
    state; mypyc/mypyc#1213): rebuild them through their constructor instead, as pickle and
    ``copy.deepcopy`` do for the Python ones. (Every one here has only ``init`` fields.)"""
    for obj in vars(module).values():
        if (
            isinstance(obj, type)
            and obj.__module__ == module.__name__
            and dataclasses.is_dataclass(obj)
            and obj.__dataclass_params__.frozen  # type: ignore[attr-defined]
        ):
            copyreg.pickle(obj, _reduce_frozen)


class _CompiledLoader(importlib.machinery.ExtensionFileLoader):
    def exec_module(self, module: ModuleType) -> None:
        super().exec_module(module)
        # a compiled module's own imports of the group's modules are initialised by mypyc
        # directly, without this loader: take every group module loaded so far
        for name in MODULES:
            loaded = sys.modules.get(name)
            if loaded is not None:
                _register_pickling(loaded)


class _CompiledFinder:
    """Serves the compiled modules of one build, ahead of the source tree."""

    def __init__(self, files: dict[str, Path]) -> None:
        self.files = files

    def find_spec(
        self, fullname: str, path: Sequence[str] | None = None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        so = self.files.get(fullname)
        if so is None:
            return None
        loader = _CompiledLoader(fullname, str(so))
        return importlib.util.spec_from_file_location(fullname, so, loader=loader)


_status: NativeStatus | None = None


def check(directory: Path) -> tuple[dict[str, Path] | None, str]:
    """The extension files of the build in ``directory`` if it matches the sources, else why not."""
    manifest = directory / MANIFEST
    if not manifest.is_file():
        return None, f"not built: run `make native` ({directory})"
    try:
        meta = json.loads(manifest.read_text())
    except (OSError, ValueError) as exc:
        return None, f"unreadable manifest {manifest}: {exc}"
    if meta.get("sources_sha256") != source_digest():
        return None, "stale: the sources changed since the build, run `make native`"
    if tuple(meta.get("modules", ())) != MODULES:
        return None, "stale: the build has another module list, run `make native`"
    files = {m: extension_path(directory, m) for m in MODULES}
    files[f"{GROUP}__mypyc"] = extension_path(directory, f"{GROUP}__mypyc")
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        return None, f"incomplete build, missing {missing[0]}"
    return files, f"mypyc {meta.get('mypy', '?')}, {directory}"


def install() -> NativeStatus:
    """Put the compiled modules ahead of the sources if a current build exists (idempotent)."""
    global _status
    if _status is not None:
        return _status
    directory = native_dir()
    if os.environ.get("REACHASSIST_NATIVE", "1") == "0":
        _status = NativeStatus(False, "REACHASSIST_NATIVE=0", directory)
        return _status
    loaded = [m for m in MODULES if m in sys.modules]
    if loaded:  # pragma: no cover - backend/__init__ installs before anything else
        _status = NativeStatus(False, f"{loaded[0]} was imported before the finder", directory)
        return _status
    files, reason = check(directory)
    if files is not None:
        sys.meta_path.insert(0, _CompiledFinder(files))
    _status = NativeStatus(files is not None, reason, directory)
    return _status


def status() -> NativeStatus:
    """What :func:`install` found (installs first if it has not run)."""
    return _status if _status is not None else install()
