"""The slowest tests of a ``make test`` run, from its passes' JUnit reports (setup, call and
teardown together), printed at the end of the run: ``python scripts/slowest.py N REPORT...``."""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path


def slowest(reports: list[Path], n: int) -> list[tuple[float, str]]:
    """The ``n`` longest test cases of ``reports`` (seconds, name), longest first."""
    cases = []
    for report in reports:
        for case in ET.parse(report).getroot().iter("testcase"):
            name = f"{case.get('classname', '')}::{case.get('name', '')}"
            cases.append((float(case.get("time") or 0.0), name))
    return sorted(cases, reverse=True)[:n]


def main(argv: list[str]) -> int:
    n, reports = int(argv[0]), [Path(a) for a in argv[1:] if Path(a).is_file()]
    if not reports:
        print("no test report to read the durations from")
        return 0
    print(f"the {n} slowest tests of this run (s, setup and teardown included):")
    for seconds, name in slowest(reports, n):
        print(f"  {seconds:7.1f}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
