"""The virtual cohorts against the papers' tables, and the patients' behaviour."""

from __future__ import annotations

import numpy as np
import pytest

from backend.sim.cohort import by_id, seed1, seed2
from backend.sim.patient import EndEffectorPatient, ExoPatient, VirtualPatient

TABLE_7 = [
    (65, 90),
    (75, 73),
    (32, 77),
    (42, 91),
    (57, 70),
    (81, 63),
    (66, 55),
    (80, 69),
    (67, 65),
    (27, 84),
    (42, 88),
    (65, 95),
    (55, 120),
    (51, 67),
    (66, 70),
]
TABLE_2 = [
    ("M", 26, 70, 1.80),
    ("M", 25, 78, 1.79),
    ("M", 25, 62, 1.70),
    ("M", 27, 68, 1.72),
    ("M", 28, 81, 1.79),
    ("M", 24, 75, 1.78),
    ("F", 25, 55, 1.65),
    ("F", 24, 51, 1.60),
]


def test_seed1_matches_table_7_and_spans_all_ratings() -> None:
    patients = seed1()
    assert [p.id for p in patients] == [f"P{i:02d}" for i in range(1, 16)]
    assert [(p.age, p.weight_kg) for p in patients] == TABLE_7
    ratings = [p.clinical_rating for p in patients]
    assert set(ratings) == {0, 1, 2, 3}
    assert all(p.rating_note.startswith(str(p.clinical_rating)) for p in patients)
    severe = [p for p in patients if p.clinical_rating == 0]
    mild = [p for p in patients if p.clinical_rating == 3]
    assert max(p.active_rom for p in severe) < 1.0 < min(p.active_rom for p in mild)


def test_seed2_matches_table_2() -> None:
    subjects = seed2()
    assert [(p.sex, p.age, p.weight_kg, p.height_m) for p in subjects] == TABLE_2
    assert all(p.clinical_rating is None for p in subjects)


def test_by_id_and_validation() -> None:
    assert by_id("p07").id == "P07"
    with pytest.raises(KeyError, match="unknown virtual patient"):
        by_id("X1")
    with pytest.raises(ValueError, match="slacking"):
        VirtualPatient("X", 40, "M", 70, 1.7, slacking=2.0)


def test_exo_patient_is_deterministic_and_slacks_with_assistance() -> None:
    p = by_id("P07")

    def hold_at_zero(assistance: float) -> list[float]:
        """The patient's torque over 10 s of a limb held at 0 while they reach for 1.5 rad."""
        h = ExoPatient(p, np.random.default_rng(1))
        h.cue(0.0, 0.0, 1, 1.5, 1.5)
        return [h.torque(k * 1e-3, 0.0, 0.0, 1.0, assistance, 3.5) for k in range(10_000)]

    ta, tb = hold_at_zero(0.0), hold_at_zero(0.0)
    assert ta == tb
    # by 8-10 s the intended angle is far ahead of the held limb: effort saturates
    assert np.mean(ta[8000:]) == pytest.approx(p.strength_nm, rel=0.05)
    # full assistance: effort falls by the slacking share
    tc = hold_at_zero(3.5)
    assert np.mean(tc[8000:]) == pytest.approx(p.strength_nm * (1 - p.slacking), rel=0.05)


def test_end_effector_modes() -> None:
    s = seed2()[0]
    h = EndEffectorPatient(s, np.random.default_rng(0), (0.0, 0.5, -0.05), 0.12)
    on_path = (0.12, 0.5, -0.05)
    f = [h.force(k * 0.008, on_path, (0.0, 0.0, 0.0), 0.008) for k in range(100)]
    assert f[-1][1] > 2.0  # active: pushes along the path (+y at angle 0)
    h.set_mode("poor")
    f = [h.force(1 + k * 0.008, on_path, (0.0, 0.0, 0.0), 0.008) for k in range(100)]
    assert f[-1][0] > 5.0  # pushes outward (+x at angle 0)
    h.set_mode("slacking")
    f = [h.force(2 + k * 0.008, on_path, (0.0, 0.0, 0.0), 0.008) for k in range(100)]
    assert f[-1][2] == pytest.approx(-s.arm_weight_n, abs=1.0)
    with pytest.raises(ValueError, match="mode"):
        h.set_mode("lazy")


def test_the_declared_cohort_ids_are_the_cohorts_patients() -> None:
    """``vocabulary.kinds.CohortId`` (what the API accepts) names exactly the patients
    ``sim.cohort`` defines, and each resolves."""
    from backend.sim.cohort import by_id, seed1, seed1_cases, seed2
    from backend.vocabulary.kinds import CohortId, values

    defined = [p.id for p in (*seed1(), *seed2())] + ["H00"] + [c.id for c in seed1_cases()]
    assert list(values(CohortId)) == defined
    assert all(by_id(c).id == c for c in values(CohortId))
