"""Fit seed 1's case studies (Table 8) to the one figure each is fitted to: its evaluation FA.

Each case (``backend.sim.cohort.seed1_cases``) is placed on the impairment scale between the two
classes of its template (``backend.sim.cohort.impairment``): a bisection on that level, the
evaluation trial (trial 1, unassisted, seed 0) run in the simulator at each step, until the
evaluation FA matches the paper's (12 halvings of the interval). FA rises with the level (a more
able patient scores higher), so the bisection converges; where FA jumps across the paper's value
(a trial that fails a phase ends there and its phases never reached count as wholly missed), the
case goes to the side of the jump nearer the paper's FA and the residual shows the jump. A case
whose paper FA is 0 is placed at the most able level that still scores 0 (to 0.05): FA 0 is the
floor of the scale, reached by any patient too weak to do the task, so "the most able of them" is
the one point the paper pins down; where every level of the template scores 0 the case sits at
the template's most able end, and where even its least able level scores above 0.05, at that
level (the residual says so).

Nothing else is fitted: the assistance and the times of Table 8 are predictions, compared in
``reachassist study seed1``'s report. Writes ``backend/sim/seed1_cases.json`` (level, the
evaluation FA there, and the residual) and prints the fit.

    uv run python scripts/fit_seed1_cases.py [--halvings 12] [--workers 2]

(the script calls :func:`main` here).
"""

from __future__ import annotations

import argparse
import json

from backend.devices.play import run_protocol
from backend.sim.cohort import CASE_FIT_FILE, Seed1Case, seed1_cases
from backend.studies.workers import study_pool

ZERO_TOLERANCE = 0.05


def evaluation_fa(case: Seed1Case, level: float, seed: int = 0) -> float:
    """The evaluation FA of ``case`` placed at ``level`` (the study's trial 1, unassisted)."""
    r = run_protocol(case.task, case.patient(level), "fasf_aan", trials=1, seed=seed)
    return float(r.trials[0].result.fa)


def fit(case: Seed1Case, halvings: int) -> dict[str, float]:
    lo, hi = (float(x) for x in case.template)
    target = case.paper_fa
    for _ in range(halvings):
        mid = 0.5 * (lo + hi)
        fa = evaluation_fa(case, mid)
        below = fa <= ZERO_TOLERANCE if target == 0.0 else fa < target
        lo, hi = (mid, hi) if below else (lo, mid)
    if target == 0.0:
        level, fa = lo, evaluation_fa(case, lo)
    else:
        # FA can jump across the target (a trial that fails a phase ends there, and the phases
        # it never reached count as wholly missed): the side nearer the paper's FA
        level, fa = min(
            ((x, evaluation_fa(case, x)) for x in (lo, hi)), key=lambda p: abs(p[1] - target)
        )
    return {"level": round(level, 5), "fa": round(fa, 4), "residual": round(fa - target, 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--halvings", type=int, default=12)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    cases = seed1_cases()
    with study_pool(args.workers) as pool:
        fits = list(pool.map(fit, cases, [args.halvings] * len(cases)))
    out = {c.id: f for c, f in zip(cases, fits, strict=True)}
    for c, f in zip(cases, fits, strict=True):
        print(
            f"{c.id:16s} {c.task:15s} paper FA {c.paper_fa:4.2f}  level {f['level']:.4f}  "
            f"FA {f['fa']:.3f}  residual {f['residual']:+.3f}"
        )
    CASE_FIT_FILE.write_text(json.dumps(out, indent=2) + "\n")
    print(f"written {CASE_FIT_FILE}")
