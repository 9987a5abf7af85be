"""LQG torque controller with integral action, LQGi (seed 1, eqs. 9-19, Tables 2-3).

Each actuated joint's motor-joint-sensor chain is a 2nd-order linear model from motor command u
to joint output torque y (controllers.md section 3). The design discretises it with a zero-order
hold, augments it with the integral of the torque error (eq. 14), and solves two discrete
algebraic Riccati equations: one for the LQR gain (eq. 19 weights) and its dual for the steady-state
Kalman gain (eqs. 11, 15-18). Gains are computed once; the 1 kHz :meth:`LQGiController.step` uses
plain Python floats only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal

from backend.controller.errors import (
    ControllerInputError,
    ControllerParameterError,
    require_positive,
)

__all__ = [
    "ELBOW_PLANT",
    "SHOULDER_PLANT",
    "DiscretePlant",
    "LQGiController",
    "LQGiGains",
    "LinearActuator",
    "StateSpace",
    "design_lqgi",
    "discretize_plant",
]

TransferFunction = tuple[tuple[float, ...], tuple[float, ...]]

#: Elbow, seed 1 Table 3 ("light Black"): 216.1 / (s^2 + 6.432 s + 557.2); u -> torque (Nm).
ELBOW_PLANT: TransferFunction = ((216.1,), (1.0, 6.432, 557.2))
#: Shoulder, seed 1 Table 2 ("light Blue"): (49.89 s + 423.9) / (s^2 + 50.45 s + 887).
SHOULDER_PLANT: TransferFunction = ((49.89, 423.9), (1.0, 50.45, 887.0))

Matrix = tuple[tuple[float, ...], ...]
Vector = tuple[float, ...]


def _as_matrix(a: np.ndarray) -> Matrix:
    return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(a))


def _as_vector(a: np.ndarray) -> Vector:
    return tuple(float(v) for v in np.ravel(a))


@dataclass(frozen=True, slots=True)
class DiscretePlant:
    """A single-input single-output plant ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]``.

    Matrices are stored as tuples of floats (shapes: A (n, n), B (n,), C (n,), D scalar).
    ``ts`` is the sample period in s.
    """

    A: Matrix
    B: Vector
    C: Vector
    D: float
    ts: float

    @property
    def order(self) -> int:
        return len(self.B)

    @property
    def dc_gain(self) -> float:
        """Steady-state output per unit input, ``C (I - A)^-1 B + D`` (output units per u)."""
        a = np.array(self.A)
        x = np.linalg.solve(np.eye(self.order) - a, np.array(self.B))
        return float(np.dot(self.C, x) + self.D)


def discretize_plant(num: Sequence[float], den: Sequence[float], ts: float = 1e-3) -> DiscretePlant:
    """Zero-order-hold discretisation of a continuous transfer function ``num(s)/den(s)``.

    Parameters
    ----------
    num, den : sequence of float
        Polynomial coefficients, highest power first. The plant must be proper.
    ts : float
        s. Sample period (> 0), 1 ms for the exoskeleton.
    """
    require_positive("ts", ts, "s")
    if len(num) > len(den) or len(den) < 2 or den[0] == 0:
        raise ControllerParameterError("the plant num/den must be a proper transfer function")
    a, b, c, d = signal.tf2ss(np.asarray(num, float), np.asarray(den, float))
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), ts, method="zoh")
    return DiscretePlant(
        A=_as_matrix(ad), B=_as_vector(bd), C=_as_vector(cd), D=float(np.ravel(dd)[0]), ts=ts
    )


@dataclass(frozen=True, slots=True)
class LQGiGains:
    """Gains of the LQGi controller for one joint.

    Attributes
    ----------
    plant : DiscretePlant
        The nominal discretised plant the design used (the estimator's model).
    K_x : tuple of float, shape (n,)
        LQR state-feedback gain on the estimated plant state (eq. 13).
    K_i : float
        LQR gain on the integral of the torque error (eq. 13), command units per (Nm s).
    L : tuple of float, shape (n,)
        Steady-state Kalman (measurement-update) gain, state units per Nm (eqs. 15-18).
    """

    plant: DiscretePlant
    K_x: Vector
    K_i: float
    L: Vector

    @property
    def ts(self) -> float:
        return self.plant.ts


def design_lqgi(
    num: Sequence[float],
    den: Sequence[float],
    ts: float = 1e-3,
    *,
    q_output: float = 100.0,
    q_integral: float = 1e5,
    r_input: float = 1.0,
    process_noise: float = 1.0,
    measurement_noise: float = 0.02**2,
) -> LQGiGains:
    """Design an LQG torque controller with integral action (seed 1, eqs. 9-19).

    Parameters
    ----------
    num, den : sequence of float
        The joint's transfer function from motor command u to torque y (Nm), e.g. ``ELBOW_PLANT``.
    ts : float
        s. Control period.
    q_output : float
        LQR weight on y^2 (Nm^-2), the plant-state weight ``C^T q_output C`` (eq. 19). The default
        100 keeps the overshoot under 2 % on both plants at 0.7x-1.3x gain; with 1 (and the
        integral weight 1e5) the elbow at 0.7x gain overshoots 13 % in this realisation.
    q_integral : float
        LQR weight on the integral of the torque error (eq. 19), (Nm s)^-2.
    r_input : float
        LQR weight on u^2 (eq. 19).
    process_noise : float
        W: variance of the input disturbance (command units^2) entering through B (eq. 11).
    measurement_noise : float
        V: torque-sensor noise variance, Nm^2 (default: sigma = 0.02 Nm).

    Returns
    -------
    LQGiGains
    """
    for name, value in (
        ("q_output", q_output),
        ("q_integral", q_integral),
        ("r_input", r_input),
        ("process_noise", process_noise),
        ("measurement_noise", measurement_noise),
    ):
        require_positive(name, value)
    plant = discretize_plant(num, den, ts)
    if plant.D != 0.0:
        raise ControllerParameterError("the torque plant must be strictly proper (no feedthrough)")
    n = plant.order
    a = np.array(plant.A)
    b = np.array(plant.B).reshape(n, 1)
    c = np.array(plant.C).reshape(1, n)

    # eq. 14: x_i[k+1] = x_i[k] + Ts (tau_ref - y[k]); augmented state z = [x; x_i]
    a_aug = np.block([[a, np.zeros((n, 1))], [-ts * c, np.ones((1, 1))]])
    b_aug = np.vstack([b, np.zeros((1, 1))])
    q_aug = np.zeros((n + 1, n + 1))
    q_aug[:n, :n] = q_output * (c.T @ c)
    q_aug[n, n] = q_integral
    r = np.array([[r_input]])
    # eq. 19: discrete algebraic Riccati equation of the LQR
    p = linalg.solve_discrete_are(a_aug, b_aug, q_aug, r)
    k = np.linalg.solve(r + b_aug.T @ p @ b_aug, b_aug.T @ p @ a_aug).ravel()

    # eqs. 15-18: the dual Riccati equation gives the steady-state prediction covariance
    w = process_noise * (b @ b.T)
    v = np.array([[measurement_noise]])
    pk = linalg.solve_discrete_are(a.T, c.T, w, v)
    m = pk @ c.T @ np.linalg.inv(c @ pk @ c.T + v)  # measurement-update gain
    return LQGiGains(plant=plant, K_x=_as_vector(k[:n]), K_i=float(k[n]), L=_as_vector(m))


class StateSpace:
    """The state of a :class:`DiscretePlant`, stepped with plain floats: ``y = C x`` and
    ``x <- A x + B u``. The LQGi estimator (eq. 17) and the simulated actuator both advance
    their plant through it, so the plant equation exists once.

    A second-order plant (both seed-1 joints) runs on scalars ``x0``, ``x1`` (compiled: plain
    doubles, no list a tick); other orders on the list ``x``.
    """

    __slots__ = (
        "_a",
        "_a00",
        "_a01",
        "_a10",
        "_a11",
        "_b",
        "_b0",
        "_b1",
        "_c",
        "_c0",
        "_c1",
        "n",
        "second",
        "x",
        "x0",
        "x1",
    )

    def __init__(self, plant: DiscretePlant) -> None:
        self.n = plant.order
        self.second = self.n == 2
        self._a, self._b, self._c = plant.A, plant.B, plant.C
        (self._a00, self._a01), (self._a10, self._a11) = _second_order(plant.A)
        self._b0, self._b1 = _pair(plant.B)
        self._c0, self._c1 = _pair(plant.C)
        self.reset()

    def reset(self) -> None:
        self.x = [0.0] * self.n
        self.x0 = self.x1 = 0.0

    def output(self) -> float:
        """``C x`` (without feedthrough)."""
        if self.second:
            return self._c0 * self.x0 + self._c1 * self.x1
        return sum(ci * xi for ci, xi in zip(self._c, self.x, strict=True))

    def dot(self, k: Vector, k0: float, k1: float) -> float:
        """``k . x`` for a gain ``k`` (its entries ``k0``, ``k1`` when second order)."""
        if self.second:
            return k0 * self.x0 + k1 * self.x1
        return sum(ki * xi for ki, xi in zip(k, self.x, strict=True))

    def correct(self, gain: Vector, g0: float, g1: float, innovation: float) -> None:
        """``x <- x + gain * innovation`` (entries ``g0``, ``g1`` when second order)."""
        if self.second:
            self.x0 += g0 * innovation
            self.x1 += g1 * innovation
        else:
            self.x = [xi + gi * innovation for xi, gi in zip(self.x, gain, strict=True)]

    def advance(self, u: float) -> None:
        """``x <- A x + B u``: one sample period with input ``u``."""
        if self.second:
            x0, x1 = self.x0, self.x1
            self.x0 = self._a00 * x0 + self._a01 * x1 + self._b0 * u
            self.x1 = self._a10 * x0 + self._a11 * x1 + self._b1 * u
        else:
            x = self.x
            self.x = [
                sum(aij * xj for aij, xj in zip(row, x, strict=True)) + bi * u
                for row, bi in zip(self._a, self._b, strict=True)
            ]


class LQGiController:
    """Discrete LQGi torque controller for one joint (seed 1, eqs. 13-18).

    Per tick: correct the state estimate with the measured torque, compute
    ``u = -K_x x_hat - K_i x_i`` (eq. 13), saturate it to ``[-u_max, u_max]``, integrate the torque
    error unless that would wind up further into saturation (anti-windup), then predict the
    next state with the command actually applied.

    Parameters
    ----------
    gains : LQGiGains
        From :func:`design_lqgi`.
    u_max : float
        The actuator's command limit, in command units (> 0).
    """

    __slots__ = (
        "_est",
        "_gains",
        "_k0",
        "_k1",
        "_ki",
        "_kx",
        "_l",
        "_l0",
        "_l1",
        "_ts",
        "_u_max",
        "_xi",
    )

    def __init__(self, gains: LQGiGains, u_max: float) -> None:
        require_positive("u_max", u_max)
        self._gains = gains
        self._u_max = float(u_max)
        self._est = StateSpace(gains.plant)  # x_hat[k|k-1], the predicted plant state
        self._kx, self._ki, self._l, self._ts = gains.K_x, gains.K_i, gains.L, gains.ts
        self._k0, self._k1 = _pair(gains.K_x)
        self._l0, self._l1 = _pair(gains.L)
        self._xi = 0.0  # integral of the torque error, Nm s

    @property
    def gains(self) -> LQGiGains:
        return self._gains

    @property
    def u_max(self) -> float:
        return self._u_max

    @property
    def integral(self) -> float:
        """Nm s. The integral state x_i."""
        return self._xi

    def reset(self) -> None:
        """Zero the state estimate and the integrator (e.g. at a trial start or after a stop)."""
        self._est.reset()
        self._xi = 0.0

    def step(self, reference: float, measured: float) -> float:
        """One control period.

        Parameters
        ----------
        reference : float
            Nm. The torque reference tau_AAN (signed).
        measured : float
            Nm. The torque-sensor reading y[k].

        Returns
        -------
        float
            The motor command u[k] in ``[-u_max, u_max]``.

        Raises
        ------
        ControllerInputError
            On a non-finite reference or measurement; the state is left unchanged so that the
            safety envelope can stop the device and the controller can be reset.
        """
        if not (math.isfinite(reference) and math.isfinite(measured)):
            raise ControllerInputError(
                f"non-finite torque reference or measurement ({reference!r}, {measured!r})"
            )
        est = self._est
        # eqs. 15-16: measurement update of the estimate
        est.correct(self._l, self._l0, self._l1, measured - est.output())
        u_free = -est.dot(self._kx, self._k0, self._k1) - self._ki * self._xi  # eq. 13
        u_max = self._u_max
        u = u_max if u_free > u_max else (-u_max if u_free < -u_max else u_free)

        error = reference - measured
        # anti-windup: hold the integrator while saturated and the error pushes further out
        # (u = -K_i x_i grows in the direction of -K_i * error)
        saturated_out = (u_free > u_max and -self._ki * error > 0.0) or (
            u_free < -u_max and -self._ki * error < 0.0
        )
        if not saturated_out:
            self._xi += self._ts * error  # eq. 14
        est.advance(u)  # eq. 17: time update with the command actually applied
        return u


class LinearActuator:
    """The "true" actuator: a discretised plant stepped with plain floats.

    The simulator applies its output y (Nm) as the joint torque. ``gain`` scales the output to test
    robustness (0.7x and 1.3x in the design targets).
    """

    __slots__ = ("_d", "_gain", "_state", "plant")

    def __init__(self, plant: DiscretePlant, gain: float = 1.0) -> None:
        require_positive("gain", gain)
        self.plant = plant
        self._d = plant.D
        self._gain = float(gain)
        self._state = StateSpace(plant)

    @property
    def output(self) -> float:
        """Nm. The current output torque y[k] (before this tick's input)."""
        return self._gain * self._state.output()

    def reset(self) -> None:
        self._state.reset()

    def step(self, u: float) -> float:
        """Apply command ``u`` for one period; return the output torque y[k] in Nm."""
        if not math.isfinite(u):
            raise ControllerInputError(f"non-finite actuator command {u!r}")
        state = self._state
        y = self._gain * (state.output() + self._d * u)
        state.advance(u)
        return y


def _pair(v: Vector) -> tuple[float, float]:
    """A 2-vector's entries (zeros for another size: only second-order plants use them)."""
    return (v[0], v[1]) if len(v) == 2 else (0.0, 0.0)


def _second_order(a: Matrix) -> tuple[tuple[float, float], tuple[float, float]]:
    """A 2x2 matrix's entries by row (zeros for another size)."""
    if len(a) != 2:
        return (0.0, 0.0), (0.0, 0.0)
    return _pair(a[0]), _pair(a[1])
