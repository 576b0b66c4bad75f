"""The time-step rule (calib/decks/timestep.py): its closed forms, and where it stands against the
steps measured on this LIGGGHTS build."""

import math

import pytest

from calib.errors import CalibError
from calib.material.mechanics import rayleigh_time
from calib.material.particles import bisphere_offsets, particle_volume
from calib.material.properties import Material
from calib.material.timestep import (
    CONTACTS_PER_BODY,
    DAMPING_LIMIT,
    RAYLEIGH_FRACTION,
    Numerics,
    body,
    stable_timestep,
)

BASE = {
    "youngs_modulus": 5e6,
    "poisson_ratio": 0.3,
    "density": 2500.0,
    "plasticity_ratio": 1.5,
    "restitution": 0.5,
}
R = 0.8e-3
ON, OFF = Numerics(tangential_damping=True), Numerics(tangential_damping=False)


def eepa_gamma(m_star, material, radius):
    y = material["youngs_modulus"] / (2 * (1 - material["poisson_ratio"] ** 2))
    k1 = 4 / 3 * y * math.sqrt(radius / 2)
    return math.sqrt(4 * m_star * k1 / (1 + (math.pi / math.log(material["restitution"])) ** 2))


def test_eepa_normal_damping_bound_of_spheres_in_closed_form():
    m = Material.build("eepa", BASE)
    ts = stable_timestep(m, R, shape="sphere", numerics=OFF)
    mass = 2500 * 4 / 3 * math.pi * R**3
    gamma = eepa_gamma(mass / 2, m, R)
    expected = DAMPING_LIMIT / (CONTACTS_PER_BODY / 2 * gamma / (mass / 2))
    assert ts.bounds["damping sphere-sphere normal"] == pytest.approx(expected)
    assert ts.limited_by == "damping sphere-sphere normal"
    assert ts.dt == float(f"{expected:.2g}")


def test_tangential_damping_acts_on_two_sevenths_of_a_sphere():
    m = Material.build("eepa", BASE)
    on = stable_timestep(m, R, shape="sphere", numerics=ON)
    assert on.bounds["damping sphere-sphere tangential"] == pytest.approx(
        2 / 7 * on.bounds["damping sphere-sphere normal"]
    )
    assert on.limited_by == "damping sphere-sphere tangential"
    assert (
        "damping sphere-sphere tangential"
        not in stable_timestep(m, R, shape="sphere", numerics=OFF).bounds
    )


def test_bisphere_body_is_the_union_with_a_lighter_tip():
    m = Material.build("eepa", BASE)
    b = body(m, R, shape="bisphere", aspect_ratio=1.25)
    s = bisphere_offsets(R, 1.25)
    assert b.mass == pytest.approx(2500 * particle_volume("bisphere", R, 1.25))
    assert b.tangential_lever == pytest.approx(R + s / 2) and b.normal_lever == pytest.approx(s / 2)
    sphere = body(m, R, shape="sphere", aspect_ratio=1.25)
    # relative to its own mass the bi-sphere's tip is lighter than a sphere's surface (2/7)
    assert (
        b.mass_along("tangential") / b.mass
        < sphere.mass_along("tangential") / sphere.mass
        == pytest.approx(2 / 7)
    )
    assert sphere.mass_along("normal") == pytest.approx(sphere.mass)


def test_rule_lies_below_the_steps_that_went_unstable_on_this_build():
    # ../shared/liggghts-notes.md (tangential damping on, the LIGGGHTS default): R = 0.8 mm,
    # E = 5 MPa, e = 0.5: spheres stable at 3e-6 s, bi-spheres at 2e-6 s, both unstable at 4e-6 s
    m = Material.build("eepa", BASE)
    for shape, stable in (("sphere", 3e-6), ("bisphere", 2e-6)):
        on = stable_timestep(m, R, shape=shape, numerics=ON)
        assert on.dt <= stable
        assert stable_timestep(m, R, shape=shape, numerics=OFF).dt < 4e-6


def test_hertz_elastic_bound_and_its_tangential_damping():
    mat = Material.build(
        "hertz_sjkr2", {"youngs_modulus": 5e6, "poisson_ratio": 0.3, "density": 2500.0}
    )
    off = stable_timestep(mat, 1e-3, shape="bisphere", numerics=OFF)
    assert off.limited_by == "elastic"
    assert off.dt == pytest.approx(float(f"{RAYLEIGH_FRACTION * rayleigh_time(mat, 1e-3):.2g}"))
    # the quickstart's bi-spheres ran unstable at 1.3e-5 s with the damping on; the rule bounds it
    quick = Material.build(
        "hertz_sjkr2",
        {
            "youngs_modulus": 5e6,
            "poisson_ratio": 0.3,
            "density": 2300.0,
            "friction": 0.2,
            "restitution": 0.5,
        },
    )
    assert stable_timestep(quick, 1e-3, shape="bisphere", numerics=ON).dt < 1.3e-5


def test_eepa_elastic_bound_follows_the_stiffest_branch():
    plain = Material.build("eepa", {**BASE, "plasticity_ratio": 10.0, "restitution": 0.95})
    sticky = Material.build(
        "eepa", {**BASE, "plasticity_ratio": 10.0, "restitution": 0.95, "surface_energy": 0.1}
    )
    t_r = rayleigh_time(plain, R)
    assert stable_timestep(plain, R).elastic_bound == pytest.approx(
        RAYLEIGH_FRACTION * t_r / math.sqrt(10)
    )
    assert stable_timestep(sticky, R).elastic_bound == pytest.approx(
        RAYLEIGH_FRACTION * t_r / math.sqrt(10 * math.sqrt(2))
    )


def test_timestep_scale_and_bad_numerics():
    m = Material.build("eepa", BASE)
    full = stable_timestep(m, R, numerics=Numerics(timestep_scale=1.0))
    half = stable_timestep(m, R, numerics=Numerics(timestep_scale=0.5))
    assert half.dt == pytest.approx(float(f"{full.bounds[full.limited_by] * 0.5:.2g}"))
    with pytest.raises(CalibError, match=r"timestep_scale"):
        stable_timestep(m, R, numerics=Numerics(timestep_scale=2.0))
    with pytest.raises(CalibError, match=r"tangential_damping"):
        Numerics(tangential_damping="no").validate()
    assert Numerics(tangential_damping=False).model_switches() == " tangential_damping off"
    assert Numerics(tangential_damping=True).model_switches() == ""


def test_a_rigid_wall_shortens_the_elastic_bound_by_its_faster_contact():
    soft = Material.build("hertz_sjkr2", {"youngs_modulus": 5e6, "restitution": 0.9})
    rigid = Material.build(
        "hertz_sjkr2", {"youngs_modulus": 5e6, "youngs_modulus_wall": 1e12, "restitution": 0.9}
    )
    ratio = stable_timestep(rigid, 1e-3).elastic_bound / stable_timestep(soft, 1e-3).elastic_bound
    assert ratio == pytest.approx(2**-0.25, rel=1e-4)


def test_unresolved_bond_numbers_are_refused_plainly():
    with pytest.raises(CalibError, match="before the particle size is known"):
        stable_timestep(Material.build("eepa", {**BASE, "pull_off_bond": 0.1}), R)
