import math

import numpy as np
import pytest

from calib.errors import CalibError
from calib.rigs.dosing.geometry import (
    DosingGeometry,
    bin_order,
    housing_mesh,
    meshes,
    pocket_index,
    sketch,
    wheel_mesh,
)


def test_default_pocket_volume_closed_form():
    g = DosingGeometry()
    # (alpha/2)(R^2 - (R-D)^2) W with alpha = 30 deg, R = 17.5 mm, D = 6 mm, W = 12 mm
    expected = 0.5 * (math.pi / 6) * (17.5**2 - 11.5**2) * 12.0 * 1e-9
    assert g.pocket_volume == pytest.approx(expected, rel=1e-12)
    assert g.pocket_volume * 1e6 == pytest.approx(0.546637, rel=1e-5)


def test_wheel_mesh_volume_is_disc_minus_pockets():
    g = DosingGeometry(arc_segments=64)
    w = wheel_mesh(g)
    expected = math.pi * g.wheel_radius**2 * g.wheel_width - g.n_pockets * g.pocket_volume
    # inscribed polygonal arcs: relative error ~ (pi/6/64)^2/6 per arc, far below 1e-4
    assert w.volume == pytest.approx(expected, rel=1e-4)
    lo, hi = w.bounds
    assert hi[1] - lo[1] == pytest.approx(g.wheel_width)
    assert np.max(np.hypot(w.vertices[:, 0], w.vertices[:, 2])) == pytest.approx(g.wheel_radius)


def test_clearances():
    g = DosingGeometry()
    wheel, housing = wheel_mesh(g), housing_mesh(g)
    r_wheel = np.hypot(wheel.vertices[:, 0], wheel.vertices[:, 2]).max()
    shell = housing.vertices[np.abs(housing.vertices[:, 2]) < g.opening_z * 0.99]
    shell = shell[np.abs(shell[:, 1]) > 0]  # side plates have their centre on the axis
    r_shell = np.hypot(shell[:, 0], shell[:, 2])
    assert r_shell.max() - r_wheel == pytest.approx(0.5e-3, abs=1e-12)
    assert housing.bounds[1][1] - wheel.bounds[1][1] == pytest.approx(0.5e-3, abs=1e-12)
    # opening chord 2 R_h sin(15 deg) with R_h = 18 mm
    assert g.opening_chord == pytest.approx(2 * 0.018 * math.sin(math.radians(15)))
    # every pocket is closed by the housing at the start: 5 deg of land to the nearest opening
    assert g.land_clearance_deg() == pytest.approx(5.0)


def test_pocket_index_and_bins_rotate_with_the_wheel():
    g = DosingGeometry()
    r = g.wheel_radius - 0.5 * g.pocket_depth
    centres = np.radians(g.pocket_centres_deg())
    x, z = r * np.cos(centres), r * np.sin(centres)
    assert pocket_index(x, z, 0.0, g).tolist() == [0, 1, 2, 3]
    # Bin 1 is the lowest pocket at the start (235 deg), Bin 4 the highest (55 deg)
    assert bin_order(g).tolist() == [4, 3, 1, 2]
    turn = math.radians(90.0)
    x2, z2 = r * np.cos(centres + turn), r * np.sin(centres + turn)
    assert pocket_index(x2, z2, turn, g).tolist() == [0, 1, 2, 3]
    # points on the land or in the hopper are in no pocket
    assert pocket_index(np.array([0.0, 0.0]), np.array([r, 0.03]), 0.0, g).tolist() == [-1, -1]


def test_meshes_and_sketch(tmp_path, png):
    ms = meshes(DosingGeometry())
    assert set(ms) == {"wheel", "housing", "hopper", "floor", "outlet", "sink"}
    g = DosingGeometry()
    assert ms["floor"].bounds[0][2] == pytest.approx(g.floor_z)
    assert g.floor_z == pytest.approx(-(0.018 + 0.005 + 0.008))
    image = png(sketch(tmp_path / "rig.png"), (10, 6), 120)
    # the wheel (blue) in both views, front (left) and top (right); the hopper, floor and outlet
    assert image.share("tab:blue", slice(0, 600)) > 3e-4
    assert image.share("tab:blue", slice(600, None)) > 3e-4
    assert all(image.share(c) > 1e-4 for c in ("tab:brown", "tab:green", "tab:red"))


def test_bad_geometry_is_refused():
    with pytest.raises(CalibError, match="pocket_depth"):
        DosingGeometry(pocket_depth=0.02).validate()
    with pytest.raises(CalibError, match="pocket_angle_deg"):
        DosingGeometry(pocket_angle_deg=100.0).validate()


def test_the_sink_is_a_tray_under_the_floor_with_rims_up_to_the_chute():
    g = DosingGeometry()
    sink = meshes(g)["sink"]
    lo, hi = sink.bounds
    assert lo[2] == pytest.approx(g.sink_z) and hi[2] == pytest.approx(g.floor_z + g.floor_drop)
    # wider than the floor on every side, so what falls off the floor lands in it
    assert -lo[0] > 0.5 * g.floor_x and hi[0] > 0.5 * g.floor_x
    assert -lo[1] > 0.5 * g.floor_y and hi[1] > 0.5 * g.floor_y
    # a bottom and four rims: every face is horizontal (bottom) or vertical (rim)
    nz = np.abs(sink.face_normals[:, 2])
    assert np.all(np.isclose(nz, 1.0) | np.isclose(nz, 0.0))
    assert np.isclose(nz, 1.0).sum() == 2 and np.isclose(nz, 0.0).sum() == 8
