"""The ``.vtr`` files of ``calib cg --vtk`` read by VTK itself equal the HDF5 fields calib wrote."""

from __future__ import annotations

import os
import stat

import h5py
import numpy as np
import pytest

from calib.cli import main

vtkIOXML = pytest.importorskip("vtkmodules.vtkIOXML")
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkCommonCore import vtkCommand  # noqa: E402

BOX = np.array(
    [[0.0, 0.02], [-0.01, 0.02], [0.005, 0.015]]
)  # m; unequal sides, a negative lower bound
CELLS = (4, 5, 6)  # unequal counts: a swapped axis cannot go unnoticed
N_PARTICLES = 150
TIMESTEPS = (0, 100)
COMPONENTS = {
    "density": 1,
    "volume_fraction": 1,
    "pressure": 1,
    "momentum_density": 3,
    "velocity": 3,
    "kinetic_stress": 9,
    "contact_stress": 9,
    "stress": 9,
}


def _write_particles(path, frames):
    with open(path, "w") as fh:
        for step, pos, vel in frames:
            fh.write(
                f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{len(pos)}\nITEM: BOX BOUNDS ff "
                "ff ff\n"
            )
            fh.write("".join(f"{lo} {hi}\n" for lo, hi in BOX))
            fh.write("ITEM: ATOMS id type x y z vx vy vz radius mass\n")
            for i, (p, v) in enumerate(zip(pos, vel, strict=True), start=1):
                fh.write(f"{i} 1 " + " ".join(repr(float(c)) for c in (*p, *v)) + " 0.0005 1e-6\n")


def _write_contacts(path, frames):
    with open(path, "w") as fh:
        for step, a, b, force in frames:
            fh.write(
                f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n{len(a)}\nITEM: BOX BOUNDS ff "
                "ff ff\n"
            )
            fh.write("".join(f"{lo} {hi}\n" for lo, hi in BOX))
            fh.write("ITEM: ENTRIES x1 y1 z1 x2 y2 z2 fx fy fz\n")
            for row in np.hstack([a, b, force]):
                fh.write(" ".join(repr(float(v)) for v in row) + "\n")


class _Errors:
    """Collects VTK's error and warning events (VTK reports a bad file there, it does not raise)."""

    def __init__(self, reader):
        self.messages: list[str] = []
        for event in (vtkCommand.ErrorEvent, vtkCommand.WarningEvent):
            reader.AddObserver(event, self)

    def __call__(self, caller, event):
        self.messages.append(f"{event} from {caller.GetClassName()}")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Run ``calib cg`` once (two frames, contacts, time average) under umask 022."""
    tmp = tmp_path_factory.mktemp("cg")
    rng = np.random.default_rng(11)
    frames, contact_frames = [], []
    for step in TIMESTEPS:
        lo, hi = BOX[:, 0] + 0.002, BOX[:, 1] - 0.002
        pos = rng.uniform(lo, hi, size=(N_PARTICLES, 3))
        # a velocity that varies along every axis differently, so each field has structure in x, y,
        # z
        vel = np.column_stack([3 * pos[:, 0], -2 * pos[:, 1] + 0.01, 5 * pos[:, 2] - pos[:, 0]])
        frames.append((step, pos, vel))
        a, b = pos[:40], pos[40:80]
        force = rng.normal(
            0, 1e-3, size=(40, 3)
        )  # not along the branch: an asymmetric contact stress
        contact_frames.append((step, a, b, force))
    _write_particles(tmp / "p.dump", frames)
    _write_contacts(tmp / "c.dump", contact_frames)
    old = os.umask(0o022)
    try:
        code = main(
            [
                "cg",
                str(tmp / "p.dump"),
                "--contacts",
                str(tmp / "c.dump"),
                "-o",
                str(tmp / "f.h5"),
                "--cells",
                *map(str, CELLS),
                "--average",
                "--width-factor",
                "2",
                "--vtk",
                str(tmp / "vtk"),
            ]
        )
    finally:
        os.umask(old)
    assert code == 0
    return tmp


def _read(path):
    reader = vtkIOXML.vtkXMLRectilinearGridReader()
    errors = _Errors(reader)
    reader.SetFileName(str(path))
    reader.Update()
    assert errors.messages == [], f"VTK could not read {path.name}: {errors.messages}"
    return reader.GetOutput()


def _vtr_and_h5(exported):
    """(vtr path, {name: HDF5 array (nx, ny, nz[, 3[, 3]])}) for every file calib wrote."""
    with h5py.File(exported / "f.h5") as h5:
        steps = h5["timestep"][:].tolist()
        pairs = [
            (f"fields_{step:09d}.vtr", {n: h5["fields"][n][k] for n in h5["fields"]})
            for k, step in enumerate(steps)
        ]
        pairs.append(("fields_mean.vtr", {n: h5["fields_mean"][n][()] for n in h5["fields_mean"]}))
        grid = {a: h5[f"grid/{a}"][:] for a in "xyz"}
    return pairs, grid


def test_every_file_calib_wrote_is_there(exported):
    assert sorted(p.name for p in (exported / "vtk").iterdir()) == [
        "fields_000000000.vtr",
        "fields_000000100.vtr",
        "fields_mean.vtr",
    ]
    with h5py.File(exported / "f.h5") as h5:
        assert h5["timestep"][:].tolist() == list(TIMESTEPS)
        assert set(h5["fields"]) == set(COMPONENTS)  # every field, contact stress included
        assert set(h5["fields_mean"]) == set(COMPONENTS)


def test_hdf5_and_vtr_files_get_the_umask_mode(exported):
    for path in [exported / "f.h5", *(exported / "vtk").iterdir()]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path


def test_vtk_reads_the_grid_calib_wrote(exported):
    pairs, grid = _vtr_and_h5(exported)
    spacing = (BOX[:, 1] - BOX[:, 0]) / CELLS
    for axis, name in enumerate("xyz"):  # cell centres of the box
        np.testing.assert_allclose(
            grid[name],
            BOX[axis, 0] + (np.arange(CELLS[axis]) + 0.5) * spacing[axis],
            rtol=0,
            atol=1e-15,
        )
    for filename, _ in pairs:
        out = _read(exported / "vtk" / filename)
        assert out.GetDimensions() == CELLS
        assert out.GetExtent() == (0, CELLS[0] - 1, 0, CELLS[1] - 1, 0, CELLS[2] - 1)
        assert out.GetNumberOfPoints() == int(np.prod(CELLS))
        assert out.GetNumberOfCells() == int(np.prod(np.array(CELLS) - 1))
        np.testing.assert_array_equal(vtk_to_numpy(out.GetXCoordinates()), grid["x"])
        np.testing.assert_array_equal(vtk_to_numpy(out.GetYCoordinates()), grid["y"])
        np.testing.assert_array_equal(vtk_to_numpy(out.GetZCoordinates()), grid["z"])
        # the bounds are the first and last cell centres (points at cell centres)
        expected_bounds = [v for a in "xyz" for v in (grid[a][0], grid[a][-1])]
        np.testing.assert_allclose(out.GetBounds(), expected_bounds, rtol=0, atol=0)


def test_vtk_point_order_is_x_fastest(exported):
    pairs, grid = _vtr_and_h5(exported)
    out = _read(exported / "vtk" / pairs[0][0])
    nx, ny, nz = CELLS
    for pid in range(out.GetNumberOfPoints()):
        x, y, z = out.GetPoint(pid)
        i, j, k = (
            int(np.flatnonzero(grid[a] == c)[0]) for a, c in zip("xyz", (x, y, z), strict=True)
        )
        assert pid == i + nx * (j + ny * k)
        assert out.ComputePointId([i, j, k]) == pid


def test_every_field_equals_the_hdf5_values_at_every_point(exported):
    pairs, grid = _vtr_and_h5(exported)
    for filename, fields in pairs:
        out = _read(exported / "vtk" / filename)
        data = out.GetPointData()
        names = {data.GetArrayName(n) for n in range(data.GetNumberOfArrays())}
        assert names == set(COMPONENTS), filename
        points = np.array([out.GetPoint(pid) for pid in range(out.GetNumberOfPoints())])
        ijk = [np.searchsorted(grid[a], points[:, axis]) for axis, a in enumerate("xyz")]
        for name, n_comp in COMPONENTS.items():
            array = data.GetArray(name)
            assert array.GetNumberOfComponents() == n_comp, name
            assert array.GetNumberOfTuples() == out.GetNumberOfPoints()
            got = vtk_to_numpy(array).reshape(out.GetNumberOfPoints(), n_comp)
            # the HDF5 value at the point's own (i, j, k); a tensor's 9 components row-major (the
            # VTK file holds float64, the HDF5 file float32: equal to float32's precision)
            want = fields[name][ijk[0], ijk[1], ijk[2]].reshape(-1, n_comp)
            np.testing.assert_allclose(
                got, want, rtol=2e-7, atol=0, equal_nan=True, err_msg=f"{filename} {name}"
            )
            assert np.isfinite(got).any(), name  # not an all-NaN or empty comparison
        # the tensor components are sigma_ij at 3 i + j: check on an asymmetric tensor
        sigma = fields["contact_stress"]
        assert np.abs(sigma - np.swapaxes(sigma, -1, -2)).max() > 1e-3 * np.abs(sigma).max()
        got = vtk_to_numpy(data.GetArray("contact_stress"))
        pid = int(np.argmax(np.abs(sigma[..., 0, 1] - sigma[..., 1, 0]).transpose(2, 1, 0).ravel()))
        i, j, k = ijk[0][pid], ijk[1][pid], ijk[2][pid]
        assert got[pid, 1] == pytest.approx(sigma[i, j, k, 0, 1], rel=2e-7)
        assert got[pid, 3] == pytest.approx(sigma[i, j, k, 1, 0], rel=2e-7)
        # pressure = -tr(sigma)/3 as calib states, in the file VTK reads
        stress = vtk_to_numpy(data.GetArray("stress"))
        np.testing.assert_allclose(
            vtk_to_numpy(data.GetArray("pressure")),
            -(stress[:, 0] + stress[:, 4] + stress[:, 8]) / 3,
            rtol=1e-12,
            atol=1e-12 * np.abs(stress).max(),
        )
