"""The material property catalogue: every property calib knows, its SI unit, range and default.

Atom type 1 is the powder, type 2 every wall (vessel, blade, hopper ...).  A property with a
``_wall`` twin (``friction`` / ``friction_wall``) sets the particle-particle and the
particle-wall pair; without one both pairs share the value.

Two contact models:

``eepa``
    Edinburgh elastic-plastic-adhesive (LIGGGHTS ``edinburgh``), tangential history, rolling
    friction ``epsd2``.  Parameters: ``plasticity_ratio`` (UnloadingStiffness k2/k1 >= 1),
    ``surface_energy`` (J/m2), ``adhesion_stiffness_ratio`` (kn2kc), ``pull_off_force`` (N),
    ``adhesion_exponent`` and ``overlap_exponent``.
``hertz_sjkr2``
    Hertz-Mindlin with the simplified JKR cohesion ``sjkr2`` (``cohesion_energy_density``,
    J/m3) and ``epsd2`` rolling friction: the robust alternative.

The integration step is ``calib.material.timestep``'s; the
``calib.material.properties.Material`` of a set of values is ``calib.material.properties``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import CalibError


@dataclass(frozen=True)
class Property:
    name: str
    unit: str  # SI unit
    low: float  # physical range (inclusive); values outside are refused
    high: float
    default: float
    description: str
    models: tuple[str, ...] = ("eepa", "hertz_sjkr2")
    liggghts: str | None = None  # property/global name; None for properties used elsewhere
    low_open: bool = False  # range excludes ``low`` itself
    sets: str | None = None  # a stress Bond number: the SI property it sets (see decks/adhesion.py)


_BOTH = ("eepa", "hertz_sjkr2")
CATALOGUE: dict[str, Property] = {
    p.name: p
    for p in [
        Property("density", "kg/m3", 100.0, 25000.0, 2500.0, "solid density of the particles"),
        Property(
            "youngs_modulus",
            "Pa",
            1e4,
            1e12,
            5e6,
            "Young's modulus of the particles",
            liggghts="youngsModulus",
        ),
        Property("youngs_modulus_wall", "Pa", 1e4, 1e12, 5e6, "Young's modulus of the walls"),
        Property(
            "poisson_ratio",
            "-",
            0.0,
            0.5,
            0.3,
            "Poisson's ratio",
            liggghts="poissonsRatio",
            low_open=False,
        ),
        Property(
            "restitution",
            "-",
            0.05,
            0.99,
            0.5,
            "coefficient of restitution, particle-particle",
            liggghts="coefficientRestitution",
        ),
        Property(
            "restitution_wall", "-", 0.05, 0.99, 0.5, "coefficient of restitution, particle-wall"
        ),
        Property(
            "friction",
            "-",
            0.0,
            5.0,
            0.5,
            "sliding friction, particle-particle",
            liggghts="coefficientFriction",
        ),
        Property("friction_wall", "-", 0.0, 5.0, 0.4, "sliding friction, particle-wall"),
        Property(
            "rolling_friction",
            "-",
            0.0,
            2.0,
            0.1,
            "rolling friction (epsd2), particle-particle",
            liggghts="coefficientRollingFriction",
        ),
        Property(
            "rolling_friction_wall", "-", 0.0, 2.0, 0.1, "rolling friction (epsd2), particle-wall"
        ),
        # EEPA (edinburgh)
        Property(
            "plasticity_ratio",
            "-",
            1.0,
            1e3,
            5.0,
            "unloading / loading stiffness k2/k1 (EEPA UnloadingStiffness)",
            ("eepa",),
            "UnloadingStiffness",
        ),
        Property(
            "surface_energy",
            "J/m2",
            0.0,
            100.0,
            0.0,
            "surface energy, particle-particle (EEPA)",
            ("eepa",),
            "surfaceEnergy",
        ),
        Property(
            "surface_energy_wall",
            "J/m2",
            0.0,
            100.0,
            0.0,
            "surface energy, particle-wall (EEPA)",
            ("eepa",),
        ),
        Property(
            "adhesion_stiffness_ratio",
            "-",
            0.0,
            1e3,
            0.5,
            "adhesive stiffness / loading stiffness kc/k1 (EEPA, used with fixKc)",
            ("eepa",),
            "coefficientAdhesionStiffness",
        ),
        Property(
            "pull_off_force",
            "N",
            -1.0,
            0.0,
            0.0,
            "constant pull-off force f0, <= 0 (EEPA)",
            ("eepa",),
            "pullOffForce",
        ),
        Property(
            "adhesion_exponent",
            "-",
            1.0,
            1.5,
            1.5,
            "adhesion branch exponent (EEPA)",
            ("eepa",),
            "adhesionExponent",
        ),
        Property(
            "overlap_exponent",
            "-",
            1.0,
            1.5,
            1.5,
            "loading branch exponent (EEPA)",
            ("eepa",),
            "overlapExponent",
        ),
        # Hertz + sjkr2
        Property(
            "cohesion_energy_density",
            "J/m3",
            0.0,
            1e8,
            0.0,
            "cohesion energy density, particle-particle (sjkr2)",
            ("hertz_sjkr2",),
            "cohesionEnergyDensity",
        ),
        Property(
            "cohesion_energy_density_wall",
            "J/m3",
            0.0,
            1e8,
            0.0,
            "cohesion energy density, particle-wall (sjkr2)",
            ("hertz_sjkr2",),
        ),
        # stress Bond numbers: adhesive force at a reference state over 1 kPa x d^2
        # (decks/adhesion.py)
        Property(
            "pull_off_bond",
            "-",
            0.0,
            1e3,
            0.0,
            "pull-off force f0 as a stress Bond number |f0| / (1 kPa d^2) (EEPA)",
            ("eepa",),
            sets="pull_off_force",
        ),
        Property(
            "surface_energy_bond",
            "-",
            0.0,
            1e3,
            0.0,
            "surface energy as a stress Bond number: EEPA's adhesive force after loading to "
            "1 kPa d^2, over 1 kPa d^2",
            ("eepa",),
            sets="surface_energy",
        ),
        Property(
            "cohesion_bond",
            "-",
            0.0,
            1e3,
            0.0,
            "sjkr2 cohesion as a stress Bond number: its force at 1 kPa d^2 of "
            "load, over 1 kPa d^2",
            ("hertz_sjkr2",),
            sets="cohesion_energy_density",
        ),
    ]
}

CONTACT_MODELS = ("eepa", "hertz_sjkr2")
SCALAR_PROPERTIES = ("adhesion_exponent", "overlap_exponent")
PER_TYPE = ("youngs_modulus", "poisson_ratio")

#: the softest Young's modulus (Pa) LIGGGHTS accepts in SI units without ``soft_particles yes``
#: (src/global_properties.cpp); meso-scale powders are often softer
LIGGGHTS_SOFT_LIMIT = 5e6
#: the stiffest it accepts without ``hard_particles yes``
LIGGGHTS_HARD_LIMIT = 1e9


def check_value(name: str, value: float, *, where: str = "") -> float:
    """Refuse a value outside the property's physical range, naming it."""
    if name not in CATALOGUE:
        known = ", ".join(sorted(CATALOGUE))
        raise CalibError(f"unknown material property {name!r}; known: {known}", field=where or name)
    p = CATALOGUE[name]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise CalibError(f"{name} must be a finite number, got {value!r}", field=where or name)
    if not (p.low <= value <= p.high):
        raise CalibError(
            f"{name} = {value:g} {p.unit} is outside its physical range "
            f"[{p.low:g}, {p.high:g}] {p.unit}",
            field=where or name,
        )
    return float(value)
