"""The integration step: one bound for every contact a deck has, and the numerics settings.

Two bounds, each taken over both pairs of a deck (particle-particle and particle-wall, each with
its own modulus, restitution and effective mass); the step is the smaller, times
``Numerics.timestep_scale``, rounded to two significant figures.

**Elastic bound.**  ``RAYLEIGH_FRACTION`` of the Rayleigh time of the sphere, shortened by the
square root of how much stiffer than first loading the model's stiffest branch is: EEPA unloads
along k2 = (k2/k1) k1, and its adhesive branch -k_adh delta^cex reaches k_adh <= sqrt(2) k2
(``calculate_k_adh`` in src/normal_model_edinburgh.h: k_adh = f_min / delta_min^cex, at most
f_lim / (delta_p,max / 2)^1.5 with f_lim = k2 delta_p,max^1.5 / 2).  A wall contact's frequency
over a particle pair's is sqrt(Y*_pw / (sqrt(2) Y*_pp)) (k ~ Y* sqrt(R*), on m against m/2): a
wall stiffer than the particles (up to 2^(1/4) faster for a rigid one) shortens the bound by
that.  A bi-sphere's contacts are slower, not faster: every sphere carries the body's mass and
the body's tip is heavier in rotation than a lone sphere's surface (see ``body``), so the
sphere's bound holds for it.

**Damping bound.**  A dashpot force -gamma v integrated explicitly is stable while the summed
damping rate of a body, sum(gamma) / m, times dt stays below 2.  In a packed bed a body has about
``CONTACTS_PER_BODY`` contacts; a lattice's fastest damped mode has (Z / 2) gamma / m_pair, so the
bound is dt <= DAMPING_LIMIT / ((Z / 2) gamma / m_pair).  Each direction has its own mass:

* normal: the pair's relative mass along the contact normal.  A sphere's normal passes through
  its centre; a bi-sphere's passes through one sphere's centre, up to half the offset s from the
  body's centre, which adds rotation: m_n = 1 / (1/M + (s/2)^2 / I).
* tangential: a force at the surface turns the body too, m_t = 1 / (1/M + L^2 / I) with L the
  lever: 2/7 M for a sphere, less at a bi-sphere's tip (L = s/2 + r).  EEPA's tangential damping
  gamma_t equals gamma_n (normal_model_edinburgh.h) on this much smaller mass: it is the tightest
  of all bounds unless ``tangential_damping`` is off.
* damping coefficients as LIGGGHTS computes them, with m* from the masses it gives each sphere
  (a multisphere's every sphere carries the body's mass M): EEPA gamma_n = sqrt(4 m* k1 /
  (1 + (pi / ln e)^2)), with no sqrt(delta) factor, so it does not vanish at first touch;
  Hertz gamma_n = 2 sqrt(5/6) |beta| sqrt(S_n m*), S_n = 2 Y* sqrt(R* delta), and gamma_t the
  same with S_t = 8 G* sqrt(R* delta), evaluated at the overlap of a head-on impact at
  ``IMPACT_SPEED`` (Hertz damping grows with the overlap).

``DAMPING_LIMIT`` = 1 (half the explicit limit) with Z = 10 is the per-contact gamma dt / m* of
0.2 that EEPA trials on this LIGGGHTS build found stable (../shared/liggghts-notes.md), applied
with the mass each direction has.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ..errors import CalibError
from .contact import contact_of
from .mechanics import effective, rayleigh_time
from .particles import bisphere_offsets, particle_volume
from .properties import Material

RAYLEIGH_FRACTION = 0.15
DAMPING_LIMIT = 1.0  # dt * (Z / 2) * gamma / m_pair
CONTACTS_PER_BODY = 10.0  # Z: a bi-sphere in a packed bed (two spheres with about five each)
IMPACT_SPEED = 1.0  # m/s: faster than anything a healthy FT4 or dosing run does but the fill's fall
#: EEPA's adhesive branch is at most this much stiffer than the unloading branch (k_adh / k2)
ADHESIVE_STIFFENING = math.sqrt(2.0)


@dataclass(frozen=True)
class Numerics:
    """Solver settings of a run that are not material physics (both enter the run's identity)."""

    timestep_scale: float = 1.0  # the rule's step times this (0.5: the half-step reference)
    tangential_damping: bool = False  # LIGGGHTS' tangential_damping switch of the contact model

    def validate(self, where: str = "numerics") -> None:
        s = self.timestep_scale
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0.05 <= s <= 1.0:
            raise CalibError(
                f"must be a number in [0.05, 1], got {s!r}", field=f"{where}.timestep_scale"
            )
        if not isinstance(self.tangential_damping, bool):
            raise CalibError(
                f"must be true or false, got {self.tangential_damping!r}",
                field=f"{where}.tangential_damping",
            )

    def as_dict(self) -> dict:
        return asdict(self)

    def model_switches(self) -> str:
        """What the decks append to ``pair_style gran`` and to each ``fix wall/gran`` line (at the
        end of the line: ``fix wall/gran`` refuses a switch before its ``mesh`` arguments)."""
        return "" if self.tangential_damping else " tangential_damping off"

    @classmethod
    def of(cls, raw: dict | None) -> Numerics:
        """From a spec's ``numerics`` (a spec without one was made before [numerics] existed, with
        LIGGGHTS' tangential damping on; its plan, stored beside it, tells what it ran)."""
        return cls(**(raw or {}))


@dataclass(frozen=True)
class Body:
    """Mass (kg), transverse moment of inertia (kg m2) and the levers (m) of one particle."""

    mass: float
    inertia: float
    normal_lever: float  # largest distance of a contact normal from the centre of mass
    tangential_lever: float  # largest distance of a contact point from the centre of mass

    def mass_along(self, direction: str) -> float:
        lever = self.normal_lever if direction == "normal" else self.tangential_lever
        return 1.0 / (1.0 / self.mass + lever**2 / self.inertia)


def body(material: Material, radius: float, *, shape: str, aspect_ratio: float) -> Body:
    """A sphere, or a bi-sphere of two spheres ``radius`` whose centres are s = 2 r (AR - 1) apart.

    The bi-sphere's mass is the solid of the union (as ``fix particletemplate/multisphere``
    finds it), its inertia that of two whole spheres scaled to that mass (the lens they share
    lies on the axis, so this errs by a few per cent)."""
    rho = material["density"]
    sphere_mass = rho * 4.0 / 3.0 * math.pi * radius**3
    if shape == "sphere":
        return Body(sphere_mass, 0.4 * sphere_mass * radius**2, 0.0, radius)
    s = bisphere_offsets(radius, aspect_ratio)
    mass = rho * particle_volume(shape, radius, aspect_ratio)
    inertia = 2.0 * sphere_mass * (0.4 * radius**2 + 0.25 * s**2) * mass / (2.0 * sphere_mass)
    return Body(mass, inertia, 0.5 * s, 0.5 * s + radius)


@dataclass(frozen=True)
class TimestepReport:
    dt: float
    rayleigh_time: float
    elastic_bound: float
    damping_bound: float
    limited_by: str
    bounds: dict[str, float]

    def as_dict(self) -> dict[str, float | str]:
        return {
            "timestep_s": self.dt,
            "rayleigh_time_s": self.rayleigh_time,
            "elastic_bound_s": self.elastic_bound,
            "damping_bound_s": self.damping_bound,
            "limited_by": self.limited_by,
        }


def stiffest_branch(material: Material) -> float:
    """How much stiffer than first loading the model's stiffest branch is (k_max / k1)."""
    if material.model != "eepa":
        return 1.0
    k = material["plasticity_ratio"]
    if material["surface_energy"] > 0.0 or material["surface_energy_wall"] > 0.0:
        k *= ADHESIVE_STIFFENING
    return k


def _impact_overlap(c, speed: float) -> float:
    """Largest overlap (m) of a head-on Hertz impact at ``speed`` (m/s)."""
    return (15.0 * c.m_eff * speed**2 / (16.0 * c.y_eff * math.sqrt(c.r_eff))) ** 0.4


def damping_coefficients(
    material: Material, pair: str, radius: float, m_star: float
) -> dict[str, float]:
    """gamma_n and gamma_t (kg/s) of ``pair`` as LIGGGHTS computes them, for its m* (kg)."""
    c = contact_of(material, pair, radius)
    e = c.restitution
    if material.model == "eepa":
        gamma = math.sqrt(4.0 * m_star * c.k1 / (1.0 + (math.pi / math.log(e)) ** 2))
        return {"normal": gamma, "tangential": gamma}
    delta = _impact_overlap(c, IMPACT_SPEED)
    beta = abs(math.log(e)) / math.sqrt(math.log(e) ** 2 + math.pi**2)
    g_eff = effective(material)["G_eff"] if pair == "sphere-sphere" else _wall_g_eff(material)
    s_n = 2.0 * c.y_eff * math.sqrt(c.r_eff * delta)
    s_t = 8.0 * g_eff * math.sqrt(c.r_eff * delta)
    k = 2.0 * math.sqrt(5.0 / 6.0) * beta
    return {"normal": k * math.sqrt(s_n * m_star), "tangential": k * math.sqrt(s_t * m_star)}


def _wall_g_eff(material: Material) -> float:
    """G* of a particle against a wall: 1/G* = 2(2 - nu)(1 + nu)/E, summed over both (the deck
    gives the wall the particles' Poisson ratio)."""
    nu = material["poisson_ratio"]
    f = 2.0 * (2.0 - nu) * (1.0 + nu)
    return 1.0 / (f / material["youngs_modulus"] + f / material["youngs_modulus_wall"])


def stable_timestep(
    material: Material,
    sphere_radius: float,
    *,
    shape: str = "sphere",
    aspect_ratio: float = 1.25,
    numerics: Numerics | None = None,
) -> TimestepReport:
    """The integration step (s) for ``material`` and particles of spheres ``sphere_radius`` (m)."""
    numerics = numerics or Numerics()
    numerics.validate()
    material.check_resolved()
    t_r = rayleigh_time(material, sphere_radius)
    y_pp, y_pw = (
        contact_of(material, pair, sphere_radius).y_eff for pair in ("sphere-sphere", "sphere-wall")
    )
    wall = min(1.0, math.sqrt(math.sqrt(2.0) * y_pp / y_pw))
    elastic = RAYLEIGH_FRACTION * t_r / math.sqrt(stiffest_branch(material)) * wall
    b = body(material, sphere_radius, shape=shape, aspect_ratio=aspect_ratio)
    directions = ("normal", "tangential") if numerics.tangential_damping else ("normal",)
    bounds = {"elastic": elastic}
    for pair, share in (("sphere-sphere", 0.5), ("sphere-wall", 1.0)):
        # m* as LIGGGHTS forms it from the sphere masses (each carries M), and the pair's real
        # relative mass in each direction (two bodies: half of one's)
        gammas = damping_coefficients(material, pair, sphere_radius, share * b.mass)
        for direction in directions:
            m_pair = share * b.mass_along(direction)
            rate = 0.5 * CONTACTS_PER_BODY * gammas[direction] / m_pair
            bounds[f"damping {pair} {direction}"] = DAMPING_LIMIT / rate
    limited_by = min(bounds, key=bounds.get)
    damping = min(v for k, v in bounds.items() if k != "elastic")
    dt = bounds[limited_by] * numerics.timestep_scale
    # two significant figures keep decks readable and byte-stable
    dt = float(f"{dt:.2g}")
    return TimestepReport(dt, t_r, elastic, damping, limited_by, bounds)
