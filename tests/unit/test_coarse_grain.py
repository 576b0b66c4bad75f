"""Coarse graining: conservation laws and closed-form values (Eqs. 2-6)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from calib.errors import CalibError
from calib.fields.coarse_grain import (
    Contacts,
    Grid,
    coarse_grain_frame,
    contact_stress,
    merge_clumps,
    time_average,
)
from calib.fields.export import FieldsH5, read_vtr_array, write_vtr

BOX = [[0.0, 0.02], [0.0, 0.02], [0.0, 0.03]]


def test_mass_is_conserved_including_particles_at_the_grid_edge():
    rng = np.random.default_rng(3)
    grid = Grid.from_box(BOX, spacing=0.001)
    pos = rng.random((2000, 3)) * np.ptp(np.asarray(BOX), axis=1)
    pos[:100, 0] = 0.0  # exactly on the faces
    pos[100:200, 2] = 0.03
    mass = rng.uniform(1e-6, 3e-6, 2000)
    fields = coarse_grain_frame(grid, pos, mass, np.zeros((2000, 3)), np.full(2000, 5e-4), 1.5e-3)
    assert fields["density"].sum() * grid.cell_volume == pytest.approx(mass.sum(), rel=1e-12)
    vol = 4 / 3 * np.pi * 5e-4**3 * 2000
    assert fields["volume_fraction"].sum() * grid.cell_volume == pytest.approx(vol, rel=1e-12)


def test_particles_outside_the_box_are_ignored():
    grid = Grid.from_box(BOX, cells=(10, 10, 15))
    pos = np.array([[0.01, 0.01, 0.01], [0.05, 0.01, 0.01]])
    fields = coarse_grain_frame(grid, pos, [1e-6, 1e-6], np.zeros((2, 3)), [5e-4, 5e-4], 1e-3)
    assert fields["density"].sum() * grid.cell_volume == pytest.approx(1e-6, rel=1e-12)


def _lattice(spacing: float, box: np.ndarray) -> np.ndarray:
    axes = [np.arange(lo + spacing / 2, hi, spacing) for lo, hi in box]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def test_uniform_lattice_gives_uniform_interior_density():
    box = np.asarray(BOX)
    a = 0.5e-3
    pos = _lattice(a, box)
    m = 2.0e-7
    grid = Grid.from_box(box, spacing=1e-3)
    width = 1.0e-3
    fields = coarse_grain_frame(
        grid, pos, np.full(len(pos), m), np.zeros_like(pos), np.full(len(pos), 2e-4), width
    )
    margin = 3 * width + 1e-3
    inner = [
        (grid.centres(k) > box[k, 0] + margin) & (grid.centres(k) < box[k, 1] - margin)
        for k in range(3)
    ]
    rho = fields["density"][np.ix_(*inner)]
    np.testing.assert_allclose(rho, m / a**3, rtol=1e-3)


def test_bed_at_constant_velocity():
    rng = np.random.default_rng(4)
    grid = Grid.from_box(BOX, spacing=1e-3)
    pos = rng.random((3000, 3)) * [0.02, 0.02, 0.015]
    mass = rng.uniform(1e-6, 2e-6, 3000)
    u = np.array([0.3, -0.1, 0.05])
    fields = coarse_grain_frame(grid, pos, mass, np.tile(u, (3000, 1)), np.full(3000, 4e-4), 1.2e-3)
    massive = fields["density"] > 0
    assert massive.sum() > 0 and (~massive).sum() > 0
    np.testing.assert_allclose(
        fields["velocity"][massive], np.broadcast_to(u, (massive.sum(), 3)), rtol=1e-9
    )
    assert np.all(np.isnan(fields["velocity"][~massive]))
    np.testing.assert_allclose(
        fields["momentum_density"], fields["density"][..., None] * u, atol=1e-12
    )
    np.testing.assert_allclose(fields["kinetic_stress"], 0.0, atol=1e-9)


def test_kinetic_stress_of_two_opposite_particles():
    grid = Grid.from_box(BOX, spacing=1e-3)
    pos = np.array([[0.01, 0.01, 0.015], [0.0101, 0.01, 0.015]])
    vel = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    fields = coarse_grain_frame(grid, pos, [1e-6, 1e-6], vel, [1e-4, 1e-4], 2e-3)
    total = fields["kinetic_stress"].sum(axis=(0, 1, 2)) * grid.cell_volume
    # the CG velocity is ~0 at every point, so -sum m v v = -2e-6 in xx
    assert total[0, 0] == pytest.approx(-2e-6, rel=1e-2)
    assert fields["pressure"].sum() * grid.cell_volume == pytest.approx(2e-6 / 3, rel=1e-2)


@pytest.mark.parametrize("mode", ["line", "point"])
def test_two_particle_contact_stress_integral(mode):
    grid = Grid.from_box(BOX, spacing=0.7e-3)
    a = np.array([[0.0101, 0.0093, 0.0150]])
    b = np.array([[0.0112, 0.0101, 0.0161]])
    branch = a - b
    force = np.array([[-0.02, 0.005, -0.03]])
    contacts = Contacts(a, b, force, 0.5 * (a + b))
    sigma = contact_stress(grid, contacts, 1.5e-3, mode=mode)
    total = sigma.sum(axis=(0, 1, 2)) * grid.cell_volume
    np.testing.assert_allclose(total, -np.outer(force[0], branch[0]), rtol=1e-10, atol=1e-18)


def test_line_contact_stress_divergence_is_the_contact_force_density():
    grid = Grid.from_box([[0.008, 0.012], [0.008, 0.012], [0.013, 0.017]], spacing=0.1e-3)
    a = np.array([[0.0095, 0.01, 0.015]])
    b = np.array([[0.0105, 0.01, 0.015]])
    f = np.array([[-1e-3, 0.0, 0.0]])  # force on a from b, repulsive
    sigma = contact_stress(grid, Contacts(a, b, f), 0.15e-3, mode="line")
    h = grid.spacing
    div_x = sum(np.gradient(sigma[..., 0, j], h[j], axis=j) for j in range(3))
    left = grid.centres(0) < 0.01
    # div sigma_c = f phi(r - a) - f phi(r - b): the force on each particle, at its centre
    assert div_x[left].sum() * grid.cell_volume == pytest.approx(-1e-3, rel=2e-2)
    assert div_x[~left].sum() * grid.cell_volume == pytest.approx(1e-3, rel=2e-2)


def test_clumps_merge_mass_at_centre_of_mass():
    body = np.array([7, 7, 9])
    pos = np.array([[0.0, 0, 0], [0.003, 0, 0], [0.01, 0.01, 0.01]])
    mass = np.array([1.0, 2.0, 5.0])
    vel = np.array([[1.0, 0, 0], [4.0, 0, 0], [0, 0, 1.0]])
    c = merge_clumps(body, pos, mass, vel, np.ones(3))
    np.testing.assert_allclose(c.masses, [3.0, 5.0])
    np.testing.assert_allclose(c.positions[0], [0.002, 0, 0])
    np.testing.assert_allclose(c.velocities[0], [3.0, 0, 0])
    np.testing.assert_array_equal(c.body_of_sphere, [0, 0, 1])


def test_time_average_velocity_is_mass_weighted():
    one = {"density": np.array([1.0]), "momentum_density": np.array([[2.0, 0, 0]])}
    two = {"density": np.array([3.0]), "momentum_density": np.array([[0.0, 0, 0]])}
    mean = time_average([one, two])
    assert mean["density"][0] == 2.0
    np.testing.assert_allclose(mean["velocity"][0], [0.5, 0, 0])


def test_grid_errors_and_spacing_rounding():
    grid = Grid.from_box(BOX, spacing=0.0011)
    assert grid.shape == (18, 18, 27)
    with pytest.raises(CalibError):
        Grid.from_box(BOX)
    with pytest.raises(CalibError):
        Grid.from_box([[0, 1], [1, 0], [0, 1]], cells=(2, 2, 2))


def test_hdf5_and_vtr_round_trip(tmp_path):
    grid = Grid.from_box(BOX, cells=(3, 4, 5))
    rho = np.arange(60, dtype=float).reshape(3, 4, 5)
    with FieldsH5(tmp_path / "f.h5", grid) as h5:
        h5.append(10, {"density": rho})
        h5.append(20, {"density": 2 * rho})
    with h5py.File(tmp_path / "f.h5") as f:
        assert f["fields/density"].shape == (2, 3, 4, 5)
        assert f["fields/density"].attrs["units"] == "kg/m3"
        np.testing.assert_array_equal(f["timestep"][:], [10, 20])
        np.testing.assert_allclose(f["grid/z"][:], grid.centres(2))
    write_vtr(tmp_path / "f.vtr", grid, {"density": rho})
    flat = read_vtr_array(tmp_path / "f.vtr", "density")
    np.testing.assert_array_equal(flat, rho.transpose(2, 1, 0).ravel())
