"""The simulator's command line: simulate (table, JSON, Rerun recording) and cohort list."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN / "reachassist"), *args], capture_output=True, text=True, timeout=300, check=False
    )


def test_simulate_prints_table_and_writes_json_and_rrd(tmp_path: Path) -> None:
    out_json, out_rrd = tmp_path / "r.json", tmp_path / "r.rrd"
    p = run(
        "simulate",
        "--task",
        "table_to_mouth",
        "--patient",
        "P07",
        "--controller",
        "fasf_aan",
        "--trials",
        "2",
        "--seed",
        "3",
        "--json",
        str(out_json),
        "--rrd",
        str(out_rrd),
    )
    assert p.returncode == 0, p.stderr
    assert "index kind" in " ".join(p.stdout.split()) and "evaluation" in p.stdout
    assert "fa" in p.stdout.split()
    assert "trial" in p.stderr  # the progress bar
    data = json.loads(out_json.read_text())
    assert data["patient_id"] == "P07" and data["seed"] == 3 and len(data["trials"]) == 2
    verify = subprocess.run(
        [str(BIN / "rerun"), "rrd", "verify", str(out_rrd)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr


def test_simulate_circle_prints_laps() -> None:
    p = run(
        "simulate",
        "--task",
        "circle_tracking",
        "--patient",
        "S01",
        "--controller",
        "motion_trend",
        "--trials",
        "3",
        "--quiet",
    )
    assert p.returncode == 0, p.stderr
    assert "mae_mm" in p.stdout and "poor" in p.stdout


def test_simulate_refuses_bad_input_with_a_message() -> None:
    p = run(
        "simulate",
        "--task",
        "table_to_mouth",
        "--patient",
        "P01",
        "--controller",
        "fasf_aan",
        "--param",
        "tau0=20",
        "--quiet",
    )
    assert p.returncode == 2 and "tau0 must lie" in p.stderr
    p = run("simulate", "--task", "table_to_mouth", "--patient", "Z9", "--controller", "none")
    assert p.returncode == 2 and "unknown virtual patient" in p.stderr


def test_cohort_list() -> None:
    p = run("cohort", "list")
    assert p.returncode == 0
    lines = p.stdout.splitlines()
    assert "seed1: 15 virtual patients" in lines
    assert "seed2: 8 virtual patients" in lines
    assert sum(line.strip().startswith("P") for line in lines) == 15
    assert sum(line.strip().startswith("S0") for line in lines) == 8
    assert "seed1-cases: 8 virtual patients" in lines
    assert sum(line.strip().startswith(("C1-", "C2-")) for line in lines) == 8


def test_cohort_list_draws_a_population_on_request() -> None:
    p = run("cohort", "list", "population", "--n", "12", "--seed", "4")
    assert p.returncode == 0
    lines = p.stdout.splitlines()
    assert "population: 12 virtual patients" in lines
    assert sum(line.strip().startswith("V0") for line in lines) == 12
    assert p.stdout == run("cohort", "list", "population", "--n", "12", "--seed", "4").stdout
    assert "population" not in run("cohort", "list").stdout  # only when asked
