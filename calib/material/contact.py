"""Closed forms of one normal contact, written after what LIGGGHTS 3.8.0 computes.

Given the imposed overlap history delta_k (m, > 0 in contact) and the relative normal velocity
vn_k (m/s, negative while the surfaces approach), return the normal force F_k (N, positive
repulsive) at each sample.  Sources, LIGGGHTS-PUBLIC 3.8.0:

``src/normal_model_edinburgh.h`` (EEPA, ``fixKc off``, the only mode calib's decks use)
    k1 = (4/3) Y* sqrt(R*) (``dex == 1``: 2 Y* R*), k2 = UnloadingStiffness k1,
    lambda = (1 - k1/k2)^(1/dex), delta_p = lambda delta, delta_p,max = max over the contact,
    F_unload = k2 (delta^dex - delta_p,max^dex),
    loading while F_unload >= k1 delta^dex: F = k1 delta^dex,
    else F = F_unload while F_unload > -k_adh delta^cex, else the adhesive branch -k_adh delta^cex.
    k_adh = f_min / delta_min^cex with f_min = 1.5 pi gamma a, a the radius of the lens of the
    two spheres at centre distance r_i + r_j - delta_p,max, and delta_min where the unloading line
    reaches -f_min; when f_min exceeds f_lim = k2 delta_p,max^dex / 2, f_min = f_lim and
    delta_min = delta_p,max / 2 (a point that is not on the unloading line: the deepest force is
    then -k_adh delta*^cex at the crossing delta* of the two branches, (2 - sqrt 2) k2
    delta_p,max^1.5 for dex = cex = 1.5, not f_lim).  A wall has r_j = 0 and d = r_i in that
    formula, so a = 0: surface energy gives no adhesion against a wall.  Re-loading from the
    adhesive branch moves delta_p,max so that the unloading line passes through the previous
    sample.  Fn = F - gamma_n vn + f0, gamma_n = sqrt(4 m* k1 / (1 + (pi / ln e)^2)) (no
    sqrt(delta) factor).  ``limitForce`` (on by default) clamps Fn at 0 when k_adh = 0 and f0 = 0.
``src/normal_model_hertz.h`` + ``src/cohesion_model_sjkr2.h``
    F = (4/3) Y* sqrt(R* delta) delta - gamma_n vn - c A,
    gamma_n = -2 sqrt(5/6) beta sqrt(2 Y* sqrt(R* delta) m*), beta = ln e / sqrt(ln^2 e + pi^2),
    c the cohesion energy density, A = 2 pi (2 r_i r_j / (r_i + r_j)) delta between spheres
    (4 pi R* delta) and 2 pi r_i delta against a wall.

Both forces act only while delta > 0: LIGGGHTS calls a model only for intersecting surfaces, and
the EEPA history (delta_p,max, the previous overlap) is reset when the contact opens.

Effective quantities (``src/global_properties.cpp``, ``src/pair_gran_base.h``,
``src/fix_wall_gran_base.h``): 1/Y* = (1 - nu_i^2)/E_i + (1 - nu_j^2)/E_j, R* = r_i r_j/(r_i + r_j)
(wall: R* = r_i), m* = m_i m_j/(m_i + m_j) (wall: m* = m_i).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import CalibError
from .mechanics import effective, lens_radius
from .properties import Material

PAIRS = ("sphere-sphere", "sphere-wall")

LOADING, UNLOADING, ADHESIVE, UNLOADED = "loading", "unloading", "adhesive", "unloaded"
SEPARATED, CONTACT = "separated", "contact"


@dataclass(frozen=True)
class Contact:
    """One contact as LIGGGHTS sees it: geometry, effective properties and the pair's parameters
    (SI)."""

    model: str  # eepa | hertz_sjkr2
    pair: str  # sphere-sphere | sphere-wall
    radius_i: float  # m
    radius_j: float  # m; 0 for a wall, as LIGGGHTS sets it
    r_eff: float  # m
    y_eff: float  # Pa
    m_eff: float  # kg
    restitution: float
    plasticity_ratio: float = 1.0  # k2/k1
    surface_energy: float = 0.0  # J/m2
    pull_off_force: float = 0.0  # N (<= 0)
    adhesion_exponent: float = 1.5
    overlap_exponent: float = 1.5
    cohesion_energy_density: float = 0.0  # J/m3
    limit_force: bool = True  # EEPA's limitForce switch (on unless the deck turns it off)

    @property
    def is_wall(self) -> bool:
        return self.pair == "sphere-wall"

    @property
    def k1(self) -> float:
        """EEPA loading stiffness (N/m^dex)."""
        if self.overlap_exponent == 1.0:
            return 2.0 * self.y_eff * self.r_eff
        return 4.0 / 3.0 * self.y_eff * math.sqrt(self.r_eff)

    @property
    def k2(self) -> float:
        return self.plasticity_ratio * self.k1

    @property
    def eepa_gamma_n(self) -> float:
        """EEPA normal damping coefficient: sqrt(4 m* k1 / (1 + (pi / ln e)^2))."""
        log_e = math.log(self.restitution)
        return math.sqrt(4.0 * self.m_eff * self.k1 / (1.0 + (math.pi / log_e) ** 2))


def contact_of(material: Material, pair: str, radius: float) -> Contact:
    """The contact between two spheres of ``radius`` (m), or one sphere and a wall, of ``material``
    as calib's decks set it up (particle type 1, wall type 2, see materials.py)."""
    if pair not in PAIRS:
        raise CalibError(f"pair must be one of {', '.join(PAIRS)}, got {pair!r}", field="pair")
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise CalibError(f"radius must be a positive length in m, got {radius!r}", field="radius")
    material.check_resolved()
    v = material.values
    E, nu = v["youngs_modulus"], v["poisson_ratio"]
    mass = v["density"] * 4.0 / 3.0 * math.pi * radius**3
    wall = pair == "sphere-wall"
    suffix = "_wall" if wall else ""
    if wall:
        # the deck gives the wall the particles' Poisson ratio (materials.property_lines)
        y_eff = 1.0 / ((1.0 - nu**2) / E + (1.0 - nu**2) / v["youngs_modulus_wall"])
        r_j, r_eff, m_eff = 0.0, radius, mass
    else:
        y_eff = effective(material)["Y_eff"]  # the pair modulus the time-step rule uses
        r_j, r_eff, m_eff = radius, 0.5 * radius, 0.5 * mass
    common = dict(
        model=material.model,
        pair=pair,
        radius_i=radius,
        radius_j=r_j,
        r_eff=r_eff,
        y_eff=y_eff,
        m_eff=m_eff,
        restitution=v[f"restitution{suffix}"],
    )
    if material.model == "eepa":
        return Contact(
            **common,
            plasticity_ratio=v["plasticity_ratio"],
            surface_energy=v[f"surface_energy{suffix}"],
            pull_off_force=v["pull_off_force"],
            adhesion_exponent=v["adhesion_exponent"],
            overlap_exponent=v["overlap_exponent"],
        )
    return Contact(**common, cohesion_energy_density=v[f"cohesion_energy_density{suffix}"])


def eepa_k_adh(c: Contact, delta_p_max: float, d: float) -> float:
    """EEPA adhesive stiffness k_adh (``calculate_k_adh``) for the plastic overlap delta_p,max."""
    k2, dex, cex = c.k2, c.overlap_exponent, c.adhesion_exponent
    dpe = delta_p_max**dex
    f_min = 1.5 * math.pi * c.surface_energy * lens_radius(d, c.radius_i, c.radius_j)
    f_lim = 0.5 * k2 * dpe
    if f_min > f_lim:
        f_min, delta_min = f_lim, 0.5 * delta_p_max
    else:
        delta_min = ((-f_min + k2 * dpe) / k2) ** (1.0 / dex)
    if f_min == 0.0:
        return 0.0
    return f_min / delta_min**cex


@dataclass(frozen=True)
class ContactForces:
    force: np.ndarray  # N, positive repulsive
    branch: np.ndarray  # str per sample


def _velocities(delta: np.ndarray, vn: np.ndarray | float | None) -> np.ndarray:
    if vn is None:
        return np.zeros_like(delta)
    return np.broadcast_to(np.asarray(vn, dtype=float), delta.shape)


def eepa_force(
    delta: np.ndarray, contact: Contact, vn: np.ndarray | float | None = None
) -> ContactForces:
    """EEPA normal force (N) along the overlap history ``delta`` (m), one value per sample.

    The history (delta_p,max and the previous overlap) is carried from sample to sample as
    LIGGGHTS carries it from step to step: the samples must include each turning point, and a
    re-loading from the adhesive branch matches LIGGGHTS only when every step is given.
    """
    c = contact
    delta = np.asarray(delta, dtype=float)
    vn = _velocities(delta, vn)
    k1, k2, dex, cex, f0 = c.k1, c.k2, c.overlap_exponent, c.adhesion_exponent, c.pull_off_force
    lam = max(1.0 - k1 / k2, 0.0) ** (1.0 / dex)  # k2 = k1: elastic, delta_p = 0
    gamma_n = c.eepa_gamma_n
    r_sum = c.radius_i + c.radius_j
    force = [0.0] * delta.size
    branch = [SEPARATED] * delta.size
    wall, r_i = c.is_wall, c.radius_i
    k_adh_of: dict[tuple[float, float], float] = {}  # k_adh is fixed while delta_p,max is
    dp_max = old = 0.0
    for k, (dn, v) in enumerate(zip(delta.tolist(), vn.tolist(), strict=True)):
        if dn <= 0.0:
            dp_max = old = 0.0
            continue
        de, dce = dn**dex, dn**cex
        dp_max = max(dp_max, lam * dn)
        d = r_i if wall else r_sum - dp_max  # fixed before the re-loading jump, as in the code
        k_adh = 0.0
        for _ in range(100):  # the code's ``goto temp_calc``
            dpe = dp_max**dex
            f_unload = k2 * (de - dpe)
            if f_unload >= k1 * de:
                f, name = k1 * de, LOADING
                break
            key = (dp_max, d)
            k_adh = k_adh_of.get(key)
            if k_adh is None:
                k_adh = k_adh_of[key] = eepa_k_adh(c, dp_max, d)
            if f_unload > -k_adh * dce:
                # at a new maximum the two branches agree but for rounding: name it loading
                f, name = f_unload, LOADING if lam * dn >= dp_max else UNLOADING
                break
            if (
                dn > old
            ):  # re-loading from the adhesive branch: the unloading line through the last sample
                dp_max = (old**dex + (k_adh / k2) * old**cex) ** (1.0 / dex)
                continue
            # below delta_p without adhesion the contact force is nil (f0 and damping remain)
            f, name = -k_adh * dce, ADHESIVE if k_adh > 0.0 else UNLOADED
            break
        old = dn
        fn = f - gamma_n * v + f0
        if c.limit_force and fn < 0.0 and k_adh == 0.0 and f0 == 0.0:
            fn = 0.0
        force[k], branch[k] = fn, name
    return ContactForces(np.array(force), np.array(branch, dtype=object))


def hertz_sjkr2_force(
    delta: np.ndarray, contact: Contact, vn: np.ndarray | float | None = None
) -> ContactForces:
    """Hertz normal force with its damping, plus the sJKR2 cohesion force (N), per sample."""
    c = contact
    delta = np.asarray(delta, dtype=float)
    vn = _velocities(delta, vn)
    on = delta > 0.0
    dn = np.where(on, delta, 0.0)
    sqrt_rd = np.sqrt(c.r_eff * dn)
    elastic = 4.0 / 3.0 * c.y_eff * sqrt_rd * dn
    log_e = math.log(c.restitution)
    beta = log_e / math.sqrt(log_e**2 + math.pi**2)
    gamma_n = -2.0 * math.sqrt(5.0 / 6.0) * beta * np.sqrt(2.0 * c.y_eff * sqrt_rd * c.m_eff)
    area = (
        2.0 * math.pi * c.radius_i
        if c.is_wall
        else 2.0 * math.pi * (2.0 * c.radius_i * c.radius_j / (c.radius_i + c.radius_j))
    ) * dn
    force = np.where(on, elastic - gamma_n * vn - c.cohesion_energy_density * area, 0.0)
    branch = np.where(on, CONTACT, SEPARATED).astype(object)
    return ContactForces(force, branch)


def normal_force(
    delta: np.ndarray, contact: Contact, vn: np.ndarray | float | None = None
) -> ContactForces:
    """The contact model's force along an overlap history (dispatch on ``contact.model``)."""
    if contact.model == "eepa":
        return eepa_force(delta, contact, vn)
    return hertz_sjkr2_force(delta, contact, vn)


def loading_force(delta: float, contact: Contact) -> float:
    """Static force (N) on first loading to ``delta`` (m), without damping: the curve a test's
    peak force is read from (EEPA: k1 delta^dex + f0; Hertz: elastic minus cohesion)."""
    if contact.model == "eepa":
        return contact.k1 * delta**contact.overlap_exponent + contact.pull_off_force
    return float(hertz_sjkr2_force(np.array([delta]), contact).force[0])


def overlap_at_force(force: float, contact: Contact) -> float:
    """The overlap (m) at which first loading reaches ``force`` (N): the root of
    ``loading_force`` above the minimum of the curve, below the sphere radius."""
    from scipy.optimize import brentq, minimize_scalar

    r = contact.radius_i
    lo = 0.0
    if contact.model == "hertz_sjkr2" and contact.cohesion_energy_density > 0:
        lo = float(
            minimize_scalar(
                lambda x: loading_force(x, contact), bounds=(0.0, r), method="bounded"
            ).x
        )
    if not force > loading_force(lo, contact) or not force < loading_force(0.5 * r, contact):
        raise CalibError(
            f"peak force {force * 1e3:g} mN is not reached on first loading between "
            f"{lo * 1e6:.3g} um and half the radius ({0.5 * r * 1e6:.3g} um)",
            field="peak_force_mN",
        )
    return float(
        brentq(lambda x: loading_force(x, contact) - force, lo, 0.5 * r, xtol=1e-15, rtol=1e-13)
    )
