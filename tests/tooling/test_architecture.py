"""The one-way dependencies of architecture.md, checked by parsing imports."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

BACKEND = Path(__file__).resolve().parents[2] / "backend"


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def modules(package: str) -> list[Path]:
    root = BACKEND / package
    return sorted(root.rglob("*.py")) if root.is_dir() else [BACKEND / f"{package}.py"]


# package -> what it may import from backend (besides itself)
ALLOWED = {
    "controller": set(),
    "safety": {"backend.controller"},
    "sim": {"backend.controller", "backend.safety"},
    "reports": set(),
}
THIRD_PARTY_FORBIDDEN = {
    "controller": {"mujoco", "sqlalchemy", "fastapi", "rerun", "time", "logging", "random"},
    "api": {"mujoco"},
}


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_backend_imports_are_one_way(package: str) -> None:
    for path in modules(package):
        if not path.exists():
            continue
        for name in imports_of(path):
            if not name.startswith("backend"):
                continue
            if name.startswith(f"backend.{package}") or name == "backend":
                continue
            assert any(name.startswith(a) for a in ALLOWED[package]), f"{path}: imports {name}"


@pytest.mark.parametrize("package", sorted(THIRD_PARTY_FORBIDDEN))
def test_forbidden_imports(package: str) -> None:
    for path in modules(package):
        for name in imports_of(path):
            top = name.split(".")[0]
            assert top not in THIRD_PARTY_FORBIDDEN[package], f"{path}: imports {name}"


def test_only_sim_imports_mujoco() -> None:
    for path in BACKEND.rglob("*.py"):
        if (BACKEND / "sim") in path.parents:
            continue
        assert "mujoco" not in {n.split(".")[0] for n in imports_of(path)}, path


def test_controller_package_exists_with_public_modules() -> None:
    names = {p.stem for p in modules("controller")}
    assert {"fasf", "torque_map", "lqgi", "automaton", "motion_trend", "admittance"} <= names
