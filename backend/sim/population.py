"""Populations of virtual post-stroke patients for the exoskeleton, drawn from one documented
distribution (docs/simulator.md, "Populations").

A population is a seeded sample: patient ``i`` of seed ``s`` is drawn from its own random stream
``(s, i)``, so the same seed gives the same patients and a population of 100 is the first 100 of
the population of 1,000. Each patient is an ordinary :class:`VirtualPatient` with an id
(``V0001`` ...) and every parameter of the patient model; its reference rating is computed as the
cohort's is: the impairment class nearest its level on the class scale 0-3 (seed 1's 15 patients
sit exactly on their classes).

The distribution, anchored on the papers' tables where they say something and stated as this
project's assumption where they do not:

=================  ===========================================================================
age, weight        bivariate normal with seed 1 Table 7's means (58.1 years, 78.5 kg), standard
                   deviations (16.5 years, 16.4 kg) and correlation (-0.36); redrawn outside
                   25-85 years and 50-125 kg (Table 7's range, 27-81 and 55-120, widened a little)
height             the cohort's rule, height = sqrt(weight / BMI), with the body-mass index drawn
                   around the cohort's 26 kg/m^2 with seed 2 Table 2's spread (sd 1.95 kg/m^2),
                   within 1.50-1.95 m (Table 7 gives no heights; Table 2 is the seeds' only
                   record of them)
class              0, 1, 2 or 3 with Table 7's frequencies (4, 4, 4 and 3 of its 15 patients)
level              the class plus a uniform offset in [-0.5, 0.5), clipped to [0, 3]: the class
                   parameters in between come from :func:`backend.sim.cohort.impairment`
within a level     strength and movement time scaled by log-normal factors (sd 0.15 of the log),
                   correlated -0.5 (a stronger patient also moves faster); spasticity, tone,
                   path error and tremor by independent factors (sd 0.2); active range by one of
                   sd 0.08; slacking moved by a normal step (sd 0.05) within [0, 1]. Assumed: the
                   papers report no spread within a class
age                slows movement as in the cohort (up to +20 % at 80 years)
=================  ===========================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from backend.sim.cohort import CLASSES, RATING, TABLE_7, exo_patient
from backend.sim.patient import VirtualPatient

#: the largest population a study draws (a bound, as every number here has)
MAX_PATIENTS = 100_000
#: changes whenever the sampler draws differently for the same seed (a study records it, and
#: ``--resume`` refuses to mix two samplers' patients under the same ids)
POPULATION_VERSION = "pop-2"


@dataclass(frozen=True)
class PopulationDistribution:
    """The distribution a population is drawn from (module docstring); every figure named."""

    age_mean: float
    age_sd: float
    weight_mean: float
    weight_sd: float
    age_weight_corr: float
    age_range: tuple[float, float] = (25.0, 85.0)
    weight_range: tuple[float, float] = (50.0, 125.0)
    bmi_mean: float = 26.0
    bmi_sd: float = 1.95
    height_range: tuple[float, float] = (1.50, 1.95)
    class_weights: tuple[float, float, float, float] = (4 / 15, 4 / 15, 4 / 15, 3 / 15)
    level_spread: float = 0.5
    strength_time_log_sd: float = 0.15
    strength_time_corr: float = -0.5
    tone_log_sd: float = 0.2
    active_rom_log_sd: float = 0.08
    slacking_sd: float = 0.05


def _table7_distribution() -> PopulationDistribution:
    data = np.array([(age, weight) for _, age, weight in TABLE_7], dtype=float)
    mean = data.mean(axis=0)
    sd = data.std(axis=0, ddof=1)
    corr = float(np.corrcoef(data.T)[0, 1])
    counts = np.bincount(list(RATING.values()), minlength=len(CLASSES)).astype(float)
    w = counts / counts.sum()
    return PopulationDistribution(
        age_mean=float(mean[0]),
        age_sd=float(sd[0]),
        weight_mean=float(mean[1]),
        weight_sd=float(sd[1]),
        age_weight_corr=corr,
        class_weights=(float(w[0]), float(w[1]), float(w[2]), float(w[3])),
    )


#: seed 1's post-stroke patients, as Table 7 describes them
POST_STROKE = _table7_distribution()


def reference_rating(level: float) -> int:
    """The reference rating of a patient at ``level``: the nearest impairment class, as the
    cohort's patients have their class's (a half rounds up)."""
    if not (math.isfinite(level) and 0.0 <= level <= 3.0):
        raise ValueError(f"level must lie in [0, 3], got {level!r}")
    return min(3, math.floor(level + 0.5))


def _correlated_pair(rng: np.random.Generator, rho: float) -> tuple[float, float]:
    """Two standard normals with correlation ``rho`` (the 2x2 Cholesky factor written out: plain
    arithmetic on two draws, so every machine draws the same bits, unlike a LAPACK call)."""
    a = float(rng.standard_normal())
    b = float(rng.standard_normal())
    return a, rho * a + math.sqrt(1.0 - rho * rho) * b


def _truncated_age_weight(rng: np.random.Generator, d: PopulationDistribution) -> tuple[int, float]:
    for _ in range(1000):
        za, zw = _correlated_pair(rng, d.age_weight_corr)
        age = d.age_mean + d.age_sd * za
        weight = d.weight_mean + d.weight_sd * zw
        if (
            d.age_range[0] <= age <= d.age_range[1]
            and d.weight_range[0] <= weight <= d.weight_range[1]
        ):
            return round(age), round(weight, 1)
    raise RuntimeError(
        "the age and weight ranges reject every draw"
    )  # not reachable for POST_STROKE


@dataclass(frozen=True)
class Member:
    """One patient of a population and where it sits on the impairment scale."""

    patient: VirtualPatient
    level: float


def draw_patient(seed: int, index: int, d: PopulationDistribution = POST_STROKE) -> Member:
    """Patient ``index`` (0-based) of the population with ``seed``: its own random stream."""
    if not 0 <= index < MAX_PATIENTS:
        raise ValueError(f"index must lie in [0, {MAX_PATIENTS}), got {index}")
    rng = np.random.default_rng([seed & 0xFFFFFFFF, index])
    age, weight = _truncated_age_weight(rng, d)
    bmi = float(rng.normal(d.bmi_mean, d.bmi_sd))
    height = round(min(d.height_range[1], max(d.height_range[0], math.sqrt(weight / bmi))), 2)
    klass = int(rng.choice(len(d.class_weights), p=np.asarray(d.class_weights)))
    level = min(3.0, max(0.0, klass + float(rng.uniform(-d.level_spread, d.level_spread))))
    rating = reference_rating(level)
    base = exo_patient(
        f"V{index + 1:04d}",
        age,
        weight,
        level,
        rating,
        f"{rating}: the impairment class nearest its level ({level:.2f} on the 0-3 scale)",
        f"virtual post-stroke patient {index + 1} of population seed {seed}",
        height=height,
    )
    # log strength and log movement time correlated strength_time_corr (-0.5): a stronger
    # patient of a level is also faster
    z_strength, z_time = _correlated_pair(rng, d.strength_time_corr)
    f_strength = math.exp(d.strength_time_log_sd * z_strength)
    f_time = math.exp(d.strength_time_log_sd * z_time)
    f_spas, f_tone, f_path, f_trem = np.exp(d.tone_log_sd * rng.standard_normal(4))
    f_rom = math.exp(d.active_rom_log_sd * float(rng.standard_normal()))
    slacking = min(1.0, max(0.0, base.slacking + d.slacking_sd * float(rng.standard_normal())))
    patient = base.with_(
        strength_nm=round(base.strength_nm * f_strength, 3),
        movement_time_s=round(base.movement_time_s * f_time, 2),
        spasticity_nms=round(base.spasticity_nms * float(f_spas), 4),
        tone_nm_per_rad=round(base.tone_nm_per_rad * float(f_tone), 4),
        path_error=round(base.path_error * float(f_path), 4),
        tremor_nm=round(base.tremor_nm * float(f_trem), 4),
        active_rom=round(base.active_rom * f_rom, 4),
        slacking=round(slacking, 4),
    )
    return Member(patient, round(level, 4))


def population(n: int, seed: int, d: PopulationDistribution = POST_STROKE) -> list[Member]:
    """``n`` virtual patients drawn with ``seed`` (the first ``n`` of any larger population)."""
    if not 1 <= n <= MAX_PATIENTS:
        raise ValueError(f"n must lie in [1, {MAX_PATIENTS}], got {n}")
    return [draw_patient(seed, i, d) for i in range(n)]
