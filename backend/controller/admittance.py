"""Admittance control of the end-effector robot (seed 2, eqs. 1-9, Table 3).

Position: ``M_L xddot + D_L xdot = F_ah`` with ``F_ah = F_at + F_an + F_h`` (eqs. 5-6), no stiffness
and zero desired velocity, so the handle moves freely under the summed force. Orientation: a
guide toward a target Euler angle (eq. 7). Joint velocities follow from the Jacobian (eq. 9), with a
damped least-squares inverse so that they stay bounded near singularities.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.lapack import dgesv

from backend.controller.errors import (
    ControllerInputError,
    require_nonnegative,
    require_positive,
)

__all__ = ["AdmittanceModel", "joint_velocities"]

Vec3 = tuple[float, float, float]


def _floats3(x: ArrayLike, name: str) -> Vec3:
    if isinstance(x, tuple) and len(x) == 3:
        v = (float(x[0]), float(x[1]), float(x[2]))
    else:
        a = np.asarray(x, dtype=np.float64).ravel()
        if a.shape != (3,):
            raise ControllerInputError(f"{name} must be a 3-vector, got shape {a.shape}")
        v = (float(a[0]), float(a[1]), float(a[2]))
    if not all(math.isfinite(c) for c in v):
        raise ControllerInputError(f"non-finite {name}: {v!r}")
    return v


class AdmittanceModel:
    """Cartesian admittance of the handle (seed 2, eqs. 6-7; Table 3 defaults).

    Parameters
    ----------
    mass : float
        kg. M_L, per axis (0.5).
    damping : float
        N s/m. D_L, per axis (50).
    k_theta : float
        N m/rad. K_theta of the orientation guide (10).
    d_theta : float
        N m s/rad. D_theta of the orientation guide (0.3).

    :meth:`step` integrates eq. 6 exactly over one period for a force held constant (zero-order
    hold): ``v <- e^(-D dt/M) v + (1 - e^(-D dt/M)) F/D``, which is stable for any dt.
    """

    __slots__ = ("_v", "d_theta", "damping", "k_theta", "mass")

    def __init__(
        self,
        mass: float = 0.5,
        damping: float = 50.0,
        k_theta: float = 10.0,
        d_theta: float = 0.3,
    ) -> None:
        for name, value in (
            ("mass", mass),
            ("damping", damping),
            ("k_theta", k_theta),
            ("d_theta", d_theta),
        ):
            require_positive(name, value)
        self.mass = float(mass)
        self.damping = float(damping)
        self.k_theta = float(k_theta)
        self.d_theta = float(d_theta)
        self._v: Vec3 = (0.0, 0.0, 0.0)

    @property
    def velocity(self) -> NDArray[np.float64]:
        """m/s. The current commanded linear velocity."""
        return np.array(self._v)

    def reset(self, velocity: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        self._v = _floats3(velocity, "velocity")

    def step(self, force: ArrayLike, dt: float) -> Vec3:
        """Advance eq. 6 by ``dt`` (s) under ``force`` = F_ah (N, 3-vector); return xdot (m/s)."""
        require_positive("dt", dt, "s", error=ControllerInputError)
        f = _floats3(force, "force")
        decay = math.exp(-self.damping * dt / self.mass)
        gain = (1.0 - decay) / self.damping
        v = self._v
        self._v = out = (
            decay * v[0] + gain * f[0],  # eq. 6, seed 2
            decay * v[1] + gain * f[1],
            decay * v[2] + gain * f[2],
        )
        return out

    def orientation_rate(self, theta: ArrayLike, theta_d: ArrayLike, torque: ArrayLike) -> Vec3:
        """Angular velocity (rad/s) of the orientation guide (seed 2, eq. 7).

        ``theta`` and ``theta_d`` are Euler angles (rad), ``torque`` the human's interaction torque
        T_h (N m). Eq. 7 is printed ``K (theta_d - theta) - D thetadot = T_h``, which would turn the
        handle *against* the hand's torque; the admittance law it stands for yields to it:
        ``D thetadot = K (theta_d - theta) + T_h``. The physical sign is used.
        """
        th = _floats3(theta, "theta")
        thd = _floats3(theta_d, "theta_d")
        tq = _floats3(torque, "torque")
        k, d = self.k_theta, self.d_theta
        return (  # eq. 7
            (k * (thd[0] - th[0]) + tq[0]) / d,
            (k * (thd[1] - th[1]) + tq[1]) / d,
            (k * (thd[2] - th[2]) + tq[2]) / d,
        )


def joint_velocities(
    jacobian: ArrayLike, twist: ArrayLike, damping: float = 0.01
) -> NDArray[np.float64]:
    """Joint velocities for a Cartesian twist (seed 2, eq. 9), damped least squares.

    ``qdot = J^T (J J^T + lambda^2 I)^-1 xdot``: equal to ``J^-1 xdot`` far from singularities
    (to O(lambda^2)), and bounded near them, where the plain inverse blows up.

    Parameters
    ----------
    jacobian : array_like, shape (6, n)
        Geometric Jacobian: rows 0-2 linear (m/rad), 3-5 angular (rad/rad).
    twist : array_like, shape (6,)
        [xdot (m/s); thetadot (rad/s)] (eq. 8).
    damping : float
        lambda (>= 0); 0 gives the plain (pseudo-)inverse.
    """
    j = np.asarray(jacobian, dtype=np.float64)
    x = np.asarray(twist, dtype=np.float64).ravel()
    if j.ndim != 2 or j.shape[0] != x.shape[0]:
        raise ControllerInputError(f"jacobian {j.shape} and twist {x.shape} do not match")
    require_nonnegative("damping", damping)
    jjt = j @ j.T
    n = jjt.shape[0]
    if damping > 0.0:
        # + lambda^2 on the diagonal (J J^T is a new array: changed in place); positive definite,
        # so a plain LU solve (LAPACK gesv, called directly: numpy.linalg.solve's checks cost
        # four times the solve at 6 x 6)
        jjt.ravel()[:: n + 1] += damping * damping
        _, _, sol, info = dgesv(jjt, x)
        if info == 0:
            qd: NDArray[np.float64] = j.T @ sol
            # a non-finite entry of J or of the twist makes the solution's non-finite (NaN
            # and infinities propagate through the products and the solve): one check, after
            if not math.isfinite(float(qd @ qd)):
                raise ControllerInputError("non-finite jacobian or twist")
            return qd
    # one sum is NaN or infinite if any entry of J (its squares are on the diagonal) or of the
    # twist is
    if not math.isfinite(float(jjt.trace()) + float(x @ x)):
        raise ControllerInputError("non-finite jacobian or twist")
    return np.asarray(j.T @ np.linalg.lstsq(jjt, x, rcond=None)[0], dtype=np.float64)
