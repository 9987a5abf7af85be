"""Virtual patients: the human's own joint torque (exoskeleton) or hand force (end effector).

All parameters of a virtual patient are in :class:`VirtualPatient` (the table below); the drivers
:class:`ExoPatient` and :class:`EndEffectorPatient` turn them into a torque or force every tick.
Everything random comes from a numpy generator seeded by the caller, so a patient is
deterministic for a given seed.

| parameter | unit | meaning |
|---|---|---|
| `strength_nm` | Nm | maximum voluntary torque at the task joint (shoulder and elbow alike) |
| `active_rom` | fraction | share of the task's range, from a phase's start, that is free |
| `movement_time_s` | s | a full-range reach with no load to carry (sets the unloaded speed) |
| `reaction_delay_s` | s | delay between a phase's cue and the start of the reach |
| `spasticity_nms` | Nm s/rad | velocity-dependent resistance above `spasticity_threshold` rad/s |
| `tone_nm_per_rad` | Nm/rad | passive stiffness of the joint toward the rest posture |
| `tremor_nm`, `tremor_hz` | Nm, Hz | sinusoidal tremor torque |
| `noise_nm` | Nm | standard deviation of motor noise (low-pass filtered, 20 ms) |
| `path_error` | fraction | amplitude of the wobble of the intended path, as a share of the range |
| `slacking` | 0..1 | effort falls by `slacking * assistance / max(tau0, 3.5 Nm)` as it helps |
| `fatigue_per_trial` | fraction | strength lost per trial (multiplicative) |
| `learning_per_trial` | fraction | movement time and path error shrink by this per trial |
| `hill_curvature` | 1 | Hill's a/F0: how fast the speed falls as the load nears the strength |
| `end_range_share` | fraction | co-contraction reaches the strength this share past `active_rom` |
| `yield_time_s` | s | how fast the intention follows an arm moved ahead of it |
| `hand_speed_mps` | m/s | end effector: the subject's speed along the path when active |
| `hand_stiffness_n_per_m` | N/m | end effector: how firmly the subject steers the handle |
| `arm_weight_n` | N | end effector: the arm's weight hanging on the handle when relaxed |
| `poor_push_n` | N | end effector: force away from the path in `poor` laps |
| `deviation_m` | m | end effector, active: an outward excursion past R_m once a period |
| `deviation_period_s` | s | end effector, active: the period of those excursions |

The exoskeleton patient (:class:`ExoPatient`) follows an intended movement with an impedance (a
PD with a feed-forward of their own limb's weight: an internal model), saturated at the strength.
How fast the intention moves follows Hill's force-velocity relation from the load against the
strength, and the load is the limb's weight and tone along the movement, the stretched
antagonists past the active range, less the device's help: a patient whose strength is below the
weight of forearm + bottle cannot lift it unaided, and lifts it slowly with a little help; one
whose active range is short slows to a stop at its end, and goes further the more the device
helps. Completion time and accuracy therefore change smoothly with the assistance
(docs/simulator.md, "A graded response to assistance").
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
    hill_curvature: float = 0.25
    end_range_share: float = 0.4
    yield_time_s: float = 0.2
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
            "hill_curvature",
            "yield_time_s",
            "end_range_share",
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


#: min-jerk's peak speed over its mean speed: a reach of amplitude A at peak speed w takes
#: ``MIN_JERK_PEAK * A / w`` seconds
MIN_JERK_PEAK = 1.875
#: s. The patient feels the device's help with this lag (a first-order filter)
FELT_ASSISTANCE_S = 0.2
#: the last part of a reach (as a share of its range) over which the intended speed falls to 0
ARRIVAL_SHARE = 0.15
#: rad. A lead of the arm over the intention smaller than this is not the device's doing
YIELD_DEADBAND_RAD = 0.01
#: N·m. Slacking follows the help against at least this much (seed 1's maximum assistance), so a
#: session with a lower maximum does not make a little help count as all of it
SLACK_REFERENCE_NM = 3.5


def hill_speed(load: float, capacity: float, curvature: float) -> float:
    """Hill's force-velocity relation of muscle, as a share of the unloaded speed (0..1).

    ``(F + a)(v + b) = (F0 + a) b`` with ``a = curvature * F0`` and ``b = curvature * v_max``
    (Hill 1938; Wilkie 1950 on the human elbow flexors) solved for ``v / v_max`` at the load
    ``F = load`` and the strength ``F0 = capacity``: 1 with no load (or a load that helps), 0 at
    the strength, smooth and decreasing in between."""
    if capacity <= 0.0:
        return 0.0
    u = load / capacity
    if u <= 0.0:
        return 1.0
    if u >= 1.0:
        return 0.0
    return curvature * (1.0 - u) / (u + curvature)


@dataclass(slots=True)
class _Reach:
    t0: float = 0.0
    q0: float = 0.0
    span: float = 0.0  # rad, the phase's range (unsigned)
    direction: int = 0
    wobble_phase: float = 0.0
    x: float = 0.0  # intended progress, as a share of the phase's range (0 ... OVERREACH)
    xd: float = 0.0  # its rate (1/s)
    x_lambda: float = 1.0  # where the antagonists start to co-contract (share of the phase)
    end_share: float = 0.4  # over which share of the phase their resistance grows to the strength
    accel_s: float = 0.3  # s, the intended speed rises from 0 over this time


@dataclass(slots=True)
class ExoPatient:
    """The patient's torque at the exoskeleton's task joint, tick by tick.

    Call :meth:`start_trial` at each trial's start, :meth:`cue` when a movement phase begins, then
    :meth:`torque` every tick.

    The patient follows an intended movement with an impedance (a PD with a feed-forward of their
    own limb's weight), saturated at their strength. The intended movement goes as fast as their
    strength allows against what holds it back (Hill's force-velocity relation,
    :func:`hill_speed`): the limb's weight and tone along the movement, the stretched antagonists
    past the end of the active range (a stiffness from ``active_rom`` on: the stretch-reflex
    threshold of spasticity), less the help the device gives. Help therefore shares the effort:
    the more the device gives, the lighter the load, the faster and further the patient moves,
    smoothly, and the patient is never thrown to the goal. Where the arm is moved ahead of the
    intention, the intention follows it (``yield_time_s``): the patient goes along with a movement
    made for them.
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
    _mt: float = 1.0  # s, this trial's unloaded full-range reach (after learning)
    _speed: float = 1.0  # rad/s, the unloaded peak speed of the current phase (set by cue)
    _path_error: float = 0.0
    _felt: float = 0.0  # Nm, the device's help along the movement as the patient feels it
    _t_last: float = 0.0

    def __post_init__(self) -> None:
        self._noise = NoiseSource(self.rng, self.patient.noise_nm)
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
        mt = self._mt
        # the unloaded peak speed: a full-range min-jerk reach in movement_time_s
        self._speed = MIN_JERK_PEAK * full_range / mt
        self.reach = _Reach(
            t0=t + p.reaction_delay_s,
            q0=q_start,
            span=phase_range,
            direction=direction,
            wobble_phase=float(self.rng.uniform(0.0, 2.0 * math.pi)),
            x=0.0,
            xd=0.0,
            # the active range is a share of the task's whole range, from the phase's start
            x_lambda=p.active_rom * full_range / phase_range,
            end_share=p.end_range_share * full_range / phase_range,
            accel_s=0.25 * mt * phase_range / full_range,
        )
        self._felt = 0.0
        self._t_last = t

    def rest(self) -> None:
        """Between phases and trials: hold still."""
        self.reach = _Reach(t0=0.0, q0=0.0, span=0.0, direction=0)
        self._felt = 0.0

    def intended(self, t: float) -> tuple[float, float]:
        """The intended angle (rad) and speed (rad/s) now (``t`` is the time of the last tick)."""
        r = self.reach
        q = r.q0 + r.direction * r.span * r.x
        qd = r.direction * r.span * r.xd
        if 0.0 < r.x < OVERREACH and self._path_error > 0.0:
            share = r.x / OVERREACH
            w = self._path_error * r.span
            q += w * math.sin(math.pi * share) * math.sin(3.0 * math.pi * share + r.wobble_phase)
        return q, qd

    def _advance(
        self, t: float, q: float, gravity: float, assistance: float, effort: float
    ) -> None:
        """Move the intention on by one tick (see the class docstring)."""
        r = self.reach
        p = self.patient
        dt = t - self._t_last
        self._t_last = t
        if dt <= 0.0:
            return
        if dt > 0.01:
            dt = 0.01
        d = float(r.direction)
        a = dt / FELT_ASSISTANCE_S
        self._felt += (a if a < 1.0 else 1.0) * (d * assistance - self._felt)
        if t < r.t0 or r.x >= OVERREACH:
            r.xd = 0.0
            return
        # what holds the movement back, along it (Nm): the limb's weight, tone, and past the
        # active range the stretched antagonists; less the help felt
        load = d * gravity + d * p.tone_nm_per_rad * (q - self.q_rest)
        past = r.x - r.x_lambda
        if past > 0.0:  # co-contraction grows with the effort (a share of the strength)
            load += effort * past / r.end_share
        load -= self._felt
        speed = self._speed * hill_speed(load, effort, p.hill_curvature)  # rad/s
        ramp = (t - r.t0) / r.accel_s if r.accel_s > 0.0 else 1.0
        if ramp < 1.0:
            speed *= ramp * ramp * (3.0 - 2.0 * ramp)
        left = (OVERREACH - r.x) / ARRIVAL_SHARE
        if left < 1.0:
            speed *= left if left > 0.05 else 0.05
        xd = speed / r.span if r.span > 0.0 else 0.0
        # the arm moved ahead of the intention (by the device): the intention follows; not for
        # the tremor's and the noise's millimetres (a ratchet would carry it past the stall)
        lead = d * (q - (r.q0 + d * r.span * r.x)) - YIELD_DEADBAND_RAD
        if lead > 0.0 and r.span > 0.0:
            xd += lead / r.span / p.yield_time_s
        r.xd = xd
        x = r.x + xd * dt
        r.x = x if x < OVERREACH else OVERREACH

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
        if p.slacking > 0.0:
            share = abs(assistance) / (tau0 if tau0 > SLACK_REFERENCE_NM else SLACK_REFERENCE_NM)
            effort *= 1.0 - p.slacking * (share if share < 1.0 else 1.0)
        if r.direction == 0:
            tau = 0.0  # at rest between trials: relaxed, the forearm on the table
        else:
            self._advance(t, q, gravity, assistance, effort)
            q_i, qd_i = self.intended(t)
            tau = self.kp * (q_i - q) + self.kd * (qd_i - qd) + gravity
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
