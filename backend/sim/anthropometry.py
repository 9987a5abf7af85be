"""Arm segment parameters from body mass and height.

Winter, D. A., *Biomechanics and Motor Control of Human Movement*, 4th ed., Wiley 2009, Table 4.1
(after Dempster 1955 and Drillis & Contini 1966): segment mass as a fraction of body mass, segment
length as a fraction of body height, centre of mass from the proximal joint and radius of gyration
about the centre of mass as fractions of the segment length.

| segment | mass / M | length / H | CoM (proximal) | radius of gyration (CoM) |
|---|---|---|---|---|
| upper arm | 0.028 | 0.186 | 0.436 | 0.322 |
| forearm | 0.016 | 0.146 | 0.430 | 0.303 |
| hand | 0.006 | 0.108 | 0.506 | 0.297 |
"""

from __future__ import annotations

from dataclasses import dataclass

from backend.controller.errors import require_positive

#: (mass fraction, length fraction, CoM fraction, radius-of-gyration fraction); Winter Table 4.1
WINTER_TABLE_4_1 = {
    "upper_arm": (0.028, 0.186, 0.436, 0.322),
    "forearm": (0.016, 0.146, 0.430, 0.303),
    "hand": (0.006, 0.108, 0.506, 0.297),
}


@dataclass(frozen=True, slots=True)
class Segment:
    """One rigid segment: mass (kg), length (m), CoM from the proximal joint (m), and the
    principal moments of inertia about the CoM (kg m^2): about the long axis, and transverse."""

    mass: float
    length: float
    com: float
    inertia_long: float
    inertia_transverse: float


def arm_segments(weight_kg: float, height_m: float) -> dict[str, Segment]:
    """The upper arm, forearm and hand of a person of ``weight_kg`` and ``height_m``."""
    require_positive("weight_kg", weight_kg, "kg")
    require_positive("height_m", height_m, "m")
    out = {}
    for name, (mf, lf, cf, rg) in WINTER_TABLE_4_1.items():
        m = mf * weight_kg
        length = lf * height_m
        transverse = m * (rg * length) ** 2
        # a segment is slender: the long-axis moment of a cylinder of radius ~ length / 8
        long_axis = 0.5 * m * (length / 8.0) ** 2
        out[name] = Segment(m, length, cf * length, long_axis, transverse)
    return out
