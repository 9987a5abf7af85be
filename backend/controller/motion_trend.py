"""Motion-trend adaptive assistance force field (seed 2, eqs. 10-33, Table 3).

An end-effector robot guides the hand along a target trajectory with a normal force field that
pulls the hand back toward the path and a tangential field that pushes it along. Both adapt
to the subject's performance and to the trend of the interaction force: when the subject pushes
toward the path (normal) or drives the handle along it (tangential) the field eases off at
once. See controllers.md section 6 for how the printed equations are read (three typos fixed).

The step runs at the admittance period (8 ms); it uses plain floats for the 3-vectors.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any, Protocol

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
    "CircleTrajectory",
    "MotionTrendController",
    "MotionTrendDiagnostics",
    "MotionTrendParams",
    "PolylineTrajectory",
    "Trajectory",
    "WeightedMovingMean",
    "norm3",
    "normal_field_magnitude",
]

Vec3 = tuple[float, float, float]

#: m. Beyond this distance from the path the normal field stops growing, so its output stays
#: finite for any input; the safety envelope stops the session long before (40 N limit).
D_FIELD_CAP = 1.0


def _vec3(x: ArrayLike, name: str) -> Vec3:
    if isinstance(x, tuple) and len(x) == 3:  # fast path for the control loop
        return (float(x[0]), float(x[1]), float(x[2]))
    a = np.asarray(x, dtype=np.float64).ravel()
    if a.shape != (3,):
        raise ControllerInputError(f"{name} must be a 3-vector, got shape {a.shape}")
    return (float(a[0]), float(a[1]), float(a[2]))


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def norm3(a: Vec3) -> float:
    """|a| of a 3-vector of floats."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec3, name: str) -> Vec3:
    n = norm3(a)
    if not (math.isfinite(n) and n > 0.0):
        raise ControllerParameterError(f"{name} must be a finite non-zero vector")
    return (a[0] / n, a[1] / n, a[2] / n)


class WeightedMovingMean:
    """Moving mean with linearly rising weights (seed 2, eqs. 19-20, 24, 28, 30, 33).

    Over a window of ``w`` frames, oldest i = 1 to newest i = w, the weights are
    ``K_w^i = K_w_min + (K_w_max - K_w_min) i / w`` (the paper prints "+" between the limits: a
    typo) and the mean is ``sum K_w^i x_i / sum K_w^i``. The frame of age j (0 = newest) always has
    weight ``K_w^(w-j)``; until the window is full the mean runs over the frames seen.

    Each :meth:`push` costs O(1): it keeps the plain sum S and the age-weighted sum T of the window,
    so the weighted sum is ``K_w_max S - c T`` with ``c = (K_w_max - K_w_min) / w``. The sums are
    rebuilt exactly (math.fsum) every ``16 w`` pushes so rounding cannot drift (amortised O(1/16)).

    Parameters
    ----------
    window : int
        w, frames (>= 1).
    w_min, w_max : float
        K_w_min, K_w_max; 0 <= w_min <= w_max, w_max > 0.
    """

    __slots__ = (
        "_buf",
        "_c",
        "_count_since_sync",
        "_s",
        "_sync_every",
        "_t",
        "w_max",
        "w_min",
        "window",
    )

    def __init__(self, window: int, w_min: float = 0.4, w_max: float = 1.0) -> None:
        require_count("window", window)
        if not (
            math.isfinite(w_min) and math.isfinite(w_max) and 0.0 <= w_min <= w_max and w_max > 0.0
        ):
            raise ControllerParameterError(
                f"weights need 0 <= w_min <= w_max and w_max > 0, got {w_min!r}, {w_max!r}"
            )
        self.window = window
        self.w_min = float(w_min)
        self.w_max = float(w_max)
        self._c = (self.w_max - self.w_min) / window
        self._buf: deque[float] = deque()
        self._s = 0.0  # sum of x over the window
        self._t = 0.0  # sum of age * x (age 0 = newest)
        self._sync_every = 16 * window
        self._count_since_sync = 0

    def reset(self) -> None:
        self._buf.clear()
        self._s = 0.0
        self._t = 0.0
        self._count_since_sync = 0

    def __len__(self) -> int:
        return len(self._buf)

    @property
    def value(self) -> float:
        """The current weighted mean (NaN before the first push)."""
        n = len(self._buf)
        if n == 0:
            return math.nan
        c = self._c
        norm = n * self.w_max - c * (n * (n - 1) * 0.5)
        return (self.w_max * self._s - c * self._t) / norm  # eq. 20, seed 2

    def push(self, x: float) -> float:
        """Add the newest frame ``x`` (finite) and return the weighted mean."""
        if not math.isfinite(x):
            raise ControllerInputError(f"non-finite sample {x!r}")
        buf = self._buf
        self._t += self._s  # every frame ages by one
        self._s += x
        buf.append(x)
        if len(buf) > self.window:
            old = buf.popleft()  # its age is now w
            self._s -= old
            self._t -= self.window * old
        self._count_since_sync += 1
        if self._count_since_sync >= self._sync_every:
            self._resync()
        return self.value

    def _resync(self) -> None:
        n = len(self._buf)
        self._s = math.fsum(self._buf)
        self._t = math.fsum([(n - 1 - i) * x for i, x in enumerate(self._buf)])
        self._count_since_sync = 0


def normal_field_magnitude(
    d: float,
    k_an: float,
    r_s: float = 0.015,
    r_m: float = 0.040,
    a: float = 50.0,
) -> float:
    """Magnitude of the normal stiffness field F_an1 (seed 2, eq. 12), in N.

    Parameters
    ----------
    d : float
        m. Distance of the hand from the path (>= 0).
    k_an : float
        N/m. Field stiffness K_ani (>= 0).
    r_s, r_m : float
        m. Radii of the free region (no force) and of the linear region, ``0 <= r_s < r_m``.
    a : float
        1/m. Rate at which the stiffness grows beyond r_m.

    Returns
    -------
    float
        ``0`` for d < r_s; ``k_an (d - r_s)`` for r_s <= d < r_m;
        ``(k_an + a k_an (d - r_m)) (d - r_s)`` beyond. Distances over ``D_FIELD_CAP`` (1 m)
        count as 1 m, so the result is finite for any finite or infinite input; NaN gives NaN.
    """
    if not (0.0 <= r_s < r_m) or not math.isfinite(r_m) or not (math.isfinite(a) and a >= 0.0):
        raise ControllerParameterError(f"need 0 <= r_s < r_m and a >= 0, got {r_s}, {r_m}, {a}")
    if d != d or k_an != k_an:
        return math.nan
    if k_an < 0.0 or d < 0.0:
        raise ControllerInputError(f"d and k_an must be >= 0, got {d!r}, {k_an!r}")
    if d < r_s:
        return 0.0
    d = min(d, D_FIELD_CAP)
    k_an = min(k_an, 1e9)
    if d < r_m:
        return k_an * (d - r_s)  # eq. 12, second region
    return (k_an + a * k_an * (d - r_m)) * (d - r_s)  # eq. 12, third region


class Trajectory(Protocol):
    """A target path: the closest point to the hand and the direction of travel there (eq. 10)."""

    def closest(self, p: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...

    def closest_floats(self, p: Vec3) -> tuple[Vec3, Vec3]: ...


class CircleTrajectory:
    """A circle: ``center`` (m), ``radius`` (m), plane ``normal``; travel counter-clockwise.

    Seed 2's target is the horizontal circle centred at (0, 0.500, -0.050) m, radius 0.120 m.
    """

    def __init__(
        self,
        center: ArrayLike,
        radius: float,
        normal: ArrayLike = (0.0, 0.0, 1.0),
    ) -> None:
        self.center = _vec3(center, "center")
        require_positive("radius", radius, "m")
        self.radius = float(radius)
        self.normal = _unit(_vec3(normal, "normal"), "normal")
        # a fixed in-plane direction for the degenerate case of a hand on the axis
        helper = (1.0, 0.0, 0.0) if abs(self.normal[0]) < 0.9 else (0.0, 1.0, 0.0)
        self._e1 = _unit(_cross(self.normal, helper), "e1")

    @property
    def length(self) -> float:
        """m. Circumference."""
        return 2.0 * math.pi * self.radius

    def closest_floats(self, p: Vec3) -> tuple[Vec3, Vec3]:
        c = self.center
        nz = self.normal
        v = (p[0] - c[0], p[1] - c[1], p[2] - c[2])
        h = _dot(v, nz)
        r = (v[0] - h * nz[0], v[1] - h * nz[1], v[2] - h * nz[2])  # in-plane offset
        rn = norm3(r)
        radial = self._e1 if not rn > 1e-12 else (r[0] / rn, r[1] / rn, r[2] / rn)
        rad = self.radius
        p_n = (c[0] + rad * radial[0], c[1] + rad * radial[1], c[2] + rad * radial[2])
        return p_n, _cross(nz, radial)  # unit tangent, counter-clockwise about the normal

    def closest(self, p: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(P_N, V_N): the closest point (m) and the unit direction of travel there (eq. 10)."""
        p_n, v_n = self.closest_floats(_vec3(p, "p"))
        return np.array(p_n), np.array(v_n)

    def point_at(self, s: float) -> Vec3:
        """The point at arc fraction ``s`` in [0, 1) from the start (angle 0 along e1)."""
        ang = 2.0 * math.pi * s
        e1 = self._e1
        e2 = _cross(self.normal, e1)
        c, r = self.center, self.radius
        ca, sa = math.cos(ang), math.sin(ang)
        return (
            c[0] + r * (ca * e1[0] + sa * e2[0]),
            c[1] + r * (ca * e1[1] + sa * e2[1]),
            c[2] + r * (ca * e1[2] + sa * e2[2]),
        )


class PolylineTrajectory:
    """A path through ``points`` (shape (n, 3), m, n >= 2), travelled from first to last.

    The closest point is tracked from the last match: the search starts at the previous segment
    and walks to neighbouring segments while they are closer (a handful per tick), instead of a
    full scan. The first query, and any where the walk finds a point farther than the last one
    plus the distance the hand moved, fall back to one vectorised full scan.
    """

    def __init__(self, points: ArrayLike, *, closed: bool = False) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
            raise ControllerParameterError(f"points must have shape (n >= 2, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ControllerParameterError("points must be finite")
        if closed and not np.allclose(pts[0], pts[-1]):
            pts = np.vstack([pts, pts[:1]])
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        keep = seg_len > 1e-12
        if not np.any(keep):
            raise ControllerParameterError("the polyline has zero length")
        starts = pts[:-1][keep]
        self.closed = closed
        self._a = starts
        self._ab = seg[keep]
        self._len2 = seg_len[keep] ** 2
        self._pts: list[Vec3] = [(float(a[0]), float(a[1]), float(a[2])) for a in starts]
        self._dirs: list[Vec3] = [
            _unit((float(v[0]), float(v[1]), float(v[2])), "segment") for v in self._ab
        ]
        self._abf: list[Vec3] = [(float(v[0]), float(v[1]), float(v[2])) for v in self._ab]
        self._len2f = [float(x) for x in self._len2]
        self._cum = np.concatenate([[0.0], np.cumsum(np.sqrt(self._len2))])
        self._last: int | None = None
        self._last_p: Vec3 | None = None
        self._last_d = math.inf

    @property
    def n_segments(self) -> int:
        return len(self._pts)

    @property
    def length(self) -> float:
        """m. Total path length."""
        return float(self._cum[-1])

    def reset_tracking(self) -> None:
        self._last = None

    def _project(self, i: int, p: Vec3) -> tuple[float, Vec3]:
        a = self._pts[i]
        ab = self._abf[i]
        ap = (p[0] - a[0], p[1] - a[1], p[2] - a[2])
        u = _dot(ap, ab) / self._len2f[i]
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        q = (a[0] + u * ab[0], a[1] + u * ab[1], a[2] + u * ab[2])
        dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
        return dx * dx + dy * dy + dz * dz, q

    def _full_scan(self, p: Vec3) -> int:
        ap = np.asarray(p) - self._a
        u = np.clip(np.einsum("ij,ij->i", ap, self._ab) / self._len2, 0.0, 1.0)
        diff = ap - u[:, None] * self._ab
        return int(np.argmin(np.einsum("ij,ij->i", diff, diff)))

    def _neighbour(self, i: int, step: int) -> int | None:
        j = i + step
        n = self.n_segments
        if 0 <= j < n:
            return j
        return j % n if self.closed else None

    def closest_floats(self, p: Vec3) -> tuple[Vec3, Vec3]:
        i = self._last
        if i is None:
            i = self._full_scan(p)
        best, q = self._project(i, p)
        for step in (1, -1):
            while True:
                j = self._neighbour(i, step)
                if j is None:
                    break
                dj, qj = self._project(j, p)
                if dj >= best:
                    break
                i, best, q = j, dj, qj
        if self._last is not None and self._last_p is not None:
            moved = norm3((p[0] - self._last_p[0], p[1] - self._last_p[1], p[2] - self._last_p[2]))
            if math.sqrt(best) > self._last_d + moved + 1e-9:
                # lost track (the walk stopped in a local minimum): re-acquire once
                i = self._full_scan(p)
                best, q = self._project(i, p)
        self._last = i
        self._last_p = p
        self._last_d = math.sqrt(best)
        return q, self._dirs[i]

    def closest(self, p: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(P_N, V_N): the closest point (m) and the unit direction of travel there (eq. 10)."""
        q, v = self.closest_floats(_vec3(p, "p"))
        return np.array(q), np.array(v)

    def point_at(self, s: float) -> Vec3:
        """The point at path fraction ``s`` in [0, 1]."""
        target = min(max(s, 0.0), 1.0) * self.length
        i = min(bisect.bisect_right(self._cum.tolist(), target) - 1, self.n_segments - 1)
        u = (target - self._cum[i]) / math.sqrt(self._len2f[i])
        a, ab = self._pts[i], self._abf[i]
        return (a[0] + u * ab[0], a[1] + u * ab[1], a[2] + u * ab[2])


@dataclass(frozen=True, slots=True)
class MotionTrendParams:
    """Parameters of the motion-trend force field (seed 2, Table 3; SI units).

    Attributes
    ----------
    k_an_min, k_an_max : float
        N/m. Limits of the normal stiffness K_ani (eq. 26): 50, 400.
    r_s, r_m : float
        m. Free-region and linear-region radii (eq. 12): 0.015, 0.040.
    a : float
        1/m. Stiffness growth beyond r_m (eq. 12): 50.
    k_d : float
        N s/m. Normal damping K_D (eq. 13): 15 (the paper's "N rad^-1" is a typo).
    f_at_max : float
        N. Maximum tangential assistance F_atmax (eq. 14): 5.
    f_ha_max : float
        N. Normal interaction force of full trend (eqs. 23, 27); not given in the paper: 10.
    f_htd_max : float
        N per control period. Tangential force-rate limit F_htd_max (eqs. 29-30): 0.2, i.e. 25 N/s
        at 8 ms.
    period : float
        s. Nominal control period Delta T (8 ms); converts f_htd_max into N/s.
    w_min, w_max : float
        Weights K_w_min, K_w_max of the moving-weighted-mean filter: 0.4, 1.0.
    window_m, window_n : int
        Frames of the performance (m = 375, 3 s) and trend (n = 50, 0.4 s) windows.
    rate_filter_s : float
        s. Time constant of the first-order low-pass on the finite differences d-dot and F_htd.
    """

    k_an_min: float = 50.0
    k_an_max: float = 400.0
    r_s: float = 0.015
    r_m: float = 0.040
    a: float = 50.0
    k_d: float = 15.0
    f_at_max: float = 5.0
    f_ha_max: float = 10.0
    f_htd_max: float = 0.2
    period: float = 0.008
    w_min: float = 0.4
    w_max: float = 1.0
    window_m: int = 375
    window_n: int = 50
    rate_filter_s: float = 0.016

    def __post_init__(self) -> None:
        positive = ("k_an_max", "r_m", "f_at_max", "f_ha_max", "f_htd_max", "period", "w_max")
        nonneg = ("k_an_min", "r_s", "a", "k_d", "w_min", "rate_filter_s")
        for name in positive:
            v = getattr(self, name)
            require_positive(name, v)
        for name in nonneg:
            v = getattr(self, name)
            require_nonnegative(name, v)
        if self.k_an_min > self.k_an_max:
            raise ControllerParameterError("k_an_min must not exceed k_an_max")
        if self.r_s >= self.r_m:
            raise ControllerParameterError("r_s must be below r_m")
        if self.w_min > self.w_max:
            raise ControllerParameterError("w_min must not exceed w_max")
        for name in ("window_m", "window_n"):
            v = getattr(self, name)
            require_count(name, v)

    @property
    def f_htd_max_rate(self) -> float:
        """N/s. F_htd_max as a rate: ``f_htd_max / period``."""
        return self.f_htd_max / self.period


@dataclass(frozen=True, slots=True)
class MotionTrendDiagnostics:
    """Internals of one step, for logging and tests (units in brackets).

    d [m], K_ani [N/m], K_ati [-], E_w [-], I_nmt [-], I_ncm [-], beta [-], I_tcm [-], g [-],
    d_dot [m/s], F_ha [N], F_ht [N], F_htd [N/s], P_N [m], V_N [-]. Also readable as ``diag["d"]``.
    """

    d: float
    K_ani: float
    K_ati: float
    E_w: float
    I_nmt: float
    I_ncm: float
    beta: float
    I_tcm: float
    g: float
    d_dot: float
    F_ha: float
    F_ht: float
    F_htd: float
    P_N: Vec3
    V_N: Vec3

    def __getitem__(self, key: str) -> Any:
        return getattr(self, key)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class MotionTrendController:
    """Adaptive normal and tangential assistance fields (seed 2, eqs. 10-33).

    Parameters
    ----------
    trajectory : Trajectory
        The target path (e.g. :class:`CircleTrajectory`).
    params : MotionTrendParams
        Table 3 defaults.

    :meth:`step` takes the hand position P_act (m), the human force F_h (N, from the handle's
    force sensor) and the period dt (s), and returns ``(F_an, F_at, diag)``: the normal and
    tangential assistance forces (N, 3-vectors) and a :class:`MotionTrendDiagnostics`.

    Two readings beyond controllers.md, both physical: the normal field acts only outside the
    free region R_s (the paper: that region "is not subject to normal assistance force"), and the
    damping term may ease the pull but never turn the normal *assistance* into a push away from
    the path (the total along n is floored at 0).
    """

    def __init__(self, trajectory: Trajectory, params: MotionTrendParams | None = None) -> None:
        self.trajectory = trajectory
        self.params = params if params is not None else MotionTrendParams()
        p = self.params
        self._e_w = WeightedMovingMean(p.window_m, p.w_min, p.w_max)
        self._i_nmt = WeightedMovingMean(p.window_m, p.w_min, p.w_max)
        self._beta = WeightedMovingMean(p.window_n, p.w_min, p.w_max)
        self._i_tcm = WeightedMovingMean(p.window_m, p.w_min, p.w_max)
        self._g = WeightedMovingMean(p.window_n, p.w_min, p.w_max)
        self.reset()

    def reset(self) -> None:
        for f in (self._e_w, self._i_nmt, self._beta, self._i_tcm, self._g):
            f.reset()
        self._n: Vec3 = (0.0, 0.0, 0.0)  # last defined direction hand -> path
        self._d_prev: float | None = None
        self._d_dot = 0.0
        self._f_ht_prev: float | None = None
        self._f_htd = 0.0

    def step(
        self, p_act: ArrayLike, f_h: ArrayLike, dt: float
    ) -> tuple[Vec3, Vec3, MotionTrendDiagnostics]:
        """One control period; see the class docstring. The normal and tangential forces (N, as
        3-tuples of floats: the loop's own type) and the step's internals. Raises
        ControllerInputError on bad input."""
        require_positive("dt", dt, "s", error=ControllerInputError)
        p = _vec3(p_act, "p_act")
        fh = _vec3(f_h, "f_h")
        if not all(math.isfinite(v) for v in (*p, *fh)):
            raise ControllerInputError("non-finite hand position or force")
        prm = self.params

        p_n, v_n = self.trajectory.closest_floats(p)
        diff = (p_n[0] - p[0], p_n[1] - p[1], p_n[2] - p[2])
        d = norm3(diff)  # eq. 10
        if d > 1e-9:
            self._n = (diff[0] / d, diff[1] / d, diff[2] / d)  # eq. 15
        n = self._n  # on the path the direction is undefined: keep the previous one
        alpha = dt / (prm.rate_filter_s + dt)
        if self._d_prev is not None:
            self._d_dot += alpha * ((d - self._d_prev) / dt - self._d_dot)
        self._d_prev = d

        # normal performance: eqs. 18, 20, 21, 23-28
        span = prm.r_m - prm.r_s
        e_p = min(max(d - prm.r_s, 0.0), span)  # eq. 18
        e_w = self._e_w.push(e_p) / span  # eqs. 20-21
        f_ha = -_dot(fh, n)  # component pointing away from the path (u = -n)
        frac = min(abs(f_ha) / prm.f_ha_max, 1.0)
        s = 1.0 if f_ha > 0.0 else (-1.0 if f_ha < 0.0 else 0.0)
        i_nmt = self._i_nmt.push(1.0 + s * frac)  # eqs. 23-24
        i_ncm = i_nmt * e_w  # eq. 25
        beta = self._beta.push(1.0 if s > 0.0 else 1.0 - frac)  # eqs. 27-28 (|F_ha|, see spec)
        k_ani = beta * (prm.k_an_min + 0.5 * (prm.k_an_max - prm.k_an_min) * i_ncm)  # eq. 26

        if d < prm.r_s:
            f_n = 0.0
        else:
            f_n = normal_field_magnitude(d, k_ani, prm.r_s, prm.r_m, prm.a)  # eq. 12
            f_n += prm.k_d * self._d_dot  # eq. 13, damping opposes the hand's normal motion
            f_n = max(f_n, 0.0)
        f_an = (f_n * n[0], f_n * n[1], f_n * n[2])  # eq. 11

        # tangential performance: eqs. 22, 29-33
        f_ht = _dot(fh, v_n)
        if self._f_ht_prev is not None:
            self._f_htd += alpha * ((f_ht - self._f_ht_prev) / dt - self._f_htd)
        self._f_ht_prev = f_ht
        rate_max = prm.f_htd_max_rate
        r = min(max(self._f_htd / rate_max, -1.0), 1.0)
        if f_ht < 0.0:
            i_tcm_i = 1.0
        elif f_ht < prm.f_at_max:
            i_tcm_i = min(max((1.0 - f_ht / prm.f_at_max) * (1.0 - r), 0.0), 1.0)  # eq. 29
        else:
            i_tcm_i = 0.0
        i_tcm = self._i_tcm.push(i_tcm_i)  # eq. 30
        h = 1.0 if self._f_htd < 0.0 else 1.0 - min(self._f_htd / rate_max, 1.0)  # eq. 31
        g = self._g.push(h)  # eq. 32
        k_ati = g * i_tcm  # eq. 33
        f_t = k_ati * prm.f_at_max
        f_at = (f_t * v_n[0], f_t * v_n[1], f_t * v_n[2])  # eq. 14

        diag = MotionTrendDiagnostics(
            d=d,
            K_ani=k_ani,
            K_ati=k_ati,
            E_w=e_w,
            I_nmt=i_nmt,
            I_ncm=i_ncm,
            beta=beta,
            I_tcm=i_tcm,
            g=g,
            d_dot=self._d_dot,
            F_ha=f_ha,
            F_ht=f_ht,
            F_htd=self._f_htd,
            P_N=p_n,
            V_N=v_n,
        )
        return f_an, f_at, diag
