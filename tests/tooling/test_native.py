"""The compiled 1 kHz loop (backend/native.py, scripts/build_native.py).

The suite runs on the compiled modules when they are current (``make test`` builds them and sets
REACHASSIST_REQUIRE_NATIVE=1); a build that no longer matches the sources must never be loaded;
and the compiled loop must compute exactly what the Python source says.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import backend.controller.lqgi
import backend.safety
import backend.sim.loop
from backend import native
from backend.devices.play import run_protocol

ROOT = Path(__file__).resolve().parents[2]
REQUIRED = os.environ.get("REACHASSIST_REQUIRE_NATIVE") == "1"


def _run(args: list[str], **env: str) -> subprocess.CompletedProcess[str]:
    """Run ``args`` in the project root with ``env`` (no REACHASSIST_NATIVE* of this process)."""
    full = {k: v for k, v in os.environ.items() if not k.startswith("REACHASSIST_NATIVE")}
    full.update(env)
    return subprocess.run(
        args, cwd=ROOT, env=full, capture_output=True, text=True, timeout=600, check=False
    )


def _python(code: str, **env: str) -> str:
    """Run ``code`` in a fresh interpreter (the finder is installed at the first import)."""
    done = _run([sys.executable, "-c", code], **env)
    assert done.returncode == 0, done.stderr
    return done.stdout


PROBE = (
    "import json, backend, backend.sim.loop as r\n"
    "s = backend.native.status()\n"
    "print(json.dumps({'active': s.active, 'reason': s.reason, 'file': r.__file__}))\n"
)


def test_the_suite_runs_the_compiled_loop_when_it_is_current() -> None:
    st = native.status()
    compiled = [backend.sim.loop, backend.controller.lqgi, backend.safety]
    if REQUIRED:
        assert st.active, st.describe()
    for mod in compiled:
        assert (str(mod.__file__).startswith(str(st.directory))) is st.active, mod.__file__
    if st.active:
        assert all(str(m.__file__).endswith((".so", ".pyd")) for m in compiled)


def test_a_stale_build_is_never_loaded(tmp_path: Path) -> None:
    # a manifest made from other sources: the modules run from the .py files
    (tmp_path / native.MANIFEST).write_text(
        json.dumps({"modules": list(native.MODULES), "sources_sha256": "0" * 64})
    )
    got = json.loads(_python(PROBE, REACHASSIST_NATIVE_DIR=str(tmp_path)))
    assert not got["active"]
    assert got["reason"].startswith("stale")
    assert got["file"].endswith("loop.py")


def test_an_incomplete_or_missing_build_is_not_loaded(tmp_path: Path) -> None:
    got = json.loads(_python(PROBE, REACHASSIST_NATIVE_DIR=str(tmp_path / "none")))
    assert not got["active"] and got["reason"].startswith("not built")
    (tmp_path / native.MANIFEST).write_text(
        json.dumps({"modules": list(native.MODULES), "sources_sha256": native.source_digest()})
    )
    got = json.loads(_python(PROBE, REACHASSIST_NATIVE_DIR=str(tmp_path)))
    assert not got["active"] and got["reason"].startswith("incomplete")
    assert got["file"].endswith("loop.py")


def test_the_digest_follows_every_source_the_build_depends_on(tmp_path: Path) -> None:
    names = {f.relative_to(ROOT).as_posix() for f in native.source_files()}
    for m in native.MODULES:
        assert m.replace(".", "/") + ".py" in names
    assert "backend/sim/tasks.py" in names  # typed against, not compiled
    assert len(native.source_digest()) == 64


def test_it_can_be_turned_off() -> None:
    got = json.loads(_python(PROBE, REACHASSIST_NATIVE="0"))
    assert not got["active"] and got["reason"] == "REACHASSIST_NATIVE=0"
    assert got["file"].endswith("loop.py")


def _protocol_json(task: str, patient: str, controller: str, trials: int) -> str:
    r = run_protocol(task, patient, controller, trials=trials, seed=3)
    d = r.to_dict()
    d.pop("wall_time_s", None)
    return json.dumps(d, sort_keys=True)


@pytest.mark.parametrize(
    ("task", "patient", "controller", "trials"),
    [("table_to_mouth", "P03", "fasf_aan", 2), ("circle_tracking", "S02", "motion_trend", 1)],
)
def test_compiled_and_interpreted_loops_compute_the_same(
    task: str, patient: str, controller: str, trials: int
) -> None:
    if REQUIRED:
        assert native.status().active
    here = _protocol_json(task, patient, controller, trials)
    code = (
        "import json, backend\n"
        "assert not backend.native.status().active\n"
        "from tests.tooling.test_native import _protocol_json\n"
        f"print(_protocol_json({task!r}, {patient!r}, {controller!r}, {trials}))\n"
    )
    there = _python(code, REACHASSIST_NATIVE="0").strip()
    assert json.loads(here) == json.loads(there)


def _build(out: Path, *flags: str) -> subprocess.CompletedProcess[str]:
    # a compiler that always fails: mypyc runs, the C build does not
    return _run(
        [sys.executable, "scripts/build_native.py", *flags],
        REACHASSIST_NATIVE_DIR=str(out),
        CC="/bin/false",
        LDSHARED="/bin/false",
    )


def test_a_failed_build_fails_make_test_and_leaves_no_build(tmp_path: Path) -> None:
    out = tmp_path / "native"
    strict = _build(out)
    assert strict.returncode == 1, strict.stdout + strict.stderr
    assert not out.exists() and not list(tmp_path.iterdir())  # nothing half-written
    # `make run` uses --optional: the service still starts, with the loop as Python
    optional = _build(out, "--optional")
    assert optional.returncode == 0
    assert "will run as Python" in optional.stderr
    assert not out.exists()


def test_the_loops_value_objects_pickle_and_copy_as_in_python() -> None:
    # compiled frozen dataclasses do not unpickle by themselves (mypyc/mypyc#1213); a study's
    # worker process receives patients and parameters this way
    import copy
    import pickle

    from backend.controller.automaton import AutomatonParams, TaskAutomaton
    from backend.controller.fasf_aan import FasfAanParams
    from backend.safety import SafetyLimits
    from backend.sim.actuators import Fault, FaultKind
    from backend.sim.cohort import by_id

    a = TaskAutomaton("table_to_mouth", AutomatonParams(range_of_motion=1.0, ntrials=1))
    t = 0.0
    while not a.trials and t < 60.0:  # one trial, moved by hand: the TrialResult and its phases
        t += 0.01
        a.update(t, t if t < 1.5 else max(0.0, 3.0 - t))  # up to the mouth and back
    values = [
        by_id("P07"),
        by_id("S03"),
        FasfAanParams(tau0=4.0),
        AutomatonParams(range_of_motion=1.2),
        SafetyLimits(command_limit=3.0, device_limit=10.0, position_ranges=((0.0, 1.0),)),
        Fault(FaultKind.NAN, "elbow_torque", 1.0, 2.0),
        a.trials[0],
        a.events[0],
        *a.phases,
    ]
    for v in values:
        assert pickle.loads(pickle.dumps(v)) == v, type(v)
        assert copy.deepcopy(v) == v, type(v)
    if native.status().active:
        assert str(type(values[0]).__module__) == "backend.sim.patient"
        assert str(sys.modules["backend.sim.patient"].__file__).endswith((".so", ".pyd"))
