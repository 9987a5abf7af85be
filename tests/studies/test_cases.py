"""Seed 1's case studies as virtual patients (issue 19, point 2): fitted to their evaluation FA
only, by the documented bisection, and the fit holds in the simulator as it is now."""

from __future__ import annotations

import pytest

from backend.sim.cohort import TABLE_7_BY_PATIENT, by_id, impairment, seed1_cases
from backend.studies.case_fit import ZERO_TOLERANCE, evaluation_fa

#: the fit's precision where FA is continuous in the level (12 halvings, the FA's slope there)
RESIDUAL = 0.15
#: the step of the last halving (the templates span at most two classes)
LAST_STEP = 2.0 / 2**12


def test_eight_cases_with_table_7s_patients_and_table_8s_figures() -> None:
    cases = seed1_cases()
    assert [c.id for c in cases] == [
        "C1-severe-1-T1",
        "C1-severe-2-T1",
        "C2-mild-1-T1",
        "C2-mild-2-T1",
        "C1-severe-1-T2",
        "C1-severe-2-T2",
        "C2-mild-1-T2",
        "C2-mild-2-T2",
    ]
    assert [c.paper_patient for c in cases] == [5, 6, 9, 10, 7, 8, 11, 12]
    assert [c.paper_fa for c in cases] == [0.0, 1.0, 2.1, 1.8, 0.0, 1.0, 2.2, 2.5]
    # the reference rating from the paper's words (severe 1: none, severe 2: some, mild: 2)
    assert [c.patient().clinical_rating for c in cases] == [0, 1, 2, 2, 0, 1, 2, 2]
    for c in cases:
        p = c.patient()
        assert (p.age, p.weight_kg) == TABLE_7_BY_PATIENT[c.paper_patient]
        assert by_id(c.id) == p and by_id(c.id.lower()) == p
        lo, hi = c.template
        assert lo <= c.level <= hi, c.id
        assert all(e.torque_pct > 0 and e.time_s > 0 for e in c.table8)


def test_each_case_is_fitted_to_its_evaluation_fa() -> None:
    """Within RESIDUAL of the paper's FA, or as near as the scale allows: at its least able
    level for a paper FA of 0 (the weakest class still moves a little in pick-and-place's
    half-range first phase), or beside a jump of the FA across the paper's value (a trial that
    fails a phase ends there), which the simulator shows one halving further on."""
    for c in seed1_cases():
        if c.paper_fa == 0.0:
            assert c.fit_fa <= ZERO_TOLERANCE or c.level == c.template[0], c.id
            assert c.fit_fa <= RESIDUAL, c.id
        elif abs(c.fit_fa - c.paper_fa) > RESIDUAL:
            step = LAST_STEP if c.fit_fa < c.paper_fa else -LAST_STEP
            other = evaluation_fa(c, c.level + step)
            assert (other - c.paper_fa) * (c.fit_fa - c.paper_fa) < 0, (c.id, c.fit_fa, other)
            assert abs(other - c.paper_fa) >= abs(c.fit_fa - c.paper_fa), (c.id, other)


@pytest.mark.parametrize("case_id", ["C2-mild-1-T1", "C2-mild-2-T2", "C1-severe-2-T2"])
def test_the_stored_fit_is_what_the_simulator_gives_now(case_id: str) -> None:
    """Re-run the evaluation trial at the stored level: the fit file is current (a change to the
    patient model must re-run scripts/fit_seed1_cases.py)."""
    case = next(c for c in seed1_cases() if c.id == case_id)
    assert evaluation_fa(case, case.level) == pytest.approx(case.fit_fa, abs=0.02)


def test_the_impairment_scale_runs_through_the_classes() -> None:
    from backend.sim.cohort import CLASSES

    for k in range(4):
        assert impairment(float(k)) == pytest.approx(CLASSES[k])
    mid = impairment(1.5)
    assert CLASSES[1]["strength"] < mid["strength"] < CLASSES[2]["strength"]
    with pytest.raises(ValueError, match="level"):
        impairment(3.5)
