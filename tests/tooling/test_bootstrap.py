"""The two commands on a stock Debian/Ubuntu machine (scripts/bootstrap-uv.sh, the Makefile's `uv`).

A fresh machine has only the distribution's Python, which refuses `pip install --user` (PEP 668),
and no uv. The bootstrap runs here as a new user would meet it: `env -i` with a fresh HOME and a
PATH whose first Python is the distribution's, in a copy of the repository's tracked files.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DISTRO_PYTHON = Path("/usr/bin/python3")
# the PATH: no pyenv, no ~/.local/bin
STOCK_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"


def _tracked_copy(dest: Path) -> Path:
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.split(b"\0")
    for name in filter(None, files):
        src = ROOT / os.fsdecode(name)
        if src.is_file():
            target = dest / os.fsdecode(name)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)
    # the working copy's versions of the files under test (they may be uncommitted)
    for rel in ("Makefile", "scripts/bootstrap-uv.sh", "pyproject.toml", "uv.lock"):
        shutil.copy2(ROOT / rel, dest / rel)
    return dest


def _stock(cmd: list[str], cwd: Path, home: Path, path: str, **extra: str):
    env = {"HOME": str(home), "PATH": path, **extra}
    return subprocess.run(
        ["env", "-i", *(f"{k}={v}" for k, v in env.items()), *cmd],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def _uv_cache() -> str:
    """This machine's uv cache, so the locked wheels are not downloaded a second time."""
    done = subprocess.run(["uv", "cache", "dir"], capture_output=True, text=True, check=True)
    return done.stdout.strip()


@pytest.fixture
def distro_path() -> str:
    """The stock PATH, whose first Python is the distribution's (and no uv or pipx on it)."""
    assert DISTRO_PYTHON.exists(), "this test needs the distribution's /usr/bin/python3"
    found = shutil.which("python3", path=STOCK_PATH)
    assert found is not None
    assert Path(found).resolve() == DISTRO_PYTHON.resolve(), found
    return STOCK_PATH


def test_distribution_python_is_externally_managed() -> None:
    """The premise: the distribution's Python refuses user installs (the bootstrap must not
    use them)."""
    marker = subprocess.run(
        [str(DISTRO_PYTHON), "-c", "import sysconfig; print(sysconfig.get_path('stdlib'))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert (Path(marker) / "EXTERNALLY-MANAGED").exists()


def test_make_uv_bootstraps_uv_and_uv_sync_frozen_succeeds(
    tmp_path: Path, distro_path: str
) -> None:
    project = _tracked_copy(tmp_path / "project")
    home = tmp_path / "home"
    home.mkdir()
    for tool in ("uv", "pipx"):
        assert shutil.which(tool, path=distro_path) is None, f"{tool} on the stock PATH"

    done = _stock(["make", "uv"], project, home, distro_path)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("uv:")]
    assert len(lines) == 1, done.stdout
    assert "installed into a private environment" in lines[0], lines[0]
    uv = project / ".bootstrap" / "bin" / "uv"
    assert uv.exists()
    # the private environment was made from the distribution's Python, nothing went to HOME
    cfg = (project / ".bootstrap" / "venv" / "pyvenv.cfg").read_text()
    assert "home = /usr/bin" in cfg
    assert not (home / ".local" / "lib").exists()

    version = _stock([str(uv), "--version"], project, home, distro_path)
    assert version.returncode == 0
    assert version.stdout.startswith("uv ")

    # a second run uses what is there, and says so in one line
    again = _stock(["make", "uv"], project, home, distro_path)
    assert again.returncode == 0, again.stderr
    assert again.stdout.strip().splitlines()[-1].startswith(f"uv: using {uv}")

    synced = _stock(
        [str(uv), "sync", "--frozen"],
        project,
        home,
        distro_path,
        UV_CACHE_DIR=_uv_cache(),
        UV_SYSTEM_CERTS="1",
    )
    assert synced.returncode == 0, synced.stderr[-3000:]
    venv_python = project / ".venv" / "bin" / "python"
    probe = subprocess.run(
        [str(venv_python), "-c", "import backend, mujoco, fastapi, rerun; print('ok')"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert probe.stdout.strip() == "ok", probe.stderr


def test_without_venv_or_pipx_it_names_the_package_to_install(tmp_path: Path) -> None:
    """Debian's python3 without python3-venv: `-m venv` fails (no ensurepip)."""
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "python3").write_text(
        "#!/bin/sh\n"
        'echo "The virtual environment was not created successfully because ensurepip is not'
        ' available." >&2\nexit 1\n'
    )
    (fake / "python3").chmod(0o755)
    home = tmp_path / "home"
    home.mkdir()
    done = _stock(
        ["bash", str(ROOT / "scripts" / "bootstrap-uv.sh")],
        tmp_path,
        home,
        f"{fake}:{STOCK_PATH}",
        REACHASSIST_BOOTSTRAP_DIR=str(tmp_path / "boot"),
    )
    assert done.returncode == 1
    assert "python3-venv" in done.stderr
    assert "pipx" in done.stderr
    assert not (tmp_path / "boot" / "bin" / "uv").exists()
