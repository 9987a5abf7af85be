"""Fit seed 1's case studies to their evaluation FA (``backend.studies.case_fit``, documented
there and in docs/simulator.md); writes ``backend/sim/seed1_cases.json``.

    uv run python scripts/fit_seed1_cases.py [--halvings 12] [--workers 2]
"""

from backend.studies.case_fit import main

if __name__ == "__main__":
    main()
