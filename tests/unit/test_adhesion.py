"""Stress Bond numbers (calib/decks/adhesion.py): what they are in SI, how they scale, and that the
contact model's own force at the reference state is the number."""

import math

import numpy as np
import pytest

from calib.errors import CalibError
from calib.material import adhesion
from calib.material.contact import contact_of, eepa_force, hertz_sjkr2_force
from calib.material.properties import Material

EEPA = {"density": 9000.0, "youngs_modulus": 5e6, "poisson_ratio": 0.3, "plasticity_ratio": 5.0}


def test_pull_off_bond_is_a_force_over_sigma_d_squared():
    m = Material.build("eepa", {**EEPA, "pull_off_bond": 0.25}, radius=1e-3)
    assert m["pull_off_force"] == pytest.approx(-0.25 * 1e3 * (2e-3) ** 2)  # -1 mN
    assert m.resolved and "pull_off_bond" not in m.values
    # and back; no f0 is 0, not -0 (calibrated.toml printed "pull_off_bond = -0.0")
    from calib.material.adhesion import bond_of

    assert bond_of("pull_off_bond", m.values, "eepa", 1e-3) == pytest.approx(0.25)
    zero = Material.build("eepa", {**EEPA, "pull_off_bond": 0.0}, radius=1e-3)
    assert str(bond_of("pull_off_bond", zero.values, "eepa", 1e-3)) == "0.0"


def test_surface_energy_bond_is_eepas_own_adhesive_force_at_the_reference_state():
    r = 1e-3
    m = Material.build("eepa", {**EEPA, "surface_energy_bond": 0.1}, radius=r)
    c = contact_of(m, "sphere-sphere", r)
    f_ref = adhesion.reference_force(r)
    delta_ref = adhesion.reference_overlap(m.values, "eepa", r)
    assert c.k1 * delta_ref**1.5 == pytest.approx(f_ref)
    # load to F_ref, unload to nothing: the deepest pull is f_min (the cap does not act here)
    history = np.concatenate(
        [np.linspace(1e-9, delta_ref, 4000), np.linspace(delta_ref, 1e-9, 8000)]
    )
    force = eepa_force(history, c).force
    assert force.max() == pytest.approx(f_ref, rel=1e-9)
    assert -force.min() == pytest.approx(0.1 * f_ref, rel=2e-3)
    assert adhesion.capped_fraction(m.values, r) > 1


def test_cohesion_bond_is_sjkr2s_force_at_the_reference_load():
    r = 1e-3
    m = Material.build("hertz_sjkr2", {"youngs_modulus": 5e6, "cohesion_bond": 0.2}, radius=r)
    c = contact_of(m, "sphere-sphere", r)
    delta = adhesion.reference_overlap(m.values, "hertz_sjkr2", r)
    elastic_only = contact_of(
        Material.build("hertz_sjkr2", {"youngs_modulus": 5e6}), "sphere-sphere", r
    )
    f_elastic = hertz_sjkr2_force(np.array([delta]), elastic_only).force[0]
    f_total = hertz_sjkr2_force(np.array([delta]), c).force[0]
    assert f_elastic == pytest.approx(adhesion.reference_force(r))
    assert f_elastic - f_total == pytest.approx(0.2 * adhesion.reference_force(r))
    assert (
        m["cohesion_energy_density_wall"] == m["cohesion_energy_density"]
    )  # the wall twin follows


@pytest.mark.parametrize(
    "name, power", [("pull_off_bond", 2), ("surface_energy_bond", 1), ("cohesion_bond", 0)]
)
def test_one_bond_number_scales_as_the_bulk_stress_asks(name, power):
    # Thakur et al. 2016: forces as d^2 keep the bulk response; f0 ~ d^2, surface energy ~ d,
    # the sJKR2 energy density (a stress) not at all
    model = "hertz_sjkr2" if name == "cohesion_bond" else "eepa"
    base = {"youngs_modulus": 5e6} if model == "hertz_sjkr2" else EEPA
    target = adhesion.BOND_TARGETS[name]
    small = Material.build(model, {**base, name: 0.1}, radius=0.4e-3)[target]
    large = Material.build(model, {**base, name: 0.1}, radius=1e-3)[target]
    assert large / small == pytest.approx(2.5**power)


def test_round_trip_and_refusals():
    m = Material.build("eepa", {**EEPA, "surface_energy": 0.8}, radius=1e-3)
    bo = adhesion.bond_of("surface_energy_bond", m.values, "eepa", 1e-3)
    back = Material.build("eepa", {**EEPA, "surface_energy_bond": bo}, radius=1e-3)
    assert back["surface_energy"] == pytest.approx(0.8)
    with pytest.raises(CalibError, match="give pull_off_force or pull_off_bond, not both"):
        Material.build("eepa", {**EEPA, "pull_off_force": -1e-4, "pull_off_bond": 0.1})
    with pytest.raises(
        CalibError, match=r"pull_off_bond = 500 is pull_off_force = -2 N .* outside"
    ):
        Material.build("eepa", {**EEPA, "pull_off_bond": 500.0}, radius=1e-3)
    unresolved = Material.build("eepa", {**EEPA, "pull_off_bond": 0.1})
    assert not unresolved.resolved
    with pytest.raises(CalibError, match="before the particle size is known"):
        unresolved.property_lines()
    with pytest.raises(CalibError, match="elastic EEPA contact"):
        Material.build(
            "eepa", {**EEPA, "plasticity_ratio": 1.0, "surface_energy_bond": 0.1}, radius=1e-3
        )
    with pytest.raises(CalibError, match="does not belong to contact model"):
        Material.build("hertz_sjkr2", {"pull_off_bond": 0.1})


def test_cap_reported_where_liggghts_caps_the_surface_energy():
    # at k2/k1 = 1.5 the plastic overlap is small and f_lim = k2 delta_p^1.5 / 2 caps early
    soft = Material.build(
        "eepa", {**EEPA, "plasticity_ratio": 1.5, "surface_energy_bond": 1.0}, radius=1e-3
    )
    assert adhesion.capped_fraction(soft.values, 1e-3) < 1
    assert math.isinf(adhesion.capped_fraction(Material.build("eepa", EEPA).values, 1e-3))
