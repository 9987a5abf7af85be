"""The virtual cohorts of the two papers.

``seed1()``: P01-P15 with the ages and weights of seed 1, Table 7. Sex and height are not
reported there: sex ``U``, height from a body-mass index of 26 kg/m^2, clipped to 1.55-1.85 m.
Each patient's impairment is set from an impairment class, and the reference clinical rating
(ARAT-adapted 0-3) follows from that class with the sentence in ``rating_note``; nothing is
fitted to the paper's results. Strength is expressed against the torque the patient needs to
hold their own forearm, hand and the 340 g bottle level in the device (anthropometric model, less
the exoskeleton's spring balancer), so "cannot lift the forearm" means the same for a 55 kg and a
120 kg patient. Which patient gets which class: the paper names patients 1 and 3 as rated 3,
patients 2 and 4 as rated 1, and patients 5 and 6 as severely impaired (section V.B); the others
are spread so that each class has three or four patients.

``seed2()``: the eight healthy subjects of seed 2, Table 2 (sex, age, weight, height).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

from backend.sim.anthropometry import arm_segments
from backend.sim.models.exoskeleton import holding_torque_nm
from backend.sim.patient import VirtualPatient

G = 9.81

# seed 1, Table 7: (id, age, weight kg)
TABLE_7 = (
    (1, 65, 90),
    (2, 75, 73),
    (3, 32, 77),
    (4, 42, 91),
    (5, 57, 70),
    (6, 81, 63),
    (7, 66, 55),
    (8, 80, 69),
    (9, 67, 65),
    (10, 27, 84),
    (11, 42, 88),
    (12, 65, 95),
    (13, 55, 120),
    (14, 51, 67),
    (15, 66, 70),
)
# the impairment class (= reference rating) of each patient (see the module docstring)
RATING = {
    1: 3,
    2: 1,
    3: 3,
    4: 1,
    5: 0,
    6: 0,
    7: 2,
    8: 1,
    9: 2,
    10: 3,
    11: 2,
    12: 0,
    13: 1,
    14: 0,
    15: 2,
}

# impairment classes: strength ratio (x holding torque), active range (x lambda), movement time
# of a full-range phase (s), path error, spasticity (Nm s/rad), tone (Nm/rad), slacking, tremor
CLASSES = {
    3: dict(
        strength=3.5,
        active_rom=1.15,
        movement_time_s=7.0,
        path_error=0.03,
        spasticity_nms=0.05,
        tone_nm_per_rad=0.2,
        slacking=0.1,
        tremor_nm=0.0,
    ),
    2: dict(
        strength=1.8,
        active_rom=1.05,
        movement_time_s=14.0,
        path_error=0.06,
        spasticity_nms=0.3,
        tone_nm_per_rad=0.4,
        slacking=0.2,
        tremor_nm=0.05,
    ),
    1: dict(
        strength=1.25,
        active_rom=0.5,
        movement_time_s=30.0,
        path_error=0.12,
        spasticity_nms=0.8,
        tone_nm_per_rad=0.8,
        slacking=0.3,
        tremor_nm=0.1,
    ),
    0: dict(
        strength=0.45,
        active_rom=0.35,
        movement_time_s=40.0,
        path_error=0.2,
        spasticity_nms=1.5,
        tone_nm_per_rad=1.2,
        slacking=0.4,
        tremor_nm=0.15,
    ),
}
RATING_NOTE = {
    3: "3: lifts the forearm and bottle easily (3.5x the holding torque) and reaches past the "
    "full range with little path error, at a deliberate pace (7 s for a full unloaded reach): "
    "completes in 10-20 s.",
    2: "2: lifts the forearm (1.8x the holding torque) and reaches the full range, but slowly "
    "against the load (14 s for a full unloaded reach), with moderate spasticity and path "
    "error: completes in 25-45 s, faster with help.",
    1: "1: barely lifts the forearm (1.25x the holding torque); past half the range the "
    "antagonists co-contract and the movement slows to a stop: cannot finish a full-range "
    "phase without help.",
    0: "0: cannot lift the forearm against gravity (0.45x the holding torque) and moves about a "
    "third of the range with high tone and spasticity: cannot complete unassisted.",
}


def _height_from_weight(weight_kg: float) -> float:
    return round(min(1.85, max(1.55, math.sqrt(weight_kg / 26.0))), 2)


#: the class parameters interpolated geometrically between classes (the others linearly)
_GEOMETRIC = ("strength", "movement_time_s")


def impairment(level: float) -> dict[str, float]:
    """The impairment parameters at ``level`` on the class scale 0-3: a class's own at a whole
    number, in between the two classes around it (geometric for strength and movement time,
    linear for the rest). A case study is placed on this scale by its fit (:func:`seed1_cases`)."""
    if not (math.isfinite(level) and 0.0 <= level <= 3.0):
        raise ValueError(f"level must lie in [0, 3], got {level!r}")
    lo = min(int(level), 2)
    f = level - lo
    a, b = CLASSES[lo], CLASSES[lo + 1]
    out = {}
    for k in a:
        if k in _GEOMETRIC:
            out[k] = a[k] ** (1.0 - f) * b[k] ** f
        else:
            out[k] = a[k] + f * (b[k] - a[k])
    return out


def age_slowing(age: float) -> float:
    """The factor age puts on movement time: a documented, mild effect, from 1 at 30 years to
    1.2 (+20 %) at 80 and beyond."""
    return 1.0 + 0.2 * max(0.0, min(1.0, (age - 30) / 50))


def exo_patient(
    pid: str,
    age: int,
    weight: float,
    level: float,
    rating: int,
    rating_note: str,
    description: str,
    height: float | None = None,
) -> VirtualPatient:
    c = impairment(level)
    height = _height_from_weight(weight) if height is None else height
    slow = age_slowing(age)
    return VirtualPatient(
        id=pid,
        age=age,
        sex="U",
        weight_kg=float(weight),
        height_m=height,
        clinical_rating=rating,
        rating_note=rating_note,
        description=description,
        strength_nm=round(c["strength"] * holding_torque_nm(weight, height), 3),
        active_rom=round(c["active_rom"], 4),
        movement_time_s=round(c["movement_time_s"] * slow, 2),
        path_error=round(c["path_error"], 4),
        spasticity_nms=round(c["spasticity_nms"], 4),
        tone_nm_per_rad=round(c["tone_nm_per_rad"], 4),
        slacking=round(c["slacking"], 4),
        tremor_nm=round(c["tremor_nm"], 4),
        reaction_delay_s=round(0.3 + 0.1 * (3.0 - level), 4),
        fatigue_per_trial=0.01,
        learning_per_trial=0.02,
    )


def seed1() -> list[VirtualPatient]:
    """The 15 post-stroke virtual patients of seed 1 (Table 7), P01 ... P15."""
    return [
        exo_patient(
            f"P{pid:02d}",
            age,
            weight,
            float(RATING[pid]),
            RATING[pid],
            RATING_NOTE[RATING[pid]],
            "right hemiplegia after a stroke",  # seed 1 Table 7
        )
        for pid, age, weight in TABLE_7
    ]


@dataclass(frozen=True)
class Table8Entry:
    """One line of seed 1's Table 8 (the paper's figures, never fitted).

    ``phase``: the movement state the line is of (``Q1`` ...), or None for the whole trial;
    ``torque_nm``: the average assistance as printed, signed in the paper's convention (None
    where it prints "±"); ``time_s`` with ``time_more_than`` where it prints "> 30s"."""

    phase: str | None
    torque_nm: float | None
    torque_pct: float
    time_s: float
    time_more_than: bool = False


@dataclass(frozen=True)
class Seed1Case:
    """A case study of seed 1 (section V.B.2-5, Table 8) as a virtual patient.

    Only ``paper_fa`` (the case's evaluation FA on its task) is fitted, by placing the patient on
    the impairment scale (``level``, :func:`impairment`) with the bisection of
    ``scripts/fit_seed1_cases.py``; ``fit_fa`` is the evaluation FA at that level (seed 0), so
    ``fit_fa - paper_fa`` is the fit's residual. Table 8's assistance and times are predictions,
    compared in the seed-1 study's report."""

    id: str
    task: str
    case: str
    paper_patient: int
    paper_fa: float
    template: tuple[int, int]  # the two classes the fit searches between
    table8: tuple[Table8Entry, ...]
    #: the paper's average assistance per phase where it gives one (N·m, its signs)
    paper_phase_torque_nm: tuple[tuple[str, float], ...] = ()
    level: float = 0.0
    fit_fa: float = float("nan")

    def patient(self, level: float | None = None) -> VirtualPatient:
        age, weight = TABLE_7_BY_PATIENT[self.paper_patient]
        lv = self.level if level is None else level
        rating = CASE_RATING[self.case]
        note = (
            f"A case study of the FASF-AAN paper ({self.case.lower()}, {TASK_WORDS[self.task]}; "
            f"its patient {self.paper_patient}): functional ability {self.paper_fa:g} at the "
            "first, unassisted trial"
        )
        return exo_patient(self.id, age, weight, lv, rating, note, CASE_WORDS[self.case])


TABLE_7_BY_PATIENT = {pid: (age, weight) for pid, age, weight in TABLE_7}
TASK_WORDS = {"pick_and_place": "pick-and-place", "table_to_mouth": "table-to-mouth"}
#: the reference rating of a case, from the paper's own words: its severe 1 shows "no functional
#: capability" (0), its severe 2 "some" (1), its mild cases complete the task, not fast (2)
CASE_RATING = {"Severe 1": 0, "Severe 2": 1, "Mild 1": 2, "Mild 2": 2}
#: the sign of the paper's torques against the simulator's, by task: pick-and-place's adduction is
#: positive in both; the paper's elbow flexion is negative, the simulator's positive
PAPER_SIGN = {"pick_and_place": 1.0, "table_to_mouth": -1.0}
CASE_WORDS = {
    "Severe 1": "right hemiplegia after a stroke; barely moves the arm",
    "Severe 2": "right hemiplegia after a stroke; moves part of the way, cannot finish",
    "Mild 1": "right hemiplegia after a stroke; finishes the task, slowly",
    "Mild 2": "right hemiplegia after a stroke; finishes the task, slowly",
}
_E = Table8Entry
#: seed 1, section V.B.2-5 and Table 8. Pick-and-place: "phase 1" of the severe cases is Q1
#: (assisted after 30 s), "phase 2" Q2 (after 60 s); adduction is positive. Table-to-mouth: the
#: paper's flexion is negative (this simulator's flexion is positive).
_CASES = (
    Seed1Case(
        "C1-severe-1-T1",
        "pick_and_place",
        "Severe 1",
        5,
        0.0,
        (0, 1),
        (_E("Q1", 3.00, 85.71, 30.0, True), _E("Q2", -3.40, 97.14, 60.0, True)),
    ),
    Seed1Case(
        "C1-severe-2-T1",
        "pick_and_place",
        "Severe 2",
        6,
        1.0,
        (0, 2),
        (_E("Q1", 2.8, 80.00, 30.0), _E("Q2", -3.01, 86.00, 60.0)),
    ),
    Seed1Case(
        "C2-mild-1-T1",
        "pick_and_place",
        "Mild 1",
        9,
        2.1,
        (1, 3),
        (_E(None, None, 16.57, 16.0),),
    ),
    Seed1Case(
        "C2-mild-2-T1",
        "pick_and_place",
        "Mild 2",
        10,
        1.8,
        (1, 3),
        (_E(None, None, 24.85, 21.0),),
    ),
    Seed1Case(
        "C1-severe-1-T2",
        "table_to_mouth",
        "Severe 1",
        7,
        0.0,
        (0, 1),
        (_E("Q4", -2.89, 82.57, 60.0, True),),
    ),
    Seed1Case(
        "C1-severe-2-T2",
        "table_to_mouth",
        "Severe 2",
        8,
        1.0,
        (0, 2),
        (_E("Q4", -2.63, 75.14, 60.0),),
    ),
    Seed1Case(
        "C2-mild-1-T2",
        "table_to_mouth",
        "Mild 1",
        11,
        2.2,
        (1, 3),
        (_E(None, 0.40, 11.42, 14.0),),
        (("Q4", -0.33), ("Q5", 0.40)),
    ),
    Seed1Case(
        "C2-mild-2-T2",
        "table_to_mouth",
        "Mild 2",
        12,
        2.5,
        (1, 3),
        (_E(None, None, 5.43, 11.0),),
        (("Q4", -0.19), ("Q5", 0.20)),
    ),
)
#: ``scripts/fit_seed1_cases.py`` writes the fitted levels here (id -> level, evaluation FA)
CASE_FIT_FILE = Path(__file__).with_name("seed1_cases.json")


@functools.cache
def _case_fits() -> dict[str, dict[str, float]]:
    """The stored fit, read once (the cohort is resolved per request and per protocol)."""
    return json.loads(CASE_FIT_FILE.read_text()) if CASE_FIT_FILE.exists() else {}


def seed1_cases() -> list[Seed1Case]:
    """Seed 1's eight case studies (Table 8), fitted: ids ``C1-severe-1-T1`` ... (case, task)."""
    fits = _case_fits()
    out = []
    for c in _CASES:
        fit = fits.get(c.id)
        out.append(
            replace(c, level=float(fit["level"]), fit_fa=float(fit["fa"]))
            if fit
            else replace(c, level=float(c.template[0]))
        )
    return out


def case_patients() -> list[VirtualPatient]:
    """The case studies as virtual patients."""
    return [c.patient() for c in seed1_cases()]


# seed 2, Table 2: (sex, age, weight kg, height m)
TABLE_2 = (
    ("M", 26, 70, 1.80),
    ("M", 25, 78, 1.79),
    ("M", 25, 62, 1.70),
    ("M", 27, 68, 1.72),
    ("M", 28, 81, 1.79),
    ("M", 24, 75, 1.78),
    ("F", 25, 55, 1.65),
    ("F", 24, 51, 1.60),
)


def seed2() -> list[VirtualPatient]:
    """The eight healthy subjects of seed 2 (Table 2), S01 ... S08."""
    out = []
    for i, (sex, age, weight, height) in enumerate(TABLE_2, start=1):
        seg = arm_segments(weight, height)
        arm_weight = G * 0.5 * (seg["forearm"].mass + seg["hand"].mass + seg["upper_arm"].mass)
        out.append(
            VirtualPatient(
                id=f"S{i:02d}",
                age=age,
                sex=sex,  # type: ignore[arg-type]
                weight_kg=float(weight),
                height_m=height,
                description="able-bodied volunteer",  # seed 2 Table 2
                strength_nm=40.0,
                active_rom=1.2,
                movement_time_s=1.2,
                hand_speed_mps=0.12 + 0.005 * (i % 4),
                hand_stiffness_n_per_m=300.0,
                arm_weight_n=round(arm_weight, 2),
                poor_push_n=14.0,
            )
        )
    return out


def healthy(weight_kg: float = 75.0, height_m: float = 1.75) -> VirtualPatient:
    """An able-bodied reference subject (``H00``)."""
    return VirtualPatient(
        id="H00",
        age=30,
        sex="U",
        weight_kg=weight_kg,
        height_m=height_m,
        clinical_rating=3,
        rating_note="healthy reference",
        description="able-bodied reference subject",
        strength_nm=round(6.0 * holding_torque_nm(weight_kg, height_m), 3),
        active_rom=1.2,
        movement_time_s=1.5,
        path_error=0.01,
        tone_nm_per_rad=0.1,
        noise_nm=0.01,
    )


def by_id(patient_id: str) -> VirtualPatient:
    """The cohort patient ``P01``-``P15``, ``S01``-``S08`` or ``H00``."""
    pid = patient_id.strip().upper()
    if pid == "H00":
        return healthy()
    for p in (*seed1(), *seed2()):
        if p.id == pid:
            return p
    if pid.startswith("C"):
        for c in seed1_cases():
            if c.id.upper() == pid:
                return c.patient()
    raise KeyError(
        f"unknown virtual patient {patient_id!r}; cohort ids are P01-P15, S01-S08, H00 and seed "
        "1's case studies C1-severe-1-T1 ... C2-mild-2-T2"
    )
