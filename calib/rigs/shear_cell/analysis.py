"""The yield locus of a shear test, evaluated as ASTM D7891 does for the FT4 shear cell.

The shear points (sigma_i, tau_i) are fitted with a straight line (Mohr-Coulomb), tau = c + sigma
tan(phi): c is the cohesion, phi the angle of internal friction.  The unconfined yield strength is
the major stress of the Mohr circle through the origin tangent to the locus,
sigma_c = 2 c (1 + sin phi) / cos phi; the major principal stress of consolidation sigma_1 is
that of the circle through the pre-shear point (sigma_pre, tau_pre) tangent to the locus; the flow
function coefficient is ffc = sigma_1 / sigma_c.  All stresses in Pa.
"""

from __future__ import annotations

import math

import numpy as np


def yield_locus(sigma, tau) -> tuple[float, float]:
    """(cohesion c in Pa, angle of internal friction phi in deg) of the least-squares line."""
    slope, intercept = np.polyfit(np.asarray(sigma, float), np.asarray(tau, float), 1)
    return float(intercept), math.degrees(math.atan(slope))


def unconfined_yield_strength(c: float, phi_deg: float) -> float:
    """sigma_c (Pa); zero for a locus through or below the origin (no cohesion to speak of)."""
    phi = math.radians(phi_deg)
    return max(0.0, 2.0 * c * (1.0 + math.sin(phi)) / math.cos(phi))


def major_principal_stress(c: float, phi_deg: float, sigma_pre: float, tau_pre: float) -> float:
    """sigma_1 of the Mohr circle through (sigma_pre, tau_pre) tangent to tau = c + sigma tan(phi).

    A circle with centre p on the sigma axis is tangent to the locus when its radius is
    r = c cos(phi) + p sin(phi); through the pre-shear point when
    (sigma_pre - p)^2 + tau_pre^2 = r^2.
    Of the two roots the smaller p is the consolidation's circle, the pre-shear point near its top
    (the other circle, several times larger, has the point low on its left flank).  A pre-shear
    point above the locus has no such circle: then the locus is taken to end at it (shifted up
    through it) and the circle is tangent there."""
    phi = math.radians(phi_deg)
    s, k = math.sin(phi), c * math.cos(phi)
    # (sigma_pre - p)^2 + tau^2 = (k + p s)^2  ->  a p^2 + b p + q = 0
    a = 1.0 - s * s
    b = -2.0 * sigma_pre - 2.0 * k * s
    q = sigma_pre**2 + tau_pre**2 - k * k
    disc = b * b - 4 * a * q
    if tau_pre > c + sigma_pre * math.tan(phi) or disc < 0 or a <= 0:
        # the pre-shear point above the locus (no circle through it is tangent to the line): the
        # locus taken to end at the pre-shear point, the circle tangent there (Jenike's end point)
        p = sigma_pre + tau_pre * math.tan(phi)
        return p + tau_pre / math.cos(phi)
    p = (-b - math.sqrt(disc)) / (2 * a)
    return p + (k + p * s)


def evaluate(points: list[tuple[float, float]], preshear: tuple[float, float]) -> dict:
    """The yield locus's numbers from the shear points and the pre-shear point (Pa)."""
    sigma, tau = zip(*points, strict=True)
    c, phi = yield_locus(sigma, tau)
    uys = unconfined_yield_strength(c, phi)
    mps = major_principal_stress(c, phi, *preshear)
    return {
        "cohesion": c,
        "phi_deg": phi,
        "uys": uys,
        "mps": mps,
        "ffc": mps / uys if uys > 0 and math.isfinite(mps) else math.inf,
    }
