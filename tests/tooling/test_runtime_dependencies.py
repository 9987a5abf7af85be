"""What the service imports is installed without the dev and native groups (the Docker image
runs ``uv sync --frozen --no-default-groups``): every third-party import of backend/ maps to a
distribution in ``uv export --no-default-groups``. A package an optional extra names (Ray, for
the population study's cluster engine; not the packages it pulls in) may be imported only inside
a function, so that the service imports and runs without it; a test of the study checks the
message it gives when it is missing. (The check itself reads the installed distributions: it
runs where ``make test`` installed the extra.)"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from importlib.metadata import packages_distributions
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[2]


def _canon(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _runtime() -> set[str]:
    """The distributions the service is installed with (no dev or native group, no extra)."""
    uv = shutil.which("uv")
    assert uv, "uv is missing (make test bootstraps it)"
    out = subprocess.run(
        [
            uv,
            "export",
            "--frozen",
            "--no-default-groups",
            "--no-hashes",
            "--no-header",
            "--no-emit-project",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {_canon(line.split("==")[0]) for line in out.splitlines() if "==" in line}


def _imports(tree: ast.Module) -> Iterator[tuple[str, bool]]:
    """Every absolute import's top-level name, and whether it is inside a function."""
    lazy: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            lazy.update(id(inner) for inner in ast.walk(node) if inner is not node)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        else:
            continue
        for name in names:
            yield name.split(".")[0], id(node) in lazy


def _extras() -> set[str]:
    """The distributions the project's optional extras name themselves (not what they pull
    in: Ray's own dependencies are no licence to import them)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return {
        _canon(Requirement(spec).name)
        for specs in project.get("optional-dependencies", {}).values()
        for spec in specs
    }


def test_backend_imports_only_runtime_dependencies() -> None:
    runtime = _runtime()
    extras = _extras()
    assert "ray" in extras - runtime, "the ray extra is expected to add Ray"
    dists = packages_distributions()
    stdlib = sys.stdlib_module_names
    missing: dict[str, str] = {}
    for path in (ROOT / "backend").rglob("*.py"):
        for top, in_function in _imports(ast.parse(path.read_text())):
            if top in stdlib or top == "backend":
                continue
            owners = {_canon(d) for d in dists.get(top, [])}
            assert owners, f"{path}: imports {top}, which no installed distribution provides"
            if owners & runtime or (in_function and owners & extras):
                continue
            missing[top] = str(path.relative_to(ROOT))
    assert not missing, f"imported by the service but only in the dev group: {missing}"
