"""Closed forms every contact shares: effective pair moduli, the Rayleigh time, the lens of two
overlapping spheres.  Each takes a mapping of SI values (a Material or its values)."""

from __future__ import annotations

import math
from collections.abc import Mapping


def effective(material: Mapping[str, float]) -> dict[str, float]:
    """Effective pair moduli of two particles: Y* and G* (Pa)."""
    E, nu = material["youngs_modulus"], material["poisson_ratio"]
    y_eff = E / (2.0 * (1.0 - nu**2))
    g = E / (2.0 * (1.0 + nu))
    g_eff = g / (2.0 * (2.0 - nu))
    return {"Y_eff": y_eff, "G_eff": g_eff, "G": g}


def rayleigh_time(material: Mapping[str, float], radius: float) -> float:
    """Rayleigh wave time pi R sqrt(rho/G) / (0.1631 nu + 0.8766) (s)."""
    nu = material["poisson_ratio"]
    g = effective(material)["G"]
    return math.pi * radius * math.sqrt(material["density"] / g) / (0.1631 * nu + 0.8766)


def lens_radius(d: float, r_i: float, r_j: float) -> float:
    """Radius (m) of the circle where spheres r_i and r_j at centre distance d intersect
    (EEPA's ``a``; 0 for a wall, where LIGGGHTS passes d = r_i and r_j = 0)."""
    dsq, risq, rjsq = (
        d * d,
        r_i * r_i,
        r_j * r_j,
    )  # the code's order of operations: 0 exactly at a wall
    s = 4.0 * dsq * risq - (dsq - rjsq + risq) ** 2
    return math.sqrt(max(s, 0.0)) / (2.0 * d)
