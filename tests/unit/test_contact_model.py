"""Closed forms of one contact (calib.material.contact) against hand values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.errors import CalibError
from calib.material.contact import (
    ADHESIVE,
    LOADING,
    UNLOADING,
    contact_of,
    eepa_force,
    eepa_k_adh,
    hertz_sjkr2_force,
    overlap_at_force,
)
from calib.material.mechanics import lens_radius
from calib.material.properties import Material
from calib.rigs.contact.deck import ContactSettings, imposed_history, plan_contact

R = 1e-3  # m
Y_PAIR = 5e6 / (2 * (1 - 0.3**2))  # two spheres, E = 5 MPa, nu = 0.3


def eepa(**values) -> Material:
    return Material.build("eepa", {"youngs_modulus": 5e6, "poisson_ratio": 0.3, **values})


def test_hertz_force_at_one_overlap():
    # F = (4/3) Y* sqrt(R*) delta^1.5, R* = R/2, Y* = E / (2 (1 - nu^2)) = 2.747e6 Pa
    c = contact_of(Material.build("hertz_sjkr2", {}), "sphere-sphere", R)
    assert c.y_eff == pytest.approx(2747252.747252747, rel=1e-12)
    assert c.r_eff == pytest.approx(5e-4)
    f = hertz_sjkr2_force(np.array([1e-5]), c).force[0]
    assert f == pytest.approx(2.5901347296210533e-3, rel=1e-12)


def test_hertz_wall_combines_particle_and_wall_moduli():
    # 1/Y* = (1 - nu^2)/E + (1 - nu^2)/E_wall with the particles' nu at the wall, R* = R
    c = contact_of(Material.build("hertz_sjkr2", {"youngs_modulus_wall": 5e7}), "sphere-wall", R)
    assert c.y_eff == pytest.approx(4995004.995004995, rel=1e-12)
    assert hertz_sjkr2_force(np.array([1e-5]), c).force[0] == pytest.approx(
        6.660006660006659e-3, rel=1e-12
    )


@pytest.mark.parametrize("pair", ["sphere-sphere", "sphere-wall"])
def test_sjkr2_cohesion_is_energy_density_times_contact_area(pair):
    # A = 2 pi (2 ri rj / (ri + rj)) delta = 2 pi R delta for equal spheres; 2 pi R delta at a wall
    ced, delta = 3e4, 1e-5
    plain = contact_of(Material.build("hertz_sjkr2", {}), pair, R)
    sticky = contact_of(Material.build("hertz_sjkr2", {"cohesion_energy_density": ced}), pair, R)
    d = np.array([delta])
    diff = hertz_sjkr2_force(d, sticky).force[0] - hertz_sjkr2_force(d, plain).force[0]
    assert diff == pytest.approx(-ced * 2 * math.pi * R * delta, rel=1e-12)


def test_hertz_damping():
    # gamma_n = -2 sqrt(5/6) beta sqrt(2 Y* sqrt(R* delta) m*), beta = ln e / sqrt(ln^2 e + pi^2)
    c = contact_of(Material.build("hertz_sjkr2", {"restitution": 0.5}), "sphere-sphere", R)
    delta, vn = 1e-5, -1e-3
    beta = math.log(0.5) / math.sqrt(math.log(0.5) ** 2 + math.pi**2)
    m_eff = 0.5 * 2500 * 4 / 3 * math.pi * R**3
    gamma = (
        -2 * math.sqrt(5 / 6) * beta * math.sqrt(2 * Y_PAIR * math.sqrt(0.5 * R * delta) * m_eff)
    )
    d = np.array([delta])
    damped = hertz_sjkr2_force(d, c, vn).force[0] - hertz_sjkr2_force(d, c).force[0]
    assert damped == pytest.approx(-gamma * vn, rel=1e-12)
    assert damped > 0  # approaching: the damping pushes the spheres apart


def loop(delta_max: float, n: int = 2001) -> np.ndarray:
    up = np.linspace(0, delta_max, n)[1:]
    return np.concatenate([up, up[::-1][1:], [0.0]])


def test_eepa_loading_and_unloading_to_zero_at_plastic_overlap():
    c = contact_of(eepa(plasticity_ratio=5.0), "sphere-sphere", R)
    k1 = 4 / 3 * Y_PAIR * math.sqrt(0.5 * R)
    assert c.k1 == pytest.approx(k1, rel=1e-12)
    dmax = 2e-5
    lam = (1 - 1 / 5.0) ** (1 / 1.5)
    dp = lam * dmax
    out = eepa_force(np.array([dmax / 2, dmax, 0.5 * (dmax + dp), dp]), c)
    assert out.force[0] == pytest.approx(k1 * (dmax / 2) ** 1.5, rel=1e-12)
    assert out.force[1] == pytest.approx(k1 * dmax**1.5, rel=1e-12)
    assert out.force[2] == pytest.approx(5 * k1 * ((0.5 * (dmax + dp)) ** 1.5 - dp**1.5), rel=1e-12)
    assert abs(out.force[3]) < 1e-12 * out.force[1]
    assert list(out.branch[:3]) == [LOADING, LOADING, UNLOADING]


def test_eepa_reloading_follows_the_unloading_line_back_then_loads_on():
    c = contact_of(eepa(plasticity_ratio=3.0), "sphere-sphere", R)
    d1, d2, d3 = 1.5e-5, 1.4e-5, 2e-5
    out = eepa_force(np.array([d1, d2, d1, d3]), c)
    k1, k2 = c.k1, c.k2
    dp_max = (1 - 1 / 3.0) ** (1 / 1.5) * d1
    assert out.force[1] == pytest.approx(k2 * (d2**1.5 - dp_max**1.5), rel=1e-12)
    assert out.force[2] == pytest.approx(k1 * d1**1.5, rel=1e-9)
    assert out.force[3] == pytest.approx(k1 * d3**1.5, rel=1e-12)


def test_eepa_adhesive_minimum_is_the_jkr_pull_off_force():
    # f_min = 1.5 pi gamma a, a the lens radius at centre distance 2R - delta_p,max; the unloading
    # line meets the adhesive branch at delta_min where it reaches -f_min
    gamma = 5.0
    c = contact_of(eepa(plasticity_ratio=5.0, surface_energy=gamma), "sphere-sphere", R)
    dmax = 2e-5
    dp = (1 - 1 / 5.0) ** (1 / 1.5) * dmax
    a = math.sqrt(R**2 - (2 * R - dp) ** 2 / 4)
    assert lens_radius(2 * R - dp, R, R) == pytest.approx(a, rel=1e-12)
    f_min = 1.5 * math.pi * gamma * a
    assert f_min < 0.5 * c.k2 * dp**1.5  # not capped
    d_min = ((c.k2 * dp**1.5 - f_min) / c.k2) ** (1 / 1.5)
    out = eepa_force(np.array([dmax, d_min, 0.5 * d_min]), c)
    assert out.force[1] == pytest.approx(-f_min, rel=1e-9)
    assert out.force[2] == pytest.approx(-f_min * 0.5**1.5, rel=1e-9)
    assert out.branch[2] == ADHESIVE
    assert eepa_force(loop(dmax), c).force.min() == pytest.approx(-f_min, rel=1e-3)


def test_eepa_adhesion_capped_as_the_code_caps_it():
    # f_min > k2 dp^1.5 / 2: k_adh = (k2 dp^1.5 / 2) / (dp / 2)^1.5 = sqrt(2) k2, and the deepest
    # force, where the unloading line meets -k_adh delta^1.5, is (2 - sqrt 2) k2 dp^1.5
    c = contact_of(eepa(plasticity_ratio=5.0, surface_energy=50.0), "sphere-sphere", R)
    dmax = 2e-5
    dp = (1 - 1 / 5.0) ** (1 / 1.5) * dmax
    f_lim = 0.5 * c.k2 * dp**1.5
    assert 1.5 * math.pi * 50.0 * lens_radius(2 * R - dp, R, R) > f_lim
    assert eepa_k_adh(c, dp, 2 * R - dp) == pytest.approx(math.sqrt(2) * c.k2, rel=1e-12)
    d_star = (dp**1.5 / (1 + math.sqrt(2))) ** (1 / 1.5)
    deepest = -(2 - math.sqrt(2)) * c.k2 * dp**1.5
    assert eepa_force(np.array([dmax, d_star]), c).force[1] == pytest.approx(deepest, rel=1e-9)
    assert eepa_force(loop(dmax, 20001), c).force.min() == pytest.approx(deepest, rel=1e-4)
    assert deepest < -f_lim


def test_eepa_pull_off_force_shifts_every_contact_sample_by_f0():
    f0 = -3e-4
    history = np.concatenate([[-1e-6], loop(2e-5), [-1e-6]])
    for gamma in (0.0, 5.0):
        base = eepa_force(history, contact_of(eepa(surface_energy=gamma), "sphere-sphere", R)).force
        shifted = eepa_force(
            history, contact_of(eepa(surface_energy=gamma, pull_off_force=f0), "sphere-sphere", R)
        ).force
        on = history > 0
        np.testing.assert_allclose(shifted[on] - base[on], f0, rtol=0, atol=1e-15)
        assert np.all(shifted[~on] == 0.0) and np.all(base[~on] == 0.0)


def test_eepa_surface_energy_gives_no_adhesion_at_a_wall():
    # LIGGGHTS passes d = r_i and r_j = 0 for a wall: the lens radius a is 0, so f_min = 0
    assert lens_radius(R, R, 0.0) == 0.0
    sticky = contact_of(eepa(surface_energy=50.0), "sphere-wall", R)
    plain = contact_of(eepa(), "sphere-wall", R)
    np.testing.assert_array_equal(
        eepa_force(loop(2e-5), sticky).force, eepa_force(loop(2e-5), plain).force
    )
    assert eepa_force(loop(2e-5), sticky).force.min() == 0.0


def test_eepa_damping_has_no_overlap_factor_and_limit_force_clamps():
    m = eepa(restitution=0.5)
    c = contact_of(m, "sphere-sphere", R)
    m_eff = 0.5 * 2500 * 4 / 3 * math.pi * R**3
    gamma_n = math.sqrt(4 * m_eff * c.k1 / (1 + (math.pi / math.log(0.5)) ** 2))
    assert c.eepa_gamma_n == pytest.approx(gamma_n, rel=1e-12)
    vn = 1e-3  # separating
    d = np.array([1e-8, 2e-5])
    f = eepa_force(d, c, vn).force
    assert f[0] == 0.0  # k1 delta^1.5 - gamma_n vn < 0, clamped by limitForce
    assert f[1] == pytest.approx(c.k1 * 2e-5**1.5 - gamma_n * vn, rel=1e-12)


def test_overlap_at_force_inverts_first_loading():
    c = contact_of(
        Material.build("hertz_sjkr2", {"cohesion_energy_density": 2e4}), "sphere-sphere", R
    )
    d = overlap_at_force(3e-3, c)
    assert hertz_sjkr2_force(np.array([d]), c).force[0] == pytest.approx(3e-3, rel=1e-10)
    with pytest.raises(CalibError, match="peak_force_mN"):
        overlap_at_force(1e3, c)


def test_imposed_history_hits_every_turn_on_a_sampled_step():
    plan = plan_contact(
        eepa(surface_energy=5.0),
        radius=R,
        peak_force=5e-3,
        settings=ContactSettings(samples_approach=20, steps_per_sample=50, turns=(0.7, 0.3, 1.0)),
    )
    ends = np.cumsum(plan.segment_steps)
    assert all(n % 50 == 0 for n in plan.segment_steps)
    delta, vn = imposed_history(plan, ends)
    np.testing.assert_allclose(delta, plan.waypoints[1:], rtol=0, atol=1e-18)
    assert list(np.sign(vn)) == [-1, 1, -1, 1]  # negative while approaching
    assert contact_of(plan.material, "sphere-sphere", R).k1 * plan.delta_max**1.5 == pytest.approx(
        5e-3, rel=1e-10
    )


def test_a_failed_run_is_data_and_bad_input_names_its_field(tmp_path):
    from calib.rigs.contact.rig import run_contact

    result = run_contact(
        eepa(), out_dir=tmp_path, binary="/bin/false", radius_m=R, peak_force_N=5e-3
    )
    assert result["status"] == "failed"
    assert "exited with code 1" in result["reason"]
    assert (tmp_path / "in.liggghts").is_file() and (tmp_path / "result.json").is_file()
    with pytest.raises(CalibError, match="peak_force_mN"):
        run_contact(eepa(), out_dir=tmp_path, binary="/bin/false", radius_m=R, peak_force_N=-1.0)
    with pytest.raises(CalibError, match="pair"):
        run_contact(eepa(), pair="sphere-cube", out_dir=tmp_path, binary="/bin/false", radius_m=R)
