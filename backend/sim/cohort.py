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

import math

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
        movement_time_s=2.5,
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
        active_rom=0.85,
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
    3: "3: lifts the forearm and bottle easily (3.5x the holding torque), reaches past the full "
    "range and moves in about 2.5 s per phase with little path error: completes well within 20 s.",
    2: "2: lifts the forearm (1.8x the holding torque) and reaches the full range, but slowly "
    "(about 14 s per phase) and with moderate spasticity and path error: completes, not fast.",
    1: "1: barely lifts the forearm (1.25x the holding torque), reaches only 85 % of the range "
    "actively, slow and spastic: cannot finish a phase without help.",
    0: "0: cannot lift the forearm against gravity (0.45x the holding torque) and reaches about a "
    "third of the range with high tone and spasticity: cannot complete unassisted.",
}


def _height_from_weight(weight_kg: float) -> float:
    return round(min(1.85, max(1.55, math.sqrt(weight_kg / 26.0))), 2)


def seed1() -> list[VirtualPatient]:
    """The 15 post-stroke virtual patients of seed 1 (Table 7), P01 ... P15."""
    out = []
    for pid, age, weight in TABLE_7:
        rating = RATING[pid]
        c = CLASSES[rating]
        height = _height_from_weight(weight)
        # age slows movement a little (up to +20 % at 80 years), a documented, mild effect
        slow = 1.0 + 0.2 * max(0.0, min(1.0, (age - 30) / 50))
        out.append(
            VirtualPatient(
                id=f"P{pid:02d}",
                age=age,
                sex="U",
                weight_kg=float(weight),
                height_m=height,
                clinical_rating=rating,
                rating_note=RATING_NOTE[rating],
                description="right hemiplegia after a stroke",  # seed 1 Table 7
                strength_nm=round(c["strength"] * holding_torque_nm(weight, height), 3),
                active_rom=c["active_rom"],
                movement_time_s=round(c["movement_time_s"] * slow, 2),
                path_error=c["path_error"],
                spasticity_nms=c["spasticity_nms"],
                tone_nm_per_rad=c["tone_nm_per_rad"],
                slacking=c["slacking"],
                tremor_nm=c["tremor_nm"],
                reaction_delay_s=0.3 + 0.1 * (3 - rating),
                fatigue_per_trial=0.01,
                learning_per_trial=0.02,
            )
        )
    return out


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
    raise KeyError(f"unknown virtual patient {patient_id!r}; cohort ids are P01-P15, S01-S08, H00")
