import math

import numpy as np
import pandas as pd
import pytest

from calib.rigs.dosing import analysis
from calib.rigs.dosing.geometry import DosingGeometry

G = DosingGeometry()


def _pocket_points(angle_rad: float, pockets: list[int], radius: float | None = None):
    r = radius if radius is not None else G.wheel_radius - 0.5 * G.pocket_depth
    c = np.radians(G.pocket_centres_deg()[pockets]) + angle_rad
    return r * np.cos(c), r * np.sin(c)


def test_bodies_count_bisphere_mass_once_and_centre_is_the_mean():
    data = {
        "mol": np.array([7, 7, 3, 3]),
        "mass": np.array([2.0, 2.0, 5.0, 5.0]),
        "x": np.array([0.0, 2.0, 1.0, 1.0]),
        "y": np.zeros(4),
        "z": np.array([0.0, 0.0, 4.0, 6.0]),
    }
    b = analysis.bodies(data)
    assert b["id"].tolist() == [3, 7]
    assert b["mass"].tolist() == [5.0, 2.0]
    assert b["x"].tolist() == [1.0, 1.0]
    assert b["z"].tolist() == [5.0, 0.0]
    empty = analysis.bodies({})
    assert len(empty["mass"]) == 0


def test_bin_mass_known_bins_after_a_turn():
    turn = math.radians(40.0)
    # pockets 0..3 are Bins 4, 3, 1, 2; put 1 g in pocket 2 (Bin 1), 2 g + 3 g in pocket 3 (Bin 2)
    x, z = _pocket_points(turn, [2, 3, 3])
    b = {
        "x": np.r_[x, 0.0],
        "y": np.zeros(4),
        "z": np.r_[z, 0.03],
        "mass": np.array([1e-3, 2e-3, 3e-3, 9e-3]),
    }
    m = analysis.bin_mass(b, turn, G)
    assert m.tolist() == pytest.approx([1e-3, 5e-3, 0.0, 0.0])
    # the same bodies judged at the start angle are outside every pocket (the wheel turned 40 deg)
    assert analysis.bin_mass(b, 0.0, G).sum() == 0.0


def test_bin_series_empty_frame_and_reduction_rates():
    x, z = _pocket_points(0.0, [2, 2, 2, 2])  # four bodies in Bin 1 at the start
    full = {"x": x, "y": np.zeros(4), "z": z, "mass": np.full(4, 1e-3)}
    x3, z3 = _pocket_points(0.5, [2, 2, 2])
    three = {
        "x": x3,
        "y": np.zeros(3),
        "z": z3,
        "mass": np.full(3, 1e-3),
    }  # one body left the domain
    series = analysis.bin_mass_series(
        [(0.0, 0.0, full), (0.5, 0.5, three), (1.0, 1.0, analysis.bodies({}))], G
    )
    assert series["bin_1_mass_g"].tolist() == pytest.approx([4.0, 3.0, 0.0])
    red = analysis.reduction_rates(series.iloc[:2])
    assert red.loc[red.bin == 1, "net_change_pct"].item() == pytest.approx(
        -25.0
    )  # signed like the paper
    assert math.isnan(red.loc[red.bin == 2, "net_change_pct"].item())  # started empty


def test_pass_reduction_uses_the_outlet_window():
    w = analysis.discharge_window_deg(G)
    # Bin 1 (centre 235 deg) meets the opening (255 deg) after 5 deg and leaves it after 65 deg
    assert w[0].tolist() == pytest.approx([5.0, 65.0])
    series = pd.DataFrame(
        {
            "time_s": [0, 1, 2],
            "angle_deg": [0.0, 35.0, 70.0],
            "bin_1_mass_g": [4.0, 4.0, 1.0],
            "bin_2_mass_g": [1.0, 1.0, 1.0],
            "bin_3_mass_g": [1.0] * 3,
            "bin_4_mass_g": [1.0] * 3,
        }
    )
    red = analysis.reduction_rates(series, G)
    row = red[red.bin == 1].iloc[0]
    assert row.mass_before_pass_g == pytest.approx(4.0)
    assert row.mass_after_pass_g == pytest.approx(4.0 - 3.0 * 30 / 35)
    assert row.reduction_rate_pct == pytest.approx(-100 * 3.0 * 30 / 35 / 4.0)
    assert math.isnan(red[red.bin == 2].iloc[0].reduction_rate_pct)  # its pass is after the run


def test_flow_rate_and_peakiness():
    t = np.linspace(0, 1, 11)
    flow = analysis.flow_rate(t, 2e-3 * t)  # 2 g/s steady
    assert flow["flow_rate_g_s"].to_numpy() == pytest.approx(np.full(10, 2.0))
    assert analysis.peakiness(flow["flow_rate_g_s"]) == pytest.approx(0.0, abs=1e-12)
    # all the mass in one interval of ten: mean 1, std 3 -> CV 3
    steps = np.r_[0.0, np.zeros(4), np.full(6, 1e-3)]
    rate = analysis.flow_rate(np.arange(11) * 0.1, steps)["flow_rate_g_s"]
    assert analysis.peakiness(rate) == pytest.approx(3.0)
    assert math.isnan(analysis.peakiness(np.zeros(5)))
    assert len(analysis.flow_rate(np.array([0.0]), np.array([0.0]))) == 0


def test_covered_area_counts_occupied_cells():
    cell = 1e-3
    x = np.array([0.1e-3, 0.2e-3, 1.5e-3, -2.5e-3, 50e-3])  # last one off the floor
    y = np.array([0.1e-3, 0.3e-3, 0.5e-3, -0.5e-3, 0.0])
    area, grid = analysis.covered_area(x, y, cell, 5e-3, 4e-3)
    assert area == pytest.approx(3 * cell**2)
    assert grid.sum() == 4 and grid.shape == (8, 10)
    assert analysis.covered_area(np.empty(0), np.empty(0), cell, 5e-3, 4e-3)[0] == 0.0


def test_compressive_force_and_layers():
    xi = np.array([[0.0, 0, -0.010], [0.0, 0, 0.010], [0.0, 0, 0.010]])
    xj = xi + np.array([[1e-3, 0, 0], [1e-3, 0, 0], [1e-3, 0, 0]])
    f = np.array([[-2.0, 0.5, 0], [-1.0, 0, 0], [3.0, 0, 0]])  # push, push, pull (tensile)
    fc = analysis.compressive_normal_force(xi, xj, f)
    assert fc.tolist() == pytest.approx([2.0, 1.0, 0.0])
    edges = np.array([-0.018, 0.0, 0.018])
    b = {
        "x": np.array([0.0, 0.0, 0.0, 0.5]),
        "z": np.array([-0.01, 0.01, 0.01, 0.0]),
        "mass": np.array([0.5, 0.25, 0.25, 9.0]),
    }  # the last body is outside the housing in x
    force, mass = analysis.layer_force_mass(0.5 * (xi + xj), fc, b, edges, 0.018)
    assert force.tolist() == pytest.approx([2.0, 1.0])
    assert mass.tolist() == pytest.approx([0.5, 0.5])
    empty = analysis.layer_force_mass(
        np.empty((0, 3)), np.empty(0), analysis.bodies({}), edges, 0.018
    )
    prof = analysis.layer_profile([(force, mass), empty], edges)
    assert prof["force_per_mass_N_kg"].tolist() == pytest.approx([4.0, 2.0])
    assert prof["mean_mass_g"].tolist() == pytest.approx([250.0, 250.0])
    assert math.isnan(analysis.layer_profile([empty], edges)["force_per_mass_N_kg"][0])


def _analysis_dir(root, name, rate, bins):
    run = root / name
    (run / "analysis").mkdir(parents=True)
    t = np.linspace(0.0, 1.0, 5)
    pd.DataFrame({"time_s": t, "flow_rate_g_s": rate}).to_csv(
        run / "analysis" / "flow_rate.csv", index=False
    )
    pd.DataFrame({"time_s": t, **{f"bin_{k + 1}_g": b for k, b in enumerate(bins)}}).to_csv(
        run / "analysis" / "bin_mass.csv", index=False
    )
    pd.DataFrame(
        {"z_low_mm": [0.0, 5.0], "z_high_mm": [5.0, 10.0], "force_per_mass_N_kg": [3.0, 1.0]}
    ).to_csv(run / "analysis" / "layer_force.csv", index=False)
    return run


def test_compare_puts_both_powders_side_by_side_under_their_labels(tmp_path, png):
    a = _analysis_dir(tmp_path, "1111", np.full(5, 2.0), [np.full(5, 1.0)])
    b = _analysis_dir(tmp_path, "2222", np.array([0.0, 5.0, 0.0, 5.0, 0.0]), [np.full(5, 0.5)])
    sa = {"dosed_mass_g": 2.0, "flow": {"cv": 0.1}}
    sb = {"dosed_mass_g": 1.5, "flow": {"cv": 1.2}, "only_b": 7}
    out = tmp_path / "out"
    out.mkdir()
    table = analysis.compare(a, b, sa, sb, out, ("free-flowing", "cohesive"))
    assert list(table.columns) == ["metric", "free-flowing", "cohesive"]
    rows = table.set_index("metric")
    assert rows.loc["flow.cv", "free-flowing"] == 0.1 and rows.loc["flow.cv", "cohesive"] == 1.2
    assert pd.isna(rows.loc["only_b", "free-flowing"]) and rows.loc["only_b", "cohesive"] == 7
    assert pd.read_csv(out / "compare.csv").columns.tolist() == [
        "metric",
        "free-flowing",
        "cohesive",
    ]
    # each plot draws both powders, the first one's curves in C0, the second's in C1
    for name, figsize in (("flow_rate", (6, 4)), ("bin_mass", (6, 4)), ("layer_force", (5, 4))):
        image = png(out / f"compare_{name}.png", figsize, 110)
        assert image.share("C0") > 3e-4 and image.share("C1") > 3e-4, name
    # without labels the run directories name the columns; equal names are told apart
    assert list(analysis.compare(a, b, sa, sb, out).columns) == ["metric", "1111", "2222"]
    assert list(analysis.compare(a, b, sa, sb, out, ("x", "x")).columns) == [
        "metric",
        "x (a)",
        "x (b)",
    ]


def test_outlet_flow_counts_the_first_interval_from_an_empty_outlet():
    """A run's summary and calib dosing analyse give one mean flow rate: both take the first
    sample as the end of the first output interval, from an empty outlet."""
    raw = pd.DataFrame({"time_s": [0.1, 0.2, 0.3, 0.4], "outlet_mass_kg": [2e-4, 2e-4, 4e-4, 4e-4]})
    flow = analysis.outlet_flow(raw, 0.1)
    assert flow["time_s"].to_numpy() == pytest.approx([0.1, 0.2, 0.3, 0.4])
    assert flow["flow_rate_g_s"].to_numpy() == pytest.approx([2.0, 0.0, 2.0, 0.0])
    assert flow["flow_rate_g_s"].mean() == pytest.approx(1.0)  # 0.4 g in 0.4 s
    assert len(analysis.outlet_flow(raw.iloc[:0], 0.1)) == 0
