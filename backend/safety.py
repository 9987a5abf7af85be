"""The safety envelope (controllers.md section 8), applied between any controller and any plant.

It holds whatever the controller outputs, NaN included, because it sits outside the controllers:

- the commanded assistance never exceeds the session limit nor the device's hard limit (per joint
  in Nm for the exoskeleton; by vector norm in N for the end effector);
- near a joint range limit the assistance *toward* that limit fades linearly to zero; past the
  limit the device holds (protective stop);
- a protective stop (zero assistance, session paused with a reason) on non-finite or
  out-of-range sensor values, a sensor that stops updating or freezes, joint speed above the
  limit, interaction effort above the limit, or a control tick overrun beyond the budget;
- an emergency stop zeroes the assistance at the next tick and latches.

After a stop every command is zero until :meth:`SafetyEnvelope.reset` (a therapist's decision).
Plain floats: this runs every control tick. It imports nothing from the rest of ``backend``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

__all__ = ["SafetyEnvelope", "SafetyLimits", "SafetyStop", "StopKind", "estop_reason"]


def estop_reason(who: str) -> str:
    """The words of an emergency stop's reason, as the session stores and shows them."""
    return f"emergency stop by {who}"


class StopKind(StrEnum):
    """Why the envelope stopped the device."""

    NON_FINITE_SENSOR = "non_finite_sensor"
    SENSOR_OUT_OF_RANGE = "sensor_out_of_range"
    SENSOR_STALE = "sensor_stale"
    SENSOR_FROZEN = "sensor_frozen"
    POSITION_LIMIT = "position_limit"
    OVERSPEED = "overspeed"
    EFFORT_LIMIT = "effort_limit"
    TICK_OVERRUN = "tick_overrun"
    NON_FINITE_COMMAND = "non_finite_command"
    EMERGENCY_STOP = "emergency_stop"
    EXTERNAL = "external"


@dataclass(frozen=True, slots=True)
class SafetyStop:
    """A latched stop: when (s), why, and a sentence for the therapist."""

    t: float
    kind: StopKind
    message: str

    @property
    def emergency(self) -> bool:
        return self.kind is StopKind.EMERGENCY_STOP


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Limits of one session on one device.

    Attributes
    ----------
    command_limit : float
        The session's assistance limit (Nm per joint, or N of force norm), > 0; default tau0.
    device_limit : float
        The device's hard limit (exoskeleton 10 Nm per joint; end effector 40 N).
    position_ranges : tuple of (lo, hi)
        Per channel, the device's range of motion (rad, or m for a Cartesian workspace box).
    fade_margin : float
        Width (rad or m) inside each range limit over which assistance toward it fades to zero.
    max_speed : float
        rad/s (or m/s). Speed above which the device stops.
    max_effort : float
        Nm (or N). Measured interaction effort (per channel, or norm) above which the device stops.
    effort_sensor_range : float
        Nm (or N). A reading beyond this is physically impossible for the sensor: a fault.
    stale_after : float
        s. A measurement older than this stops the device (the sensor stopped updating).
    frozen_ticks : int
        Consecutive bit-identical readings of a noisy sensor that count as frozen (0 = off).
    tick_budget : float
        s. A control tick that takes longer than this stops the device.
    vector : bool
        True: channels are the axes of one Cartesian vector (end effector): the command is limited
        by norm and effort is judged by norm.
    """

    command_limit: float
    device_limit: float
    position_ranges: tuple[tuple[float, float], ...]
    fade_margin: float = 0.0873  # 5 deg
    max_speed: float = 3.0
    max_effort: float = 15.0
    effort_sensor_range: float = 100.0
    stale_after: float = 0.02
    frozen_ticks: int = 0
    tick_budget: float = 0.005
    vector: bool = False

    def __post_init__(self) -> None:
        for name in (
            "command_limit",
            "device_limit",
            "max_speed",
            "max_effort",
            "effort_sensor_range",
            "stale_after",
            "tick_budget",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if self.command_limit > self.device_limit:
            raise ValueError(
                f"the session limit ({self.command_limit}) exceeds the device's hard limit "
                f"({self.device_limit})"
            )
        if not (math.isfinite(self.fade_margin) and self.fade_margin >= 0.0):
            raise ValueError(f"fade_margin must be >= 0, got {self.fade_margin!r}")
        if not self.position_ranges:
            raise ValueError("position_ranges must name at least one channel")
        for lo, hi in self.position_ranges:
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"bad range ({lo}, {hi})")
            if 2 * self.fade_margin >= hi - lo:
                raise ValueError("fade_margin leaves no free range")
        if isinstance(self.frozen_ticks, bool) or self.frozen_ticks < 0:
            raise ValueError("frozen_ticks must be >= 0")

    @property
    def limit(self) -> float:
        """The effective command limit: the lower of the session's and the device's."""
        return min(self.command_limit, self.device_limit)


def _finite_all(values: Sequence[float]) -> bool:
    for v in values:  # noqa: SIM110 - a plain loop is 3x faster than all() here
        if v - v != 0.0:  # NaN and +-inf
            return False
    return True


def _magnitude(values: Sequence[float], vector: bool) -> float:
    """Euclidean norm (vector) or largest absolute value (per-channel)."""
    if vector:
        acc = 0.0
        for v in values:
            acc += v * v
        return math.sqrt(acc)
    m = 0.0
    for v in values:
        a = -v if v < 0.0 else v
        if a > m:
            m = a
    return m


class SafetyEnvelope:
    """Per-tick guard between a controller and a plant (see the module docstring).

    Call :meth:`check` with each fresh measurement, then :meth:`limit` on the controller's command;
    the result is what the plant may apply. :meth:`report_tick` takes the measured duration of a
    control tick.
    """

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self._n = len(limits.position_ranges)
        self._zero = (0.0,) * self._n
        self._cap = limits.limit
        self.stop: SafetyStop | None = None
        self._last_effort: tuple[float, ...] | None = None
        self._same = [0] * self._n

    @property
    def stopped(self) -> bool:
        return self.stop is not None

    def set_command_limit(self, command_limit: float) -> None:
        """The session's assistance limit for the trials to come (a therapist's change of the
        maximum assistance between trials); checked like the session's first: finite, > 0 and
        within the device's hard limit, else ``ValueError`` and the limit stays."""
        lim = self.limits
        self.limits = SafetyLimits(
            command_limit,
            lim.device_limit,
            lim.position_ranges,
            lim.fade_margin,
            lim.max_speed,
            lim.max_effort,
            lim.effort_sensor_range,
            lim.stale_after,
            lim.frozen_ticks,
            lim.tick_budget,
            lim.vector,
        )
        self._cap = self.limits.limit

    def reset(self) -> None:
        """Clear a latched protective stop (not allowed after an emergency stop)."""
        if self.stop is not None and self.stop.emergency:
            raise RuntimeError("an emergency stop ends the session; it cannot be reset")
        self.stop = None
        self._last_effort = None
        self._same = [0] * self._n

    def _trip(self, t: float, kind: StopKind, message: str) -> SafetyStop:
        if self.stop is None or (kind is StopKind.EMERGENCY_STOP and not self.stop.emergency):
            self.stop = SafetyStop(t, kind, message)
        return self.stop

    def emergency_stop(self, t: float, who: str = "operator") -> SafetyStop:
        """Latch an emergency stop: zero assistance from the next tick on."""
        return self._trip(t, StopKind.EMERGENCY_STOP, estop_reason(who))

    def protective_stop(self, t: float, message: str) -> SafetyStop:
        """Latch a protective stop for a reason found outside the envelope (e.g. a full queue)."""
        return self._trip(t, StopKind.EXTERNAL, message)

    def report_tick(self, t: float, duration_s: float) -> SafetyStop | None:
        """Stop if a control tick took longer than the budget."""
        if not duration_s <= self.limits.tick_budget:
            return self._trip(
                t,
                StopKind.TICK_OVERRUN,
                f"control tick took {duration_s * 1e3:.1f} ms (budget "
                f"{self.limits.tick_budget * 1e3:.1f} ms)",
            )
        return None

    def check(
        self,
        t: float,
        stamp: float,
        positions: tuple[float, ...],
        velocities: tuple[float, ...],
        efforts: tuple[float, ...],
    ) -> SafetyStop | None:
        """Check one measurement (sampled at ``stamp``, s) at time ``t``; return any stop."""
        if self.stop is not None:
            return self.stop
        lim = self.limits
        n = self._n
        if len(positions) != n or len(velocities) != n or len(efforts) != n:
            return self._trip(
                t, StopKind.SENSOR_OUT_OF_RANGE, f"expected {n} channels from the sensors"
            )
        # one sum is NaN if any input is NaN or infinite (inf - inf = NaN): the common, all-good
        # case costs a handful of float operations
        total = t + stamp
        for seq in (positions, velocities, efforts):
            for v in seq:
                total += v
        if total - total != 0.0:
            return self._trip(t, StopKind.NON_FINITE_SENSOR, "a sensor reported a non-finite value")
        if t - stamp > lim.stale_after:
            return self._trip(
                t, StopKind.SENSOR_STALE, f"no new sensor data for {(t - stamp) * 1e3:.0f} ms"
            )
        ranges = lim.position_ranges
        for i in range(n):
            q = positions[i]
            lo, hi = ranges[i]
            if q < lo or q > hi:
                return self._trip(
                    t,
                    StopKind.POSITION_LIMIT,
                    f"channel {i} at {q:.4f} is outside its range [{lo}, {hi}]",
                )
        speed = _magnitude(velocities, lim.vector)
        if speed > lim.max_speed:
            return self._trip(
                t, StopKind.OVERSPEED, f"speed {speed:.2f} above the limit {lim.max_speed}"
            )
        effort = _magnitude(efforts, lim.vector)
        if effort > lim.effort_sensor_range:
            return self._trip(
                t,
                StopKind.SENSOR_OUT_OF_RANGE,
                f"effort reading {effort:.1f} is beyond the sensor's range",
            )
        if effort > lim.max_effort:
            return self._trip(
                t,
                StopKind.EFFORT_LIMIT,
                f"interaction {effort:.1f} above the limit {lim.max_effort}",
            )
        if lim.frozen_ticks:
            last = self._last_effort
            counts = self._same
            for j in range(n):
                e = efforts[j]
                if last is not None and e == last[j]:
                    counts[j] += 1
                    if counts[j] >= lim.frozen_ticks:
                        return self._trip(
                            t,
                            StopKind.SENSOR_FROZEN,
                            f"effort sensor {j} frozen for {counts[j]} ticks",
                        )
                else:
                    counts[j] = 1
            self._last_effort = efforts  # a tuple: kept as it is, not copied
        return None

    def limit(
        self, t: float, command: tuple[float, ...], positions: tuple[float, ...]
    ) -> tuple[float, ...]:
        """The command the plant may apply: zero when stopped, clamped and faded otherwise."""
        if self.stop is not None:
            return self._zero
        n = self._n
        if len(command) != n or not _finite_all(command):
            self._trip(
                t, StopKind.NON_FINITE_COMMAND, "the controller produced a non-finite command"
            )
            return self._zero
        lim = self.limits
        cap = self._cap
        margin = lim.fade_margin
        out = list(command)
        if lim.vector:
            norm = _magnitude(out, True)
            if norm > cap:
                scale = cap / norm
                out = [c * scale for c in out]
        else:
            out = [cap if c > cap else (-cap if c < -cap else c) for c in out]
        if margin > 0.0:
            for i, (lo, hi) in enumerate(lim.position_ranges):
                q = positions[i]
                c = out[i]
                if q - q != 0.0:
                    out[i] = 0.0
                elif c > 0.0 and q > hi - margin:
                    out[i] = c * max(0.0, (hi - q) / margin)
                elif c < 0.0 and q < lo + margin:
                    out[i] = c * max(0.0, (q - lo) / margin)
        return tuple(out)
