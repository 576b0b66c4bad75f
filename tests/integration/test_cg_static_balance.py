"""A settled column in LIGGGHTS: the coarse-grained stress balances gravity, div sigma = rho g."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

from calib.fields.command import coarse_grain_files
from calib.fields.dumps import read_dump

DECK = Path(__file__).resolve().parents[1] / "data" / "cg_column.liggghts"
G = 9.81


@pytest.mark.liggghts
def test_settled_column_static_balance(liggghts_bin, tmp_path):
    shutil.copy(DECK, tmp_path / "in.liggghts")
    argv = ["stdbuf", "-o0", "-e0", liggghts_bin, "-in", "in.liggghts", "-log", "log.liggghts"]
    if shutil.which("stdbuf") is None:
        argv = argv[3:]
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-2000:]

    particles = read_dump(tmp_path / "particles.dump")
    contacts = read_dump(tmp_path / "contacts.dump")
    assert [f.timestep for f in particles] == [20000, 20250, 20500, 20750, 21000]
    assert [f.timestep for f in contacts] == [f.timestep for f in particles]
    assert all(len(f) == 2420 for f in particles)
    np.testing.assert_allclose(particles[0]["mass"], 2500 * 4 / 3 * np.pi * 0.001**3, rtol=1e-4)
    assert len(contacts[0]) > 2420  # a settled bed: more than one contact per sphere
    ke = 0.5 * np.sum(particles[-1]["mass"] * (particles[-1].stack(["vx", "vy", "vz"]) ** 2).sum(1))
    assert ke < 1e-6 * particles[-1]["mass"].sum() * G * 0.03  # static

    out = tmp_path / "fields.h5"
    summary = coarse_grain_files(
        [tmp_path / "particles.dump"],
        [tmp_path / "contacts.dump"],
        spacing=1e-3,
        cells=None,
        width_factor=1.0,
        average=True,
        out=out,
        vtk_dir=None,
        plots_dir=None,
        progress=False,
    )
    assert summary["frames"] == 5
    np.testing.assert_allclose(summary["mass_in_grid_kg"], summary["mass_total_kg"], rtol=1e-10)
    with h5py.File(out) as f:
        x, z = f["grid/x"][:], f["grid/z"][:]
        sigma = f["fields_mean/stress"][:]
        rho = f["fields_mean/density"][:]
        pressure = f["fields_mean/pressure"][:]
    h = x[1] - x[0]
    div_z = (
        np.gradient(sigma[..., 2, 0], h, axis=0)
        + np.gradient(sigma[..., 2, 1], h, axis=1)
        + np.gradient(sigma[..., 2, 2], z[1] - z[0], axis=2)
    )
    # interior: more than cut-off + radius from the walls, the floor and the free surface (~33 mm)
    side = (x > 0.0045) & (x < 0.0195)
    height = (z > 0.0045) & (z < 0.026)
    interior = np.ix_(side, side, height)
    balance = div_z[interior].mean() / (rho[interior] * G).mean()
    assert balance == pytest.approx(1.0, abs=0.03)
    layers = div_z[interior].mean(axis=(0, 1)) / (rho[interior] * G).mean(axis=(0, 1))
    assert np.all(np.abs(layers - 1.0) < 0.2)
    # compressive: positive pressure growing with depth
    column = pressure[np.ix_(side, side, height)].mean(axis=(0, 1))
    assert np.all(column > 0) and column[0] > column[-1]
