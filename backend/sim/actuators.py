"""Actuators and sensors of the simulated devices, with a fault-injection hook.

- :class:`TorqueServo`: one actuated exoskeleton joint's motor-joint-sensor chain (controllers.md
  section 3, the "true" plant, optionally with a perturbed gain) driven by its LQGi torque loop.
  Its output y is the joint torque MuJoCo applies.
- :class:`NoiseSource`: Gaussian sensor noise from a seeded numpy generator, drawn in blocks so the
  1 kHz loop pays a list pop, not a numpy call, per sample.
- :class:`FaultInjector`: NaN, frozen value, spike and dropout faults on named sensor channels over
  time windows, for reliability tests of the safety envelope.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from backend.controller.lqgi import LinearActuator, LQGiController, LQGiGains


class TorqueServo:
    """LQGi torque loop + the joint's actuator plant (seed 1, eqs. 9-19).

    Parameters
    ----------
    gains : LQGiGains
        The controller design (its nominal plant is the one the estimator assumes).
    u_max : float
        Motor command limit (command units).
    true_gain : float
        Gain of the simulated actuator relative to the nominal model (robustness tests: 0.7, 1.3).
    """

    __slots__ = ("actuator", "controller", "u")

    def __init__(self, gains: LQGiGains, u_max: float, true_gain: float = 1.0) -> None:
        self.controller = LQGiController(gains, u_max)
        # the simulated actuator has its own state; the (immutable) model is shared
        self.actuator = LinearActuator(gains.plant, gain=true_gain)
        self.u = 0.0

    @property
    def torque(self) -> float:
        """Nm. The actuator's output torque now."""
        return self.actuator.output

    def reset(self) -> None:
        self.controller.reset()
        self.actuator.reset()
        self.u = 0.0

    def step(self, reference: float, measured: float) -> float:
        """One period: LQGi on (reference, measured torque), then the actuator; returns y (Nm).

        A non-finite reading (a failed sensor) faults the drive: zero command and the loop is
        reset, as a real drive disables itself (the safety envelope stops the session too).
        """
        if not (measured - measured == 0.0 and reference - reference == 0.0):
            self.controller.reset()
            self.u = 0.0
            return self.actuator.step(0.0)
        self.u = u = self.controller.step(reference, measured)
        return self.actuator.step(u)


class NoiseSource:
    """Zero-mean Gaussian samples of standard deviation ``sigma`` from a seeded generator."""

    __slots__ = ("_buf", "_rng", "sigma")

    def __init__(self, rng: np.random.Generator, sigma: float) -> None:
        self._rng = rng
        self.sigma = float(sigma)
        self._buf: list[float] = []

    def __call__(self) -> float:
        if self.sigma == 0.0:
            return 0.0
        if not self._buf:
            self._buf = (self._rng.standard_normal(4096) * self.sigma).tolist()
        return self._buf.pop()


class FaultKind(StrEnum):
    NAN = "nan"
    FROZEN = "frozen"
    SPIKE = "spike"
    DROPOUT = "dropout"


@dataclass(frozen=True, slots=True)
class Fault:
    """A fault on sensor ``channel`` (e.g. ``"elbow_torque"``) during ``[t_start, t_end)`` s.

    ``spike`` adds ``magnitude`` to the reading; ``frozen`` repeats the last good reading;
    ``nan`` reads NaN; ``dropout`` stops the sensor's updates (its timestamp stays old).
    """

    kind: FaultKind
    channel: str
    t_start: float
    t_end: float = math.inf
    magnitude: float = 0.0

    def active(self, t: float) -> bool:
        return self.t_start <= t < self.t_end


class FaultInjector:
    """Applies :class:`Fault` s to sensor readings; with no faults it costs one list check."""

    def __init__(self, faults: list[Fault] | tuple[Fault, ...] = ()) -> None:
        self.faults = list(faults)
        self._held: dict[str, float] = {}

    def __bool__(self) -> bool:
        return bool(self.faults)

    def add(self, fault: Fault) -> None:
        self.faults.append(fault)

    def apply(self, t: float, channel: str, value: float) -> float:
        """The reading of ``channel`` at time ``t`` after any active fault."""
        for f in self.faults:
            if f.channel != channel or not f.active(t):
                continue
            if f.kind is FaultKind.NAN:
                return math.nan
            if f.kind is FaultKind.SPIKE:
                return value + f.magnitude
            if f.kind is FaultKind.FROZEN:
                return self._held.setdefault(channel, value)
        self._held.pop(channel, None)
        return value

    def dropped(self, t: float) -> bool:
        """True while a dropout fault is active (the sensor stops updating)."""
        return any(f.kind is FaultKind.DROPOUT and f.active(t) for f in self.faults)
