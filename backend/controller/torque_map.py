"""FA-to-torque mapping and the friction feed-forward (seed 1, eqs. 1, 7-8 and Table 1).

The torque computed here is *not* limited to the device: the safety envelope
(``backend/safety.py``) clamps every command between any controller and any plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from backend.controller.errors import (
    ControllerInputError,
    ControllerParameterError,
    require_count,
    require_nonnegative,
    require_positive,
)

__all__ = ["FrictionModel", "assist_torque"]

_DEG = math.pi / 180.0


def assist_torque(
    fa: float,
    tau0: float = 3.5,
    k: float = 1,
    n_levels: int = 4,
    friction: float = 0.0,
) -> float:
    """Assist-as-needed torque magnitude from functional ability (seed 1, eq. 7).

    ``tau_AAN = tau0 * (1 - FA * k / N) + tau_f``

    Parameters
    ----------
    fa : float
        Functional ability of the previous trial, dimensionless, in [0, N].
    tau0 : float
        Nm. Torque given at FA = 0 (Table 8: 3.5 Nm), > 0.
    k : float
        Dimensionless resistance factor, > 0. ``k = 1``: assistance only, tau in [0, tau0];
        ``k = 2``: resistance allowed, tau in [-tau0, tau0] (negative = against the movement).
    n_levels : int
        N, the number of functional levels (4 for the ARAT).
    friction : float
        Nm. The friction feed-forward tau_f(q, qdot) (eq. 1), added as is.

    Returns
    -------
    float
        Nm, along the direction of the current movement phase. Not clamped to device limits.
    """
    require_positive("tau0", tau0, "Nm")
    require_positive("k", k)
    require_count("n_levels", n_levels)
    if not (math.isfinite(fa) and 0.0 <= fa <= n_levels):
        raise ControllerInputError(f"fa must lie in [0, {n_levels}], got {fa!r}")
    if not math.isfinite(friction):
        raise ControllerInputError(f"friction feed-forward must be finite, got {friction!r}")
    return tau0 * (1.0 - fa * k / n_levels) + friction  # eq. 7, seed 1


@dataclass(frozen=True, slots=True)
class FrictionModel:
    """Joint friction and stiffness torque of the exoskeleton (seed 1, eq. 1 and Table 1).

    Eq. 1 is garbled in the paper; it is read as (controllers.md section 2)::

        tau_f = b1 sgn(qdot) + b2 qdot + c_dyn     |qdot| > v_eps   (Coulomb + viscous)
              = clip(ks q + c_stiff, -b0, b0)      otherwise        (static: stiffness, capped)

    Attributes
    ----------
    b0 : float
        Nm. Static friction, the cap of the static torque (Table 1).
    b1 : float
        Nm. Coulomb friction while moving (Table 1 gives b0 = b1).
    b2 : float
        Nm/(rad/s). Viscous slope (Table 1 gives Nm/(deg/s); converted).
    ks : float
        Nm/rad. Stiffness slope (Table 1 gives Nm/deg; converted).
    v_eps : float
        rad/s. Speed below which the joint counts as still.
    c_stiff, c_dyn : float
        Nm. Table 1's constant offsets (4.1/8.3 Nm elbow, 2.7/6.13 Nm shoulder) exceed the
        3.5 Nm maximum assistance and are read as a unit error: 0 by default.
    """

    b0: float
    b1: float
    b2: float
    ks: float
    v_eps: float = 0.01
    c_stiff: float = 0.0
    c_dyn: float = 0.0

    def __post_init__(self) -> None:
        for name in ("b0", "b1", "b2", "ks", "v_eps"):
            value = getattr(self, name)
            require_nonnegative(name, value)
        for name in ("c_stiff", "c_dyn"):
            if not math.isfinite(getattr(self, name)):
                raise ControllerParameterError(f"{name} must be finite")

    @classmethod
    def elbow(cls) -> FrictionModel:
        """Table 1, seed 1, elbow: b0 = b1 = 0.27 Nm, 0.00018 Nm/deg, 0.00044 Nm/(deg/s)."""
        return cls(b0=0.27, b1=0.27, b2=0.00044 / _DEG, ks=0.00018 / _DEG)

    @classmethod
    def shoulder(cls) -> FrictionModel:
        """Table 1, seed 1, shoulder: b0 = b1 = 0.21 Nm, 0.00011 Nm/deg, 0.00031 Nm/(deg/s)."""
        return cls(b0=0.21, b1=0.21, b2=0.00031 / _DEG, ks=0.00011 / _DEG)

    def torque(self, q: float, qd: float) -> float:
        """Friction torque tau_f(q, qdot) in Nm for angle ``q`` (rad) and speed ``qd`` (rad/s).

        Plain floats: this runs every control tick. Non-finite inputs give NaN, which the
        safety envelope turns into a protective stop.
        """
        # eq. 1, seed 1 (as read in controllers.md section 2)
        if qd > self.v_eps:
            return self.b1 + self.b2 * qd + self.c_dyn
        if qd < -self.v_eps:
            return -self.b1 + self.b2 * qd - self.c_dyn
        if qd != qd or q != q:  # NaN
            return math.nan
        tau_s = self.ks * q + self.c_stiff
        return max(-self.b0, min(self.b0, tau_s))
