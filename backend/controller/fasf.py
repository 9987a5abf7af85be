"""Functional Activity Spline Function (FASF): seed 1, eqs. 3-6 and Table 4.

A patient's functional ability FA in [0, N] is estimated from the time ``t`` taken to complete a
task and the quality of movement ``q_rms`` (RMS deviation from a healthy reference, normalised by
the range of motion), each mapped to [0, 1] by a z-spline. See controllers.md section 1 for how the
paper's equations are read (its printed ``theta_t = N.zmf(...)`` would let FA reach N^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from backend.controller.errors import (
    ControllerInputError,
    ControllerParameterError,
    require_count,
    require_nonnegative,
    require_positive,
)

__all__ = [
    "FASFParams",
    "FAScore",
    "arat_qom_level",
    "arat_time_level",
    "functional_ability",
    "quality_of_movement",
    "ranked_level",
    "zmf",
]


def _check_band(a: float, b: float) -> None:
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ControllerParameterError(f"zmf bounds must be finite, got a={a!r}, b={b!r}")
    if a >= b:
        raise ControllerParameterError(f"zmf needs a < b, got a={a!r}, b={b!r}")


def _zmf_scalar(x: float, a: float, b: float) -> float:
    # eq. 6, seed 1 (z-shaped spline membership function)
    if x <= a:
        return 1.0
    if x >= b:
        return 0.0
    mid = 0.5 * (a + b)
    if x <= mid:
        r = (x - a) / (b - a)
        return 1.0 - 2.0 * r * r
    r = (x - b) / (b - a)
    return 2.0 * r * r


@overload
def zmf(x: float, a: float, b: float) -> float: ...
@overload
def zmf(x: NDArray[np.floating], a: float, b: float) -> NDArray[np.float64]: ...


def zmf(x: float | ArrayLike, a: float, b: float) -> float | NDArray[np.float64]:
    """Z-shaped spline membership function (seed 1, eq. 6).

    Parameters
    ----------
    x : float or array_like
        Input, in the units of ``a`` and ``b`` (s for the time score, dimensionless for QoM).
    a, b : float
        Lower and upper breakpoints, ``a < b``: ``zmf = 1`` for ``x <= a`` and ``0`` for ``x >= b``.

    Returns
    -------
    float or ndarray of float64
        Membership in [0, 1], continuous and non-increasing in ``x``. A scalar input gives a
        Python float; an array input gives an array of the same shape. NaN maps to NaN.

    Raises
    ------
    ControllerParameterError (a ValueError)
        If ``a >= b`` or either bound is not finite.
    """
    _check_band(a, b)
    if np.ndim(x) == 0:
        xf = float(x)  # type: ignore[arg-type]
        return math.nan if math.isnan(xf) else _zmf_scalar(xf, a, b)
    xa = np.asarray(x, dtype=np.float64)
    mid = 0.5 * (a + b)
    r_lo = (xa - a) / (b - a)
    r_hi = (xa - b) / (b - a)
    # eq. 6, seed 1, piecewise over the four bands
    out = np.select(
        [xa <= a, xa <= mid, xa < b, xa >= b],
        [1.0, 1.0 - 2.0 * r_lo * r_lo, 2.0 * r_hi * r_hi, 0.0],
        default=np.nan,
    )
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True, slots=True)
class FASFParams:
    """Thresholds of the FA estimate (seed 1, eqs. 3-5 and Table 4).

    Attributes
    ----------
    t_healthy : float
        s. Completion time scored 1 (ARAT "normal" time, 5 s).
    t_limit : float
        s. Completion time scored 0 (ARAT T0 boundary, 120 s); an incomplete task is scored here.
    q_healthy : float
        Dimensionless (m/m). QoM error scored 1 (Table 4 band, 0.1).
    q_limit : float
        Dimensionless. QoM error scored 0 (Table 4, 1.0).
    n_levels : int
        N, the number of functional levels; 4 for the ARAT. FA lies in [0, N].
    """

    t_healthy: float = 5.0
    t_limit: float = 120.0
    q_healthy: float = 0.1
    q_limit: float = 1.0
    n_levels: int = 4

    def __post_init__(self) -> None:
        for name in ("t_healthy", "t_limit", "q_healthy", "q_limit"):
            value = getattr(self, name)
            require_nonnegative(name, value)
        if self.t_healthy >= self.t_limit:
            raise ControllerParameterError(
                f"t_healthy ({self.t_healthy} s) must be below t_limit ({self.t_limit} s)"
            )
        if self.q_healthy >= self.q_limit:
            raise ControllerParameterError(
                f"q_healthy ({self.q_healthy}) must be below q_limit ({self.q_limit})"
            )
        require_count("n_levels", self.n_levels)


@dataclass(frozen=True, slots=True)
class FAScore:
    """One FA estimate and its inputs.

    Attributes
    ----------
    theta_t : float
        Time score in [0, 1] (eq. 3).
    theta_p : float
        Quality-of-movement score in [0, 1] (eq. 4).
    fa : float
        Functional ability in [0, N] (eq. 5).
    t : float
        s. The completion time that was scored (``t_limit`` or more if the task was not completed).
    q_rms : float
        Dimensionless. The QoM error that was scored.
    """

    theta_t: float
    theta_p: float
    fa: float
    t: float
    q_rms: float


def _input_nonnegative(name: str, value: float) -> float:
    return require_nonnegative(name, value, error=ControllerInputError)


def functional_ability(
    t: float,
    q_rms: float,
    params: FASFParams = FASFParams(),
    *,
    completed: bool = True,
) -> FAScore:
    """Estimate functional ability from task time and quality of movement (seed 1, eqs. 3-5).

    Parameters
    ----------
    t : float
        s. Time to complete the task (all of its movement phases), >= 0.
    q_rms : float
        Dimensionless. Normalised RMS trajectory error (see :func:`quality_of_movement`), >= 0.
    params : FASFParams
        Thresholds and N.
    completed : bool
        False if the task was not completed: it is then scored at ``t = max(t, t_limit)``.

    Returns
    -------
    FAScore
        ``theta_t``, ``theta_p`` in [0, 1] and ``fa = N/2 (theta_t + theta_p)`` in [0, N].

    Raises
    ------
    ControllerInputError (a ValueError)
        If ``t`` or ``q_rms`` is negative or not finite.
    """
    t = _input_nonnegative("t", t)
    q_rms = _input_nonnegative("q_rms", q_rms)
    if not completed:
        t = max(t, params.t_limit)
    theta_t = _zmf_scalar(t, params.t_healthy, params.t_limit)  # eq. 3, seed 1
    theta_p = _zmf_scalar(q_rms, params.q_healthy, params.q_limit)  # eq. 4, seed 1
    fa = 0.5 * params.n_levels * (theta_t + theta_p)  # eq. 5, seed 1
    return FAScore(theta_t=theta_t, theta_p=theta_p, fa=fa, t=t, q_rms=q_rms)


def quality_of_movement(
    q: ArrayLike,
    q_ref: ArrayLike,
    range_of_motion: float,
    *,
    n_samples: int = 201,
) -> float:
    """Normalised RMS deviation of a movement from its healthy reference (seed 1, eq. 4 input).

    Both trajectories are resampled on normalised phase s in [0, 1] so that slowness, already
    scored by the time score, is not counted twice (controllers.md section 1).

    Parameters
    ----------
    q : array_like, shape (n,)
        rad (or m). The patient's joint angle samples over the task, in time order, n >= 1.
        For a phase that was not completed, pad with the angle where the patient stopped.
    q_ref : array_like, shape (m,)
        rad (or m). The healthy reference trajectory of the same task, m >= 2.
    range_of_motion : float
        rad (or m). lambda, the task's range of motion (> 0).
    n_samples : int
        Points on s in [0, 1] used for the comparison.

    Returns
    -------
    float
        ``q_rms = sqrt(mean_s (q(s) - q_ref(s))^2) / lambda``, dimensionless, >= 0.
    """
    qa = np.asarray(q, dtype=np.float64).ravel()
    qr = np.asarray(q_ref, dtype=np.float64).ravel()
    if qa.size < 1 or qr.size < 2:
        raise ControllerInputError("need at least 1 patient sample and 2 reference samples")
    require_positive("range_of_motion", range_of_motion)
    if not (np.all(np.isfinite(qa)) and np.all(np.isfinite(qr))):
        raise ControllerInputError("trajectories must be finite")
    s = np.linspace(0.0, 1.0, n_samples)
    q_s = (
        np.interp(s, np.linspace(0.0, 1.0, qa.size), qa) if qa.size > 1 else np.full_like(s, qa[0])
    )
    r_s = np.interp(s, np.linspace(0.0, 1.0, qr.size), qr)
    return float(np.sqrt(np.mean((q_s - r_s) ** 2)) / range_of_motion)


# Table 4, seed 1: ARAT-adapted 0-3 bands (a clinical scale, not a therapist setting).
ARAT_TIME_BANDS_S = (5.0, 60.0, 120.0)
ARAT_QOM_BANDS = (0.1, 0.4, 0.7)


def arat_time_level(t: float) -> int:
    """ARAT-adapted time level 0-3 (seed 1, Table 4).

    ``t`` in s: 3 if t <= 5; 2 if 5 < t <= 60; 1 if 60 < t < 120; 0 if t >= 120.
    """
    t = _input_nonnegative("t", t)
    t3, t2, t0 = ARAT_TIME_BANDS_S
    if t <= t3:
        return 3
    if t <= t2:
        return 2
    if t < t0:
        return 1
    return 0


def arat_qom_level(q_rms: float) -> int:
    """ARAT-adapted quality-of-movement level 0-3 (seed 1, Table 4).

    ``q_rms`` dimensionless: 3 if < 0.1; 2 if 0.1 <= q < 0.4; 1 if 0.4 <= q < 0.7; 0 if >= 0.7.
    """
    q = _input_nonnegative("q_rms", q_rms)
    q3, q2, q1 = ARAT_QOM_BANDS
    if q < q3:
        return 3
    if q < q2:
        return 2
    if q < q1:
        return 1
    return 0


def ranked_level(fa: float) -> int:
    """The ranked method's level (seed 1, section V.B.4): ``min(3, round_half_up(FA))``.

    ``fa`` is dimensionless, >= 0. FA 1.8 and 2.1 both rank 2, which is why the ranked method
    gives them the same torque while FASF separates them.
    """
    fa = _input_nonnegative("fa", fa)
    return min(3, math.floor(fa + 0.5))
