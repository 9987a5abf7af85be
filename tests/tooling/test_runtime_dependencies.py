"""What the service imports is installed without the dev and native groups (the Docker image
runs ``uv sync --frozen --no-default-groups``): every third-party import of backend/ maps to a
distribution in ``uv export --no-default-groups``."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _canon(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def test_backend_imports_only_runtime_dependencies() -> None:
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
    runtime = {_canon(line.split("==")[0]) for line in out.splitlines() if "==" in line}
    dists = packages_distributions()
    stdlib = sys.stdlib_module_names
    missing: dict[str, str] = {}
    for path in (ROOT / "backend").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            for name in names:
                top = name.split(".")[0]
                if top in stdlib or top == "backend":
                    continue
                owners = {_canon(d) for d in dists.get(top, [])}
                assert owners, f"{path}: imports {top}, which no installed distribution provides"
                if not owners & runtime:
                    missing[top] = str(path.relative_to(ROOT))
    assert not missing, f"imported by the service but only in the dev group: {missing}"
