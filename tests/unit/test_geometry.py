"""Generated FT4 geometry has the FT4 dimensions."""

import math

import numpy as np
import pytest
import trimesh

from calib.errors import CalibError
from calib.rigs.ft4 import geometry as g
from calib.rigs.geometry import write_stl


@pytest.mark.parametrize("bore, blade", [(0.025, 0.0235), (0.050, 0.048)])
def test_blade_matches_vessel(bore, blade, tmp_path):
    spec = g.blade_for_vessel(bore)
    assert spec.diameter == blade
    mesh = g.blade_mesh(spec)
    lo, hi = mesh.bounds
    assert hi[0] - lo[0] == pytest.approx(blade, rel=1e-12)  # tip to tip along x
    assert np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]).max() < 0.5 * bore  # clears the wall
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(spec.diameter * spec.height * spec.thickness, rel=0.05)
    assert g.twist_at_tip_deg(mesh, spec.radius) == pytest.approx(spec.twist_deg, abs=1e-9)
    # the STL written through trimesh reads back the same
    path = write_stl(mesh, tmp_path / "blade.stl")
    back = trimesh.load(path)
    assert np.allclose(back.bounds, mesh.bounds, atol=1e-9)


def test_blade_is_two_fold_symmetric():
    mesh = g.blade_mesh(g.blade_for_vessel(0.025))
    v = mesh.vertices
    turned = v * np.array([-1, -1, 1])
    # every vertex has a partner after a half-turn about z
    d = np.linalg.norm(turned[:, None, :] - v[None, :, :], axis=2).min(axis=1)
    assert d.max() < 1e-12


def test_twist_grows_linearly():
    spec = g.BladeSpec(diameter=0.0235, twist_deg=30.0)
    mesh = g.blade_mesh(spec)
    assert g.twist_at_tip_deg(mesh, spec.radius) == pytest.approx(30.0, abs=1e-9)


@pytest.mark.parametrize("bore, volume_ml", [(0.025, 10.0), (0.050, 85.0)])
def test_vessel(bore, volume_ml):
    spec = g.VesselSpec(bore=bore)
    assert spec.split_volume * 1e6 == pytest.approx(volume_ml)
    assert spec.split == pytest.approx(volume_ml * 1e-6 / (math.pi * (bore / 2) ** 2))
    mesh = g.vessel_mesh(spec)
    lo, hi = mesh.bounds
    assert hi[0] - lo[0] == pytest.approx(bore, rel=1e-12)
    assert lo[2] == 0.0 and hi[2] == pytest.approx(spec.height)
    # open top: no face lies in the plane z = height
    top = np.all(np.isclose(mesh.vertices[mesh.faces][:, :, 2], spec.height), axis=1)
    assert not top.any()
    # the floor's normals point into the vessel (+z)
    floor = np.all(mesh.vertices[mesh.faces][:, :, 2] == 0.0, axis=1)
    assert floor.sum() == spec.segments and np.allclose(mesh.face_normals[floor], [0, 0, 1])


def test_unknown_vessel_refused():
    with pytest.raises(CalibError) as exc:
        g.blade_for_vessel(0.030)
    assert exc.value.field == "vessel_bore_mm"
    assert exc.value.detail == "no FT4 blade for a 30 mm vessel; use 25 or 50 mm"
