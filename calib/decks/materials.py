"""Materials and contact models: the property catalogue, LIGGGHTS property lines, the timestep.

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

The timestep (:func:`stable_timestep`) is a fraction of the Rayleigh time; for EEPA it is also
bounded by the model's normal damping.  ``src/normal_model_edinburgh.h`` damps with
gamma_n = sqrt(4 m* kn / (1 + (pi / ln e)^2)), kn = (4/3) Y* sqrt(R*), a force linear in the
normal velocity that, unlike Hertz, does not vanish at first touch; explicit integration of
m* dv/dt = -gamma_n v needs gamma_n dt / m* well below 2 and was found stable on this build
below about 0.2 (../shared/liggghts-notes.md).  The unloading branch is k2/k1 times stiffer
than loading, which shortens the Rayleigh bound by sqrt(k2/k1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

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


_BOTH = ("eepa", "hertz_sjkr2")
CATALOGUE: dict[str, Property] = {
    p.name: p
    for p in [
        Property("density", "kg/m3", 100.0, 25000.0, 2500.0, "solid density of the particles"),
        Property("youngs_modulus", "Pa", 1e4, 1e12, 5e6, "Young's modulus of the particles", liggghts="youngsModulus"),
        Property("youngs_modulus_wall", "Pa", 1e4, 1e12, 5e6, "Young's modulus of the walls"),
        Property("poisson_ratio", "-", 0.0, 0.5, 0.3, "Poisson's ratio", liggghts="poissonsRatio", low_open=False),
        Property("restitution", "-", 0.05, 0.99, 0.5, "coefficient of restitution, particle-particle", liggghts="coefficientRestitution"),
        Property("restitution_wall", "-", 0.05, 0.99, 0.5, "coefficient of restitution, particle-wall"),
        Property("friction", "-", 0.0, 5.0, 0.5, "sliding friction, particle-particle", liggghts="coefficientFriction"),
        Property("friction_wall", "-", 0.0, 5.0, 0.4, "sliding friction, particle-wall"),
        Property("rolling_friction", "-", 0.0, 2.0, 0.1, "rolling friction (epsd2), particle-particle", liggghts="coefficientRollingFriction"),
        Property("rolling_friction_wall", "-", 0.0, 2.0, 0.1, "rolling friction (epsd2), particle-wall"),
        # EEPA (edinburgh)
        Property("plasticity_ratio", "-", 1.0, 1e3, 5.0, "unloading / loading stiffness k2/k1 (EEPA UnloadingStiffness)", ("eepa",), "UnloadingStiffness"),
        Property("surface_energy", "J/m2", 0.0, 100.0, 0.0, "surface energy, particle-particle (EEPA)", ("eepa",), "surfaceEnergy"),
        Property("surface_energy_wall", "J/m2", 0.0, 100.0, 0.0, "surface energy, particle-wall (EEPA)", ("eepa",)),
        Property("adhesion_stiffness_ratio", "-", 0.0, 1e3, 0.5, "adhesive stiffness / loading stiffness kc/k1 (EEPA, used with fixKc)", ("eepa",), "coefficientAdhesionStiffness"),
        Property("pull_off_force", "N", -1.0, 0.0, 0.0, "constant pull-off force f0, <= 0 (EEPA)", ("eepa",), "pullOffForce"),
        Property("adhesion_exponent", "-", 1.0, 1.5, 1.5, "adhesion branch exponent (EEPA)", ("eepa",), "adhesionExponent"),
        Property("overlap_exponent", "-", 1.0, 1.5, 1.5, "loading branch exponent (EEPA)", ("eepa",), "overlapExponent"),
        # Hertz + sjkr2
        Property("cohesion_energy_density", "J/m3", 0.0, 1e8, 0.0, "cohesion energy density, particle-particle (sjkr2)", ("hertz_sjkr2",), "cohesionEnergyDensity"),
        Property("cohesion_energy_density_wall", "J/m3", 0.0, 1e8, 0.0, "cohesion energy density, particle-wall (sjkr2)", ("hertz_sjkr2",)),
    ]
}

CONTACT_MODELS = ("eepa", "hertz_sjkr2")
SCALAR_PROPERTIES = ("adhesion_exponent", "overlap_exponent")
PER_TYPE = ("youngs_modulus", "poisson_ratio")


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
            f"{name} = {value:g} {p.unit} is outside its physical range [{p.low:g}, {p.high:g}] {p.unit}",
            field=where or name,
        )
    return float(value)


@dataclass(frozen=True)
class Material:
    """A complete, validated set of SI property values for one contact model."""

    model: str
    values: dict[str, float] = field(default_factory=dict)

    @classmethod
    def build(cls, model: str, values: dict[str, float], *, where: str = "material") -> Material:
        if model not in CONTACT_MODELS:
            raise CalibError(f"contact_model must be one of {CONTACT_MODELS}, got {model!r}", field="contact_model")
        full: dict[str, float] = {}
        for name, prop in CATALOGUE.items():
            if model in prop.models:
                full[name] = prop.default
        for name, v in values.items():
            check_value(name, v, where=f"{where}.{name}")
            if model not in CATALOGUE[name].models:
                raise CalibError(
                    f"{name} does not belong to contact model {model!r} (it is used by {', '.join(CATALOGUE[name].models)})",
                    field=f"{where}.{name}",
                )
            full[name] = float(v)
        # a wall twin that was not given follows its particle value
        for name in list(full):
            twin = f"{name}_wall"
            if twin in full and twin not in values:
                full[twin] = full[name]
        return cls(model=model, values=full)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def pair(self, name: str) -> tuple[float, float, float, float]:
        """peratomtypepair 2 matrix (11, 12, 21, 22) of a property with a wall twin."""
        pp = self.values[name]
        pw = self.values.get(f"{name}_wall", pp)
        return (pp, pw, pw, pw)

    def property_lines(self) -> list[str]:
        """``fix ... property/global`` lines for LIGGGHTS (2 atom types)."""
        v = self.values
        lines = [
            f"fix m_E all property/global youngsModulus peratomtype {v['youngs_modulus']:.9g} {v['youngs_modulus_wall']:.9g}",
            f"fix m_nu all property/global poissonsRatio peratomtype {v['poisson_ratio']:.9g} {v['poisson_ratio']:.9g}",
        ]

        def pair_line(tag: str, prop: str, name: str) -> str:
            return f"fix m_{tag} all property/global {prop} peratomtypepair 2 " + " ".join(
                f"{x:.9g}" for x in self.pair(name)
            )

        lines.append(pair_line("e", "coefficientRestitution", "restitution"))
        lines.append(pair_line("mu", "coefficientFriction", "friction"))
        lines.append(pair_line("mur", "coefficientRollingFriction", "rolling_friction"))
        if self.model == "eepa":
            k = v["plasticity_ratio"]
            lines.append(f"fix m_k2 all property/global UnloadingStiffness peratomtypepair 2 {k:.9g} {k:.9g} {k:.9g} {k:.9g}")
            kc = v["adhesion_stiffness_ratio"]
            lines.append(f"fix m_kc all property/global coefficientAdhesionStiffness peratomtypepair 2 {kc:.9g} {kc:.9g} {kc:.9g} {kc:.9g}")
            f0 = v["pull_off_force"]
            lines.append(f"fix m_f0 all property/global pullOffForce peratomtypepair 2 {f0:.9g} {f0:.9g} {f0:.9g} {f0:.9g}")
            lines.append(pair_line("gs", "surfaceEnergy", "surface_energy"))
            lines.append(f"fix m_cex all property/global adhesionExponent scalar {v['adhesion_exponent']:.9g}")
            lines.append(f"fix m_dex all property/global overlapExponent scalar {v['overlap_exponent']:.9g}")
        else:
            lines.append(pair_line("ced", "cohesionEnergyDensity", "cohesion_energy_density"))
        return lines

    def pair_style(self) -> str:
        """The ``model ...`` arguments shared by ``pair_style gran`` and ``fix wall/gran``."""
        if self.model == "eepa":
            return "model edinburgh tangential history rolling_friction epsd2"
        return "model hertz tangential history cohesion sjkr2 rolling_friction epsd2"


def effective(material: Material) -> dict[str, float]:
    """Effective pair moduli of two particles: Y* and G* (Pa)."""
    E, nu = material["youngs_modulus"], material["poisson_ratio"]
    y_eff = E / (2.0 * (1.0 - nu**2))
    g = E / (2.0 * (1.0 + nu))
    g_eff = g / (2.0 * (2.0 - nu))
    return {"Y_eff": y_eff, "G_eff": g_eff, "G": g}


def rayleigh_time(material: Material, radius: float) -> float:
    """Rayleigh wave time pi R sqrt(rho/G) / (0.1631 nu + 0.8766) (s)."""
    nu = material["poisson_ratio"]
    g = effective(material)["G"]
    return math.pi * radius * math.sqrt(material["density"] / g) / (0.1631 * nu + 0.8766)


@dataclass(frozen=True)
class TimestepReport:
    dt: float
    rayleigh_time: float
    rayleigh_bound: float
    damping_bound: float | None
    limited_by: str

    def as_dict(self) -> dict[str, float | str | None]:
        return {
            "timestep_s": self.dt,
            "rayleigh_time_s": self.rayleigh_time,
            "rayleigh_bound_s": self.rayleigh_bound,
            "damping_bound_s": self.damping_bound,
            "limited_by": self.limited_by,
        }


RAYLEIGH_FRACTION = 0.15
EEPA_DAMPING_LIMIT = 0.2  # gamma_n dt / m*
# The damping limit was found in trials with UnloadingStiffness k2/k1 of 1.5 and 5.  Above that the
# unloading branch is stiffer than any trial, and the bound shrinks like the Rayleigh bound, by
# sqrt(5 / (k2/k1)).  Measured on the tiny FT4 deck at k2/k1 = 10 (friction 0.8, wall friction 0.6):
# at the unscaled step two descents threw bodies at up to 4.8 m/s (48 tip speeds), out of the top
# of the vessel and through its wall; at the scaled step (x 0.71) the same beds ran clean, fastest
# particle 0.52 and 0.31 m/s.
EEPA_DAMPING_TRIAL_PLASTICITY = 5.0
MULTISPHERE_SAFETY = 0.7  # bi-spheres needed about 2/3 of the sphere step in the trials


def stable_timestep(material: Material, sphere_radius: float, *, multisphere: bool) -> TimestepReport:
    """The integration step (s) for this material and the smallest sphere radius (m)."""
    t_r = rayleigh_time(material, sphere_radius)
    rayleigh_bound = RAYLEIGH_FRACTION * t_r
    damping_bound = None
    limited_by = "rayleigh"
    dt = rayleigh_bound
    if material.model == "eepa":
        rayleigh_bound /= math.sqrt(material["plasticity_ratio"])
        dt = rayleigh_bound
        limited_by = "rayleigh/sqrt(plasticity_ratio)"
        mass = material["density"] * 4.0 / 3.0 * math.pi * sphere_radius**3
        m_eff = 0.5 * mass
        r_eff = 0.5 * sphere_radius
        kn = 4.0 / 3.0 * effective(material)["Y_eff"] * math.sqrt(r_eff)
        e = material["restitution"]
        gamma_n = math.sqrt(4.0 * m_eff * kn / (1.0 + (math.pi / math.log(e)) ** 2))
        damping_bound = EEPA_DAMPING_LIMIT * m_eff / gamma_n
        damping_bound *= math.sqrt(min(1.0, EEPA_DAMPING_TRIAL_PLASTICITY / material["plasticity_ratio"]))
        if damping_bound < dt:
            dt = damping_bound
            limited_by = "eepa damping"
    if multisphere:
        dt *= MULTISPHERE_SAFETY
    # two significant figures keep decks readable and byte-stable
    dt = float(f"{dt:.2g}")
    return TimestepReport(dt, t_r, rayleigh_bound, damping_bound, limited_by)
