"""Adhesion as stress Bond numbers: one calibrated value, the same bulk cohesion at every preset.

An experiment may give EEPA's pull-off force f0, EEPA's surface energy and sJKR2's cohesion energy
density as dimensionless numbers (``pull_off_bond``, ``surface_energy_bond``, ``cohesion_bond``);
calib turns them into SI values for the particle size of each preset (``to_si``).

**What is kept.**  Each number is an adhesive force over ``sigma_ref d^2``, the force that a
reference stress ``sigma_ref`` (``REFERENCE_STRESS``, 1 kPa) puts on a particle of diameter
d (the diameter of one sphere of the bi-sphere).  A coarser meso-particle in the same vessel
carries contact forces that grow as d^2 at the same bulk stress (a bed's stresses are rho_b g H,
whatever the particle size), so an adhesive force that grows as d^2 keeps the ratio of adhesion
to contact force, and with it the bulk cohesion (Rumpf: tensile strength ~ F_adh / d^2), the
same.  This is the scaling Thakur et al. (Powder Technol. 293, 2016) found to keep the bulk
response of EEPA invariant: f0 with the square of the scale factor, the surface energy linearly.
The classic Bond number F_adh / (m g) is not kept: at one value, a paper-preset particle
(0.4 mm) would be 2.5 times less cohesive in bulk than a tiny-preset one (1 mm).

**The reference state** of each adhesion (the force whose ratio is the number):

``pull_off_bond``
    |f0| (EEPA's constant pull-off force acts on every contact whatever its load):
    f0 = -Bo sigma_ref d^2.
``surface_energy_bond``
    EEPA's adhesive force f_min = 1.5 pi gamma a of two spheres first loaded to the reference
    force F_ref = sigma_ref d^2: loading k1 delta^dex = F_ref, plastic overlap lambda delta, a the
    radius of the lens at that overlap (``calculate_k_adh`` in src/normal_model_edinburgh.h);
    gamma = Bo F_ref / (1.5 pi a).  The number is that of the uncapped f_min: LIGGGHTS caps it at
    k2 delta_p,max^dex / 2, which ``capped_fraction`` reports.
``cohesion_bond``
    sJKR2's force c A of two spheres loaded elastically to F_ref (Hertz), A = 2 pi R delta:
    c = Bo F_ref / (2 pi R delta).  (sJKR2's energy density is already a stress; the number
    only puts it on the same footing as the two EEPA ones.)
"""

from __future__ import annotations

import math

from ..errors import CalibError
from .mechanics import effective, lens_radius

REFERENCE_STRESS = 1.0e3  # Pa
#: Bond-number property -> the SI property it sets
BOND_TARGETS = {
    "pull_off_bond": "pull_off_force",
    "surface_energy_bond": "surface_energy",
    "cohesion_bond": "cohesion_energy_density",
}


def reference_force(radius: float) -> float:
    """sigma_ref d^2 (N) for spheres of ``radius`` (m)."""
    return REFERENCE_STRESS * (2.0 * radius) ** 2


def _y_eff(values: dict[str, float]) -> float:
    """Y* of two particles (an unresolved material's values serve: only the moduli are read)."""
    return effective(values)["Y_eff"]


def _eepa_k1(values: dict[str, float], radius: float) -> float:
    """EEPA's loading stiffness of two spheres of ``radius`` (as contact.model.Contact.k1)."""
    r_eff = 0.5 * radius
    if values["overlap_exponent"] == 1.0:
        return 2.0 * _y_eff(values) * r_eff
    return 4.0 / 3.0 * _y_eff(values) * math.sqrt(r_eff)


def reference_overlap(values: dict[str, float], model: str, radius: float) -> float:
    """Overlap (m) of two spheres of ``radius`` on first loading to the reference force."""
    f_ref = reference_force(radius)
    if model == "eepa":
        return (f_ref / _eepa_k1(values, radius)) ** (1.0 / values["overlap_exponent"])
    return (f_ref / (4.0 / 3.0 * _y_eff(values) * math.sqrt(0.5 * radius))) ** (2.0 / 3.0)


def _reference_lens(values: dict[str, float], radius: float) -> tuple[float, float]:
    """EEPA at the reference state: (lens radius a, plastic overlap delta_p) in m."""

    k = values["plasticity_ratio"]
    dex = values["overlap_exponent"]
    lam = max(1.0 - 1.0 / k, 0.0) ** (1.0 / dex)
    delta_p = lam * reference_overlap(values, "eepa", radius)
    return lens_radius(2.0 * radius - delta_p, radius, radius), delta_p


def to_si(name: str, bond: float, values: dict[str, float], model: str, radius: float) -> float:
    """The SI value of ``BOND_TARGETS[name]`` that gives Bond number ``bond`` for spheres of
    ``radius`` (m); ``values`` holds the material's other SI values."""
    f_ref = reference_force(radius)
    if name == "pull_off_bond":
        return -bond * f_ref if bond else 0.0  # not -0.0: the spec is hashed
    if name == "surface_energy_bond":
        a, _ = _reference_lens(values, radius)
        if a <= 0.0:
            if bond == 0.0:
                return 0.0
            raise CalibError(
                "an elastic EEPA contact (plasticity_ratio 1) keeps no plastic overlap, so "
                "surface energy gives it no adhesion; use pull_off_bond",
                field=name,
            )
        return bond * f_ref / (1.5 * math.pi * a)
    if name == "cohesion_bond":
        delta = reference_overlap(values, model, radius)
        return bond * f_ref / (2.0 * math.pi * radius * delta)
    raise KeyError(name)


def bond_of(name: str, values: dict[str, float], model: str, radius: float) -> float:
    """The inverse of ``to_si``: the Bond number of the material's SI value."""
    unit = to_si(name, 1.0, values, model, radius)
    return values[BOND_TARGETS[name]] / unit + 0.0 if unit else 0.0  # (+ 0.0: no "-0.0" for f0 = 0)


def capped_fraction(values: dict[str, float], radius: float) -> float:
    """EEPA at the reference state: f_lim / f_min, LIGGGHTS' cap on the surface-energy force over
    the force the surface energy asks for (below 1: the cap acts; 1 and above: it does not)."""
    a, delta_p = _reference_lens(values, radius)
    f_min = 1.5 * math.pi * values["surface_energy"] * a
    if f_min == 0.0:
        return math.inf
    f_lim = (
        0.5
        * values["plasticity_ratio"]
        * _eepa_k1(values, radius)
        * delta_p ** values["overlap_exponent"]
    )
    return f_lim / f_min
