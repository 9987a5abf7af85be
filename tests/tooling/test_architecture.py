"""Which backend module may import which (docs/architecture.md, "Who may import whom").

Every module under ``backend/`` is parsed with ``ast`` and each of its imports is found wherever
it stands: at module level, inside a function or method, or under ``if TYPE_CHECKING:``. Each is
checked against its layer's entry in :data:`LAYERS` and must go down the :data:`LEVELS` (or stay
in its own package), so that no two layers depend on each other. An import the code makes
against a rule on purpose is listed in :data:`EXCEPTIONS` with its reason; an exception that no
longer happens fails too, so the list cannot go stale. :func:`test_the_checker_catches_each_rule`
feeds made-up import tables to the checker and sees each broken rule reported, so a checker that
passes everything fails.
"""

from __future__ import annotations

import ast
import functools
import graphlib
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

BACKEND = Path(__file__).resolve().parents[2] / "backend"
ROOT = "backend"

Where = Literal["module", "function", "typing"]


@dataclass(frozen=True)
class Import:
    """One imported module, absolute (``backend.sim.loop``, ``numpy.typing``), and where."""

    name: str
    where: Where  # module level, inside a function, or under ``if TYPE_CHECKING:``
    line: int = 0


@dataclass(frozen=True)
class Layer:
    """What the modules of a layer may import besides the modules of their own layer.

    - ``may_import``: backend modules (each with its submodules) they may import anywhere;
    - ``typing_only``: backend modules they may import only under ``if TYPE_CHECKING:``;
    - ``never``: modules (backend or third-party) they must not import, whatever else allows;
    - ``third_party``: when set, the only packages outside the standard library they may import.
    """

    may_import: tuple[str, ...] = ()
    typing_only: tuple[str, ...] = ()
    never: tuple[str, ...] = ()
    third_party: tuple[str, ...] | None = None


WEB = ("fastapi", "starlette")
DATABASE = ("sqlalchemy", "alembic", "psycopg", "sqlite3")
IMPURE = ("time", "logging", "random")  # the wall clock, log output, a global random state
NUMERIC = ("numpy", "scipy")

#: module prefix -> its layer; a module belongs to the longest prefix that names it
LAYERS: dict[str, Layer] = {
    ROOT: Layer(may_import=("backend.native",), third_party=()),  # the version, the native loader
    "backend.native": Layer(third_party=()),
    "backend.controller": Layer(never=IMPURE, third_party=NUMERIC),
    "backend.safety": Layer(never=IMPURE, third_party=NUMERIC),
    # the vocabulary every layer shares (its kinds and declarations), below all of them
    "backend.vocabulary": Layer(third_party=()),
    "backend.devices.registry": Layer(
        may_import=("backend.vocabulary",),
        typing_only=("backend.safety", "backend.sim", "backend.viz"),
        never=WEB + DATABASE,
    ),
    "backend.devices": Layer(  # the device modules and play: the simulator behind the registry
        may_import=(
            "backend.vocabulary",
            "backend.devices",
            "backend.sim",
            "backend.safety",
            "backend.controller",
            "backend.viz",  # each device's recording view
        ),
        never=WEB + DATABASE,
    ),
    "backend.sim": Layer(
        may_import=(
            "backend.controller",
            "backend.safety",
            "backend.vocabulary",
        ),
        third_party=(*NUMERIC, "mujoco", "mypy_extensions"),
    ),
    "backend.viz": Layer(never=WEB + DATABASE),
    "backend.models": Layer(may_import=("backend.vocabulary.kinds",), never=WEB),
    "backend.core": Layer(never=WEB),
    "backend.core.audit": Layer(may_import=("backend.core", "backend.models"), never=WEB),
    "backend.schemas": Layer(may_import=("backend.vocabulary.kinds",), never=WEB + DATABASE),
    # the builders: rows in, bytes out; each device's columns, words and profile from its registry
    "backend.reports": Layer(
        # the dates an assessment may carry: a stored one outside them is left off the charts
        may_import=("backend.vocabulary", "backend.devices", "backend.schemas.assessment"),
        never=WEB + DATABASE,
    ),
    "backend.services": Layer(
        may_import=(
            "backend.core",
            "backend.models",
            "backend.schemas",
            "backend.vocabulary",
            "backend.devices",
            "backend.reports",
            "backend.sim.cohort",
            "backend.sim.signal_codec",
        ),
        never=WEB,
    ),
    "backend.runtime": Layer(
        may_import=(
            "backend.vocabulary",
            "backend.devices",
            "backend.sim",
            "backend.models",
            "backend.viz",
            # the heap kept to what it uses (standard library only): after each trial, in a worker
            "backend.core.memory",
        ),
        never=WEB,
    ),
    "backend.api": Layer(
        may_import=(
            "backend.native",
            "backend.core",
            "backend.models",
            "backend.schemas",
            "backend.services",
            "backend.runtime",
            "backend.vocabulary",
            "backend.devices.registry",
            "backend.reports",
            "backend.safety",  # the e-stop's words, in the answer that says it is in force
        ),
        never=("backend.models.audit_chain", "backend.sim.signal_codec"),
    ),
    "backend.studies": Layer(
        may_import=("backend.controller", "backend.vocabulary", "backend.devices", "backend.sim"),
        never=WEB + DATABASE,
    ),
    # backups and restores: the database, DATA_DIR's files (the spool's folder) and the trail
    "backend.backup": Layer(
        may_import=(ROOT, "backend.core", "backend.models", "backend.runtime.spool"), never=WEB
    ),
    "backend.main": Layer(may_import=(ROOT,)),  # the app: where the layers are put together
    "backend.cli": Layer(may_import=(ROOT,)),  # the command line: likewise
}

#: layer -> its level (docs/architecture.md, "The pieces"): a module imports only from lower
#: levels, or from its own package (``devices.exoskeleton`` from ``devices.registry``)
LEVELS: dict[str, int] = {
    "backend.controller": 0,
    "backend.safety": 0,
    "backend.viz": 0,
    "backend.native": 0,
    "backend.vocabulary": 0,
    ROOT: 1,  # the package's __init__, above backend.native only
    "backend.sim": 1,
    "backend.models": 1,
    "backend.schemas": 1,
    "backend.devices.registry": 2,
    "backend.devices": 2,
    "backend.core": 2,
    "backend.core.audit": 2,
    "backend.reports": 3,
    "backend.runtime": 4,
    "backend.services": 4,
    "backend.studies": 4,
    "backend.api": 5,
    "backend.backup": 5,
    "backend.main": 6,
    "backend.cli": 7,  # serves the app
}

#: a third-party package -> the only layer that may import it
ONLY_IN = {"mujoco": "backend.sim"}

#: (module, what it imports) -> why the code breaks its layer's rule here
EXCEPTIONS: dict[tuple[str, str], str] = {}


# -- finding the imports --------------------------------------------------------------------------


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _is_backend_module(name: str) -> bool:
    path = BACKEND.parent.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _absolute(node: ast.ImportFrom, module: str, package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    parts = module.split(".") if package else module.split(".")[:-1]
    parts = parts[: len(parts) - (node.level - 1)]
    return ".".join([*parts, node.module] if node.module else parts)


def imports_in(source: str, module: str, package: bool = False) -> list[Import]:
    """Every import of ``source`` (the module ``module``; ``package``: an ``__init__``).

    ``from a import b`` is an import of ``a``, and of ``a.b`` too when that is a backend module.
    """
    found: list[Import] = []

    def walk(node: ast.AST, where: Where) -> None:
        if isinstance(node, ast.Import):
            found.extend(Import(a.name, where, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(node, module, package)
            found.append(Import(base, where, node.lineno))
            for a in node.names:
                if _is_backend_module(f"{base}.{a.name}"):
                    found.append(Import(f"{base}.{a.name}", where, node.lineno))
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for stmt in node.body:
                walk(stmt, "typing")
            for stmt in node.orelse:
                walk(stmt, where)
            return
        inner: Where = where
        if where == "module" and isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            inner = "function"
        for child in ast.iter_child_nodes(node):
            walk(child, inner)

    walk(ast.parse(source), "module")
    return found


def module_name(path: Path) -> str:
    rel = path.relative_to(BACKEND.parent).with_suffix("")
    return ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)


@functools.cache
def backend_imports() -> dict[str, list[Import]]:
    """Module name -> its imports, for every module under backend/."""
    return {
        module_name(p): imports_in(p.read_text(), module_name(p), p.name == "__init__.py")
        for p in sorted(BACKEND.rglob("*.py"))
    }


# -- checking them --------------------------------------------------------------------------------


def _within(name: str, prefixes: Iterable[str]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def layer_of(module: str, layers: Mapping[str, Layer] = LAYERS) -> str | None:
    """The longest prefix of ``module`` in ``layers`` (the root names only its ``__init__``)."""
    keys = [k for k in layers if module == k or (k != ROOT and module.startswith(k + "."))]
    return max(keys, key=len, default=None)


def _package(name: str) -> str:
    return ".".join(name.split(".")[:2])


def _problem(
    module: str, key: str, imp: Import, layers: Mapping[str, Layer], levels: Mapping[str, int]
) -> str:
    """Why ``module`` (of layer ``key``) may not make ``imp``; empty if it may."""
    layer = layers[key]
    name, top = imp.name, imp.name.split(".")[0]
    if _within(name, layer.never):
        return f"{key} never imports {name}"
    home = ONLY_IN.get(top)
    if home is not None and not _within(module, (home,)):
        return f"only {home} imports {top}"
    if top != ROOT:
        allowed = layer.third_party
        if allowed is None or top in sys.stdlib_module_names or top in allowed:
            return ""
        return f"{key} imports only the standard library" + "".join(f", {a}" for a in allowed)
    if name == ROOT:
        return ""
    target = layer_of(name, layers)
    if target is not None and _package(name) != _package(module) and levels[target] >= levels[key]:
        return f"level {levels[key]} imports from level {levels[target]}, not below"
    if target == key or _within(name, layer.may_import):
        return ""
    if _within(name, layer.typing_only):
        return "" if imp.where == "typing" else f"{key} imports {name} only under TYPE_CHECKING"
    return f"{key} may not import {name}"


def violations(
    table: Mapping[str, Iterable[Import]],
    layers: Mapping[str, Layer] = LAYERS,
    levels: Mapping[str, int] = LEVELS,
    exceptions: Mapping[tuple[str, str], str] = EXCEPTIONS,
) -> list[str]:
    """Every import of ``table`` (module -> imports) that breaks its layer's rule or level."""
    out = []
    for module, imports in sorted(table.items()):
        key = layer_of(module, layers)
        if key is None:
            out.append(f"{module} belongs to no layer: add it to LAYERS")
            continue
        for imp in imports:
            problem = _problem(module, key, imp, layers, levels)
            if problem and (module, imp.name) not in exceptions:
                out.append(f"{module}:{imp.line} imports {imp.name} ({imp.where}): {problem}")
    return out


# -- the tests ------------------------------------------------------------------------------------


def circle(table: Mapping[str, Iterable[Import]]) -> list[str]:
    """A circle of imports among ``table``'s modules (each import counted, wherever it stands:
    inside a function or under TYPE_CHECKING too), as the modules around it; empty if none."""
    graph = {
        module: {imp.name for imp in imps if imp.name in table and imp.name != module}
        for module, imps in table.items()
    }
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as exc:
        return list(exc.args[1])
    return []


def test_no_module_imports_itself_round_a_circle() -> None:
    """Issue 33: no circle of imports, however it is hidden (a function-level import, an import
    under TYPE_CHECKING): the structure drawing of the backend is a tree of levels."""
    assert circle(backend_imports()) == []


#: the most lines a module of backend/ holds (issue 33: a file longer holds more than one room)
MAX_LINES = 700


def test_no_backend_module_is_longer_than_a_room() -> None:
    long = {
        str(p.relative_to(BACKEND.parent)): n
        for p in BACKEND.rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert long == {}, f"split by what they do: {long}"


def test_the_circle_finder_finds_one() -> None:
    table = {
        "backend.a": [Import("backend.b", "module")],
        "backend.b": [Import("backend.c", "function")],
        "backend.c": [Import("backend.a", "typing")],
        "backend.d": [Import("backend.a", "module")],
    }
    assert set(circle(table)) == {"backend.a", "backend.b", "backend.c"}
    assert circle({**table, "backend.c": []}) == []


def test_every_backend_module_is_in_a_layer() -> None:
    table = backend_imports()
    assert len(table) > 50
    assert [m for m in table if layer_of(m) is None] == []


def test_backend_imports_follow_the_layers() -> None:
    assert violations(backend_imports()) == []


def test_every_layer_has_a_level() -> None:
    assert set(LEVELS) == set(LAYERS)


def test_the_checker_catches_an_import_up_the_levels() -> None:
    """Even where a layer's list would let it, an import may not go up (or across) a level."""
    services = LAYERS["backend.services"]
    lax = {**LAYERS, "backend.services": Layer(may_import=(*services.may_import, "backend.api"))}
    assert violations({"backend.services.x": [Import("backend.api.deps", "function")]}, lax) != []
    assert violations({"backend.services.x": [Import("backend.core.db", "module")]}, lax) == []


def test_each_exception_still_happens() -> None:
    table = backend_imports()
    for module, name in EXCEPTIONS:
        assert name in {i.name for i in table.get(module, [])}, f"remove {(module, name)}"


def test_the_registry_loads_only_device_modules() -> None:
    """``register`` is reached through ``importlib`` (invisible to ``ast``): each built-in it
    loads is a device module, so the dynamic import stays inside the devices layer."""
    from backend.devices.registry import BUILTIN

    assert BUILTIN
    assert {layer_of(m) for m in BUILTIN} == {"backend.devices"}
    assert all(_is_backend_module(m) for m in BUILTIN)


def test_imports_are_found_wherever_they_stand() -> None:
    source = """
from __future__ import annotations
import numpy as np
from typing import TYPE_CHECKING
from backend.sim import cohort, StopFlag
from . import loop
if TYPE_CHECKING:
    from backend.safety import SafetyLimits
else:
    import json
class Holder:
    def method(self):
        import mujoco
async def coroutine():
    from ..vocabulary.kinds import Device
    if TYPE_CHECKING:
        import backend.models
"""
    found = {(i.name, i.where) for i in imports_in(source, "backend.sim.example")}
    assert found == {
        ("__future__", "module"),
        ("numpy", "module"),
        ("typing", "module"),
        ("backend.sim", "module"),
        ("backend.sim.cohort", "module"),
        ("backend.sim.loop", "module"),
        ("backend.safety", "typing"),
        ("json", "module"),
        ("mujoco", "function"),
        ("backend.vocabulary.kinds", "function"),
        ("backend.models", "typing"),
    }


BROKEN = [
    ("backend.controller.fasf", Import("backend.models", "function")),
    ("backend.controller.fasf", Import("time", "module")),
    ("backend.controller.fasf", Import("sqlalchemy", "module")),
    ("backend.safety", Import("backend.controller.fasf", "module")),
    ("backend.vocabulary.kinds", Import("numpy", "module")),
    ("backend.vocabulary.declare", Import("backend.devices.registry", "module")),
    ("backend.devices.registry", Import("backend.sim.loop", "module")),
    ("backend.devices.registry", Import("backend.sim.loop", "function")),
    ("backend.sim.loop", Import("backend.models", "module")),
    ("backend.sim.loop", Import("backend.devices.registry", "function")),
    ("backend.sim.loop", Import("rerun", "module")),
    ("backend.models", Import("backend.sim.cohort", "function")),
    ("backend.models", Import("backend.services.sessions", "module")),
    ("backend.api.routes.sessions", Import("mujoco", "function")),
    ("backend.api.routes.sessions", Import("backend.sim.plant", "function")),
    ("backend.api.routes.trials", Import("backend.sim.signal_codec", "module")),
    ("backend.api.routes.trials", Import("backend.devices.play", "module")),
    ("backend.reports.pdf", Import("sqlalchemy.orm", "module")),
    ("backend.reports.pdf", Import("fastapi", "function")),
    ("backend.reports.pdf", Import("backend.models", "module")),
    ("backend.runtime.manager", Import("backend.api.deps", "function")),
    ("backend.services.sessions", Import("backend.runtime.manager", "function")),
    ("backend.cli", Import("mujoco", "function")),
    ("backend.api.denied", Import("backend.cli", "function")),
]


@pytest.mark.parametrize(("module", "imp"), BROKEN, ids=[f"{m}>{i.name}" for m, i in BROKEN])
def test_the_checker_catches_each_rule(module: str, imp: Import) -> None:
    assert len(violations({module: [imp]})) == 1


def test_the_checker_lets_the_allowed_through() -> None:
    allowed = {
        "backend.devices.registry": [Import("backend.sim.loop", "typing")],
        "backend.devices.exoskeleton": [Import("backend.sim.plant", "module")],
        "backend.sim.plant": [
            Import("mujoco", "module"),
            Import("backend.controller.lqgi", "module"),
        ],
        "backend.controller.fasf": [Import("numpy.typing", "module"), Import("math", "module")],
        "backend.api.denied": [Import("backend.main", "function")],  # a listed exception
        "backend.main": [Import("backend.api.routes", "module")],
    }
    listed = {("backend.api.denied", "backend.main"): "made up for this test"}
    assert violations(allowed, exceptions=listed) == []
    assert len(violations(allowed, exceptions={})) == 1


def test_the_checker_reports_a_module_in_no_layer() -> None:
    layers = {k: v for k, v in LAYERS.items() if k != "backend.viz"}
    assert violations({"backend.viz.recording": [Import("numpy", "module")]}, layers) != []
