"""The slowest tests printed at the end of ``make test`` (scripts/slowest.py, issue 33), read
from its passes' JUnit reports."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "slowest.py"


def _report(path: Path, cases: dict[str, float]) -> Path:
    rows = "".join(
        f'<testcase classname="tests.x" name="{n}" time="{t}"/>' for n, t in cases.items()
    )
    path.write_text(f'<testsuites><testsuite name="pytest">{rows}</testsuite></testsuites>')
    return path


def test_the_slowest_of_every_pass_longest_first(tmp_path: Path) -> None:
    a = _report(tmp_path / "parallel.xml", {"quick": 0.2, "soak": 190.0, "browser": 31.5})
    b = _report(tmp_path / "timing.xml", {"estop": 12.0})
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "2", str(a), str(b)], capture_output=True, text=True
    )
    assert out.returncode == 0
    lines = out.stdout.splitlines()
    assert "2 slowest" in lines[0]
    assert lines[1].split() == ["190.0", "tests.x::soak"]
    assert lines[2].split() == ["31.5", "tests.x::browser"] and len(lines) == 3


def test_no_report_says_so_and_does_not_fail(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "15", str(tmp_path / "none.xml")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0 and "no test report" in out.stdout
