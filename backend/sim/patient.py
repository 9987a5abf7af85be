"""Virtual patients: the human's own joint torque (exoskeleton) or hand force (end effector).

All parameters of a virtual patient are in :class:`VirtualPatient` (the table below); the drivers
:class:`ExoPatient` and :class:`EndEffectorPatient` turn them into a torque or force every tick.
Everything random comes from a numpy generator seeded by the caller, so a patient is
deterministic for a given seed.

| parameter | unit | meaning |
|---|---|---|
| `strength_nm` | Nm | maximum voluntary torque at the task joint (shoulder and elbow alike) |
| `active_rom` | fraction | share of the task's range the patient reaches by their own effort |
| `movement_time_s` | s | duration of a minimum-jerk reach over a full-range phase |
| `reaction_delay_s` | s | delay between a phase's cue and the start of the reach |
| `spasticity_nms` | Nm s/rad | velocity-dependent resistance above `spasticity_threshold` rad/s |
| `tone_nm_per_rad` | Nm/rad | passive stiffness of the joint toward the rest posture |
| `tremor_nm`, `tremor_hz` | Nm, Hz | sinusoidal tremor torque |
| `noise_nm` | Nm | standard deviation of motor noise (low-pass filtered, 20 ms) |
| `path_error` | fraction | amplitude of the wobble of the intended path, as a share of the range |
| `slacking` | 0..1 | effort falls by `slacking * assistance / tau0` as the robot helps |
| `fatigue_per_trial` | fraction | strength lost per trial (multiplicative) |
| `learning_per_trial` | fraction | movement time and path error shrink by this per trial |
| `hand_speed_mps` | m/s | end effector: the subject's speed along the path when active |
| `hand_stiffness_n_per_m` | N/m | end effector: how firmly the subject steers the handle |
| `arm_weight_n` | N | end effector: the arm's weight hanging on the handle when relaxed |
| `poor_push_n` | N | end effector: force away from the path in `poor` laps |
| `deviation_m` | m | end effector, active: an outward excursion past R_m once a period |
| `deviation_period_s` | s | end effector, active: the period of those excursions |

The reach controller of the exoskeleton patient is a PD toward a minimum-jerk trajectory with a
feed-forward of their own limb's weight (an internal model), saturated at the strength: a patient
whose strength is below the weight of forearm + bottle cannot lift it; a patient whose active range
is short holds at its end until the robot helps. The patient never pulls back against the robot
along the movement (they relax when ahead of their intention).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

import numpy as np

from backend.sim.actuators import NoiseSource

Sex = Literal["F", "M", "U"]  # U: not reported (seed 1 Table 7 gives no sex)
EEMode = Literal["active", "poor", "slacking"]
EE_MODES: tuple[str, ...] = ("active", "poor", "slacking")
OVERREACH = 1.04  # the intended movement, as a share of the phase's range
#: the able-bodied reference movement (the healthy reference of the QoM, backend.sim.tasks)
HEALTHY_REACTION_DELAY_S = 0.25
HEALTHY_MOVEMENT_TIME_S = 1.5


@dataclass(frozen=True, slots=True)
class VirtualPatient:
    """A simulated person and their impairment (see the module table for the parameters)."""

    id: str
    age: int
    sex: Sex
    weight_kg: float
    height_m: float
    clinical_rating: int | None = None
    rating_note: str = ""
    description: str = ""
    strength_nm: float = 25.0
    active_rom: float = 1.2
    movement_time_s: float = HEALTHY_MOVEMENT_TIME_S
    reaction_delay_s: float = HEALTHY_REACTION_DELAY_S
    spasticity_nms: float = 0.0
    spasticity_threshold: float = 0.5
    tone_nm_per_rad: float = 0.2
    tremor_nm: float = 0.0
    tremor_hz: float = 5.0
    noise_nm: float = 0.02
    path_error: float = 0.01
    slacking: float = 0.0
    fatigue_per_trial: float = 0.0
    learning_per_trial: float = 0.0
    hand_speed_mps: float = 0.11
    hand_stiffness_n_per_m: float = 300.0
    arm_weight_n: float = 8.0
    poor_push_n: float = 14.0
    deviation_m: float = 0.06
    deviation_period_s: float = 6.0

    def __post_init__(self) -> None:
        if self.sex not in ("F", "M", "U"):
            raise ValueError(f"sex must be F, M or U, got {self.sex!r}")
        if self.clinical_rating is not None and self.clinical_rating not in (0, 1, 2, 3):
            raise ValueError("clinical_rating is on the ARAT-adapted 0-3 scale")
        for name in (
            "weight_kg",
            "height_m",
            "strength_nm",
            "active_rom",
            "movement_time_s",
            "hand_speed_mps",
            "hand_stiffness_n_per_m",
            "tremor_hz",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0, got {v!r}")
        for name in (
            "reaction_delay_s",
            "spasticity_nms",
            "spasticity_threshold",
            "tone_nm_per_rad",
            "tremor_nm",
            "noise_nm",
            "path_error",
            "fatigue_per_trial",
            "learning_per_trial",
            "arm_weight_n",
            "poor_push_n",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        if not 0.0 <= self.slacking <= 1.0:
            raise ValueError("slacking must lie in [0, 1]")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_(self, **changes: Any) -> VirtualPatient:
        """A copy with some parameters changed."""
        return replace(self, **changes)


def min_jerk(s: float) -> tuple[float, float]:
    """Minimum-jerk position and its derivative d/ds at normalised time s in [0, 1]."""
    if s <= 0.0:
        return 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0
    s2 = s * s
    return s2 * s * (10.0 - 15.0 * s + 6.0 * s2), 30.0 * s2 * (1.0 - s) * (1.0 - s)


@dataclass(slots=True)
class _Reach:
    t0: float = 0.0
    q0: float = 0.0
    amplitude: float = 0.0  # rad, signed
    duration: float = 1.0
    direction: int = 0
    wobble_phase: float = 0.0


@dataclass(slots=True)
class ExoPatient:
    """The patient's torque at the exoskeleton's task joint, tick by tick.

    Call :meth:`start_trial` at each trial's start, :meth:`cue` when a movement phase begins, then
    :meth:`torque` every tick.
    """

    patient: VirtualPatient
    rng: np.random.Generator
    kp: float = 40.0  # Nm/rad, stiffness of the patient's reach controller
    kd: float = 4.0  # Nm s/rad
    q_rest: float = 0.0
    trial: int = 0
    reach: _Reach = field(default_factory=_Reach)
    _noise: NoiseSource | None = None
    _noise_state: float = 0.0
    _strength: float = 0.0
    _mt: float = 1.0
    _path_error: float = 0.0
    _rom: float = 1.0

    def __post_init__(self) -> None:
        self._noise = NoiseSource(self.rng, self.patient.noise_nm)
        self._rom = max(self.patient.active_rom, 1e-3)
        self.start_trial(1)

    def start_trial(self, trial: int) -> None:
        """Apply fatigue and learning for trial ``trial`` (1-based)."""
        p = self.patient
        self.trial = trial
        k = trial - 1
        self._strength = p.strength_nm * (1.0 - p.fatigue_per_trial) ** k
        self._mt = p.movement_time_s * (1.0 - p.learning_per_trial) ** k
        self._path_error = p.path_error * (1.0 - p.learning_per_trial) ** k

    def cue(
        self, t: float, q_start: float, direction: int, phase_range: float, full_range: float
    ) -> None:
        """A movement phase starts at time ``t`` (s): move ``direction * phase_range`` (rad)."""
        p = self.patient
        # people aim a little past the goal (the mouth, the far side of the table)
        reach = min(OVERREACH, p.active_rom) * phase_range
        self.reach = _Reach(
            t0=t + p.reaction_delay_s,
            q0=q_start,
            amplitude=direction * reach,
            duration=max(0.3, self._mt * math.sqrt(phase_range / full_range)),
            direction=direction,
            wobble_phase=float(self.rng.uniform(0.0, 2.0 * math.pi)),
        )

    def rest(self) -> None:
        """Between phases and trials: hold still."""
        self.reach = _Reach(t0=0.0, q0=0.0, amplitude=0.0, duration=1.0, direction=0)

    def intended(self, t: float) -> tuple[float, float]:
        """The intended angle (rad) and speed (rad/s) at time ``t``."""
        r = self.reach
        s = (t - r.t0) / r.duration
        pos, vel = min_jerk(s)
        q = r.q0 + r.amplitude * pos
        qd = r.amplitude * vel / r.duration
        if 0.0 < s < 1.0 and self._path_error > 0.0:
            w = self._path_error * abs(r.amplitude) / self._rom
            q += w * math.sin(math.pi * s) * math.sin(2.0 * math.pi * 1.5 * s + r.wobble_phase)
        return q, qd

    def torque(
        self, t: float, q: float, qd: float, gravity: float, assistance: float, tau0: float
    ) -> float:
        """The patient's torque (Nm) at the task joint.

        ``gravity`` is the torque (Nm) that holds the limb against gravity at ``q`` (the patient's
        internal model); ``assistance`` the robot's current assistance torque (Nm); ``tau0`` the
        session's maximum assistance, for slacking.
        """
        p = self.patient
        r = self.reach
        effort = self._strength
        if p.slacking > 0.0 and tau0 > 0.0:
            share = abs(assistance) / tau0
            effort *= 1.0 - p.slacking * (share if share < 1.0 else 1.0)
        if r.direction == 0:
            tau = 0.0  # at rest between trials: relaxed, the forearm on the table
        else:
            q_i, qd_i = self.intended(t)
            err = q_i - q
            derr = qd_i - qd
            if r.direction * err < 0.0:  # ahead of the intention: relax, never pull back
                err = 0.0
                derr = 0.0 if r.direction * derr < 0.0 else derr
            tau = self.kp * err + self.kd * derr + gravity
        tau = effort if tau > effort else (-effort if tau < -effort else tau)
        # passive properties, not under voluntary control
        if p.spasticity_nms > 0.0 and abs(qd) > p.spasticity_threshold:
            tau -= p.spasticity_nms * (qd - math.copysign(p.spasticity_threshold, qd))
        tau -= p.tone_nm_per_rad * (q - self.q_rest)
        if p.tremor_nm > 0.0:
            tau += p.tremor_nm * math.sin(2.0 * math.pi * p.tremor_hz * t)
        if p.noise_nm > 0.0 and self._noise is not None:
            self._noise_state += 0.05 * (self._noise() * 4.4 - self._noise_state)
            tau += self._noise_state
        return tau


@dataclass(slots=True)
class EndEffectorPatient:
    """The subject's hand force on the end-effector handle (N, world frame), tick by tick.

    ``mode`` (``active``, ``poor``, ``slacking``) can be switched per lap (seed 2, section 4.1).
    The subject steers toward an intended point that travels along the circle at their speed;
    ``poor`` aims 50 mm outside the path and pushes outward; ``slacking`` leaves only the arm's
    weight on the handle.
    """

    patient: VirtualPatient
    rng: np.random.Generator
    center: tuple[float, float, float]
    radius: float
    mode: str = "active"
    max_force_n: float = 25.0
    force_time_constant_s: float = 0.05  # muscles do not switch force instantly
    _angle: float | None = None
    _noise: NoiseSource | None = None
    _deviation_phase: float = 0.0
    _f: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.mode not in EE_MODES:
            raise ValueError(f"mode must be one of {EE_MODES}")
        self._noise = NoiseSource(self.rng, 0.3)
        self._deviation_phase = float(self.rng.uniform(0.0, 2.0 * math.pi))

    def set_mode(self, mode: str) -> None:
        if mode not in EE_MODES:
            raise ValueError(f"mode must be one of {EE_MODES}, got {mode!r}")
        self.mode = mode

    def force(
        self, t: float, p: tuple[float, float, float], v: tuple[float, float, float], dt: float
    ) -> tuple[float, float, float]:
        """Hand force (N) at time ``t`` (s) with the hand at ``p`` (m) moving at ``v`` (m/s)."""
        cx, cy, cz = self.center
        ang_hand = math.atan2(p[1] - cy, p[0] - cx)
        if self._angle is None:
            self._angle = ang_hand
        noise = self._noise
        assert noise is not None
        nx, ny, nz = noise(), noise(), noise()
        if self.mode == "slacking":
            self._angle = ang_hand
            return (nx * 0.3, ny * 0.3, -self.patient.arm_weight_n + nz * 0.3)
        pat = self.patient
        omega = pat.hand_speed_mps / self.radius
        # the intended point leads the hand, never by more than a quarter turn
        self._angle += omega * dt
        lead = (self._angle - ang_hand + math.pi) % (2.0 * math.pi) - math.pi
        if lead > 0.6:
            self._angle = ang_hand + 0.6
        elif lead < 0.0:
            self._angle = ang_hand
        a = self._angle
        if self.mode == "poor":
            r = self.radius + 0.050
        else:  # active, "occasionally with appropriately large deviations" (seed 2, 4.1)
            bump = math.sin(2.0 * math.pi * t / pat.deviation_period_s + self._deviation_phase)
            r = self.radius + (pat.deviation_m * bump**3 if bump > 0.0 else 0.0)
        tx, ty = cx + r * math.cos(a), cy + r * math.sin(a)
        k = pat.hand_stiffness_n_per_m
        d = 2.0 * math.sqrt(k * 0.5)  # critically damped for a 0.5 kg handle
        vx_t, vy_t = -math.sin(a) * pat.hand_speed_mps, math.cos(a) * pat.hand_speed_mps
        fx = k * (tx - p[0]) + d * (vx_t - v[0])
        fy = k * (ty - p[1]) + d * (vy_t - v[1])
        fz = k * (cz - p[2]) - d * v[2]
        if self.mode == "poor":
            ux, uy = math.cos(ang_hand), math.sin(ang_hand)
            fx += pat.poor_push_n * ux
            fy += pat.poor_push_n * uy
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if norm > self.max_force_n:
            s = self.max_force_n / norm
            fx, fy, fz = fx * s, fy * s, fz * s
        return (fx + nx, fy + ny, fz + nz)
