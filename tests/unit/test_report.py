from __future__ import annotations

import struct

import numpy as np
import pandas as pd
import pytest

from calib.doe.designs import plackett_burman
from calib.doe.response import LinearResponseModel, ranking
from calib.errors import CalibError
from calib.report.effects import (
    DPI,
    PANEL_SIZE,
    label_for,
    main_effect_means,
    plot_effects_pareto,
    plot_main_effects,
    split_unit,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _study(noise: float = 0.2):
    design = plackett_burman(4)
    x = design.factors
    coef = np.array([[10.0, -4.0, 1.0, 0.0], [0.1, 0.0, -0.3, 0.02], [2.0, 1.0, 0.0, -0.5]])
    y = x @ coef.T + [300.0, 2.8, 5.0]
    y = y + np.random.default_rng(0).normal(0.0, noise, size=y.shape) * [1.0, 0.01, 0.1]
    names = ["restitution", "friction", "surface_energy", "youngs_modulus"]
    cols = ["bfe_mJ", "bulk_density_g_ml", "torque_mNm_at_50pct"]
    return design, pd.DataFrame(x, columns=names), pd.DataFrame(y, columns=cols)


@pytest.mark.parametrize(
    ("column", "label"),
    [
        ("bfe_mJ", "BFE (mJ)"),
        ("bulk_density_g_ml", "Bulk density (g/mL)"),
        ("torque_mNm_at_10pct", "Torque at 10 % (mN·m)"),
        ("force_N", "Force (N)"),
        ("blade_height_mm", "Blade height (mm)"),
        ("wall_time_s", "Wall time (s)"),
        ("blade_tip_speed_mm_s", "Blade tip speed (mm/s)"),
        ("coded_friction", "friction (coded)"),
        ("status", "Status"),
    ],
)
def test_label_for(column, label):
    assert label_for(column) == label


def test_split_unit_prefers_the_longest_suffix():
    assert split_unit("speed_mm_s") == ("speed", "mm/s")
    assert split_unit("torque_mNm") == ("torque", "mN·m")
    assert split_unit("runs") == ("runs", None)


def test_effects_pareto_png(tmp_path, png):
    design, x, y = _study()
    table = ranking(LinearResponseModel().fit(x, y, dummies=design.dummies))
    path = plot_effects_pareto(table, tmp_path / "effects.png")
    # Three responses in one row of three panels.
    assert _png_size(path) == (round(3 * PANEL_SIZE[0] * DPI), round(PANEL_SIZE[1] * DPI))
    image = png(path, (3 * PANEL_SIZE[0], PANEL_SIZE[1]), DPI)
    # every panel has its bars: the significant effects red, the others grey
    for k in range(3):
        panel = slice(round(k * PANEL_SIZE[0] * DPI), round((k + 1) * PANEL_SIZE[0] * DPI))
        assert image.share("tab:red", panel) + image.share("tab:gray", panel) > 0.01, k

    one = plot_effects_pareto(table, tmp_path / "bfe.png", responses=["bfe_mJ"])
    assert _png_size(one) == (round(PANEL_SIZE[0] * DPI), round(PANEL_SIZE[1] * DPI))
    with pytest.raises(CalibError, match="dosing"):
        plot_effects_pareto(table, tmp_path / "x.png", responses=["dosing_g"])


def test_main_effects_png(tmp_path, png):
    design, x, y = _study()
    y4 = y.assign(time_s=np.arange(12.0))
    path = plot_main_effects(x, y4, list(x.columns), tmp_path / "main_effects.png")
    # Four responses: a 2 x 3 grid.
    assert _png_size(path) == (round(3 * PANEL_SIZE[0] * DPI), round(2 * PANEL_SIZE[1] * DPI))
    image = png(path, (3 * PANEL_SIZE[0], 2 * PANEL_SIZE[1]), DPI)
    # a line per parameter (four colours)
    assert all(image.share(f"C{j}") > 1e-4 for j in range(4))
    with pytest.raises(CalibError, match="matching shapes"):
        plot_main_effects(x.to_numpy(), y, ["restitution"], tmp_path / "bad.png")


def test_main_effect_means_skip_failed_runs():
    x = np.array([[-1.0], [-1.0], [1.0], [1.0]])
    y = np.array([1.0, 3.0, 10.0, np.nan])
    low, high = main_effect_means(x, y)
    np.testing.assert_array_equal(low, [2.0])
    np.testing.assert_array_equal(high, [10.0])
