"""Eq. 1 against closed forms, units and sign conventions."""

import math

import numpy as np
import pandas as pd
import pytest

from calib.cli import main
from calib.errors import CalibError
from calib.rigs.ft4 import analysis as ft4

R = 0.5 * 0.0235
A = math.radians(-5.0)


def test_constant_force_and_torque():
    h = np.linspace(0.005, 0.025, 11)
    F, T = 2.0, 3e-3
    expected = (F + T / (R * math.tan(math.radians(5.0)))) * 0.020
    assert ft4.bfe(h, np.full_like(h, F), np.full_like(h, T), R, A) == pytest.approx(
        expected, rel=1e-12
    )


def test_linear_force_and_torque_exact():
    h = np.linspace(0.004, 0.020, 7)[::-1]  # descending, as a blade travels
    a, b, c, d = 0.5, 40.0, 1e-4, 0.2  # F = a + b h, T = c + d h
    k = 1.0 / (R * math.tan(math.radians(5.0)))
    lo, hi = 0.004, 0.020
    expected = (
        a * (hi - lo) + b * (hi**2 - lo**2) / 2 + k * (c * (hi - lo) + d * (hi**2 - lo**2) / 2)
    )
    assert ft4.bfe(h, a + b * h, c + d * h, R, A) == pytest.approx(expected, rel=1e-12)
    # the cumulative energy along the traverse ends at the same value
    assert ft4.cumulative_energy(h, a + b * h, c + d * h, R, A)[-1] == pytest.approx(
        expected, rel=1e-12
    )


def test_helix_sign_does_not_matter_and_zero_is_refused():
    h = np.linspace(0, 0.01, 5)
    one = np.ones_like(h)
    assert ft4.bfe(h, one, one, R, math.radians(5)) == ft4.bfe(h, one, one, R, math.radians(-5))
    with pytest.raises(CalibError) as exc:
        ft4.bfe(h, one, one, R, 0.0)
    assert exc.type is CalibError  # a user mistake, not a subclass such as SetupError
    assert exc.value.field == "helix_angle_deg"
    assert exc.value.detail == "the helix angle must not be zero"
    assert str(exc.value) == "helix_angle_deg: the helix angle must not be zero"
    with pytest.raises(CalibError) as exc:
        ft4.cumulative_energy(h, one, one, R, -0.0)
    assert exc.value.field == "helix_angle_deg"
    with pytest.raises(CalibError) as exc:
        ft4.bfe(h[:1], one[:1], one[:1], R, A)
    assert exc.value.detail == "at least two samples are needed to integrate the flow energy"
    assert exc.value.field is None


def test_units_of_the_curve_table():
    # 1 N over 10 mm is 10 mJ; 1 mN m of torque adds 1e-3 / (r tan a) N over the same 10 mm
    curve = pd.DataFrame(
        {"height_mm": [20.0, 15.0, 10.0], "force_N": [1.0, 1.0, 1.0], "torque_mNm": [1.0, 1.0, 1.0]}
    )
    energy = ft4.bfe_from_curve(curve, 0.0235, A)
    expected = 0.010 * (1.0 + 1e-3 / (R * math.tan(math.radians(5))))
    assert energy == pytest.approx(expected, rel=1e-12)


def test_resisting_torque_and_force_are_positive():
    # the powder pushes the blade up (+fz) and brakes its counter-clockwise turn (tz < 0)
    raw = pd.DataFrame(
        {
            "time_s": [0, 1, 2],
            "blade_z_m": [0.02, 0.015, 0.01],
            "fx_N": 0.0,
            "fy_N": 0.0,
            "fz_N": [0.1, 0.2, 0.3],
            "tx_Nm": 0.0,
            "ty_Nm": 0.0,
            "tz_Nm": [-1e-3, -2e-3, -3e-3],
        }
    )
    curve = ft4.curve_from_raw(raw, R, A)
    assert list(curve.columns) == ["time_s", "height_mm", "torque_mNm", "force_N", "energy_mJ"]
    assert curve["torque_mNm"].tolist() == pytest.approx([1.0, 2.0, 3.0])
    assert curve["height_mm"].tolist() == pytest.approx([20.0, 15.0, 10.0])
    assert np.all(np.diff(curve["energy_mJ"]) > 0)


def test_torque_at_fractions_interpolates_on_the_traverse():
    curve = pd.DataFrame({"height_mm": [20.0, 10.0], "torque_mNm": [0.0, 10.0], "force_N": [0, 0]})
    out = ft4.torque_at_fractions(curve, (0.1, 0.5, 0.9))
    assert out == pytest.approx(
        {"torque_mNm_at_10pct": 1.0, "torque_mNm_at_50pct": 5.0, "torque_mNm_at_90pct": 9.0}
    )


def test_torque_at_fractions_averages_its_window():
    h = np.linspace(20.0, 10.0, 101)  # every 0.1 mm, 1 % of the traverse
    t = np.where(np.isclose(h, 15.0), 100.0, 1.0)  # one spike at mid-traverse
    out = ft4.torque_at_fractions(pd.DataFrame({"height_mm": h, "torque_mNm": t}), (0.1, 0.5, 0.9))
    # the window of the 50 % point holds 11 samples (45 % to 55 %): the spike counts 1/11
    assert out["torque_mNm_at_50pct"] == pytest.approx((10 * 1.0 + 100.0) / 11)
    assert out["torque_mNm_at_10pct"] == pytest.approx(1.0)


def test_cli_bfe(tmp_path, capsys):
    path = tmp_path / "curve.csv"
    pd.DataFrame(
        {"height_mm": [40.0, 20.0, 0.0], "torque_mNm": [0.0, 0.0, 0.0], "force_N": [2.0, 2.0, 2.0]}
    ).to_csv(path, index=False)
    assert main(["bfe", str(path), "--blade-diameter-mm", "48"]) == 0
    assert "BFE = 80.0000 mJ" in capsys.readouterr().out


def test_cli_bfe_takes_the_blade_its_file_names(tmp_path, capsys):
    curve = pd.DataFrame(
        {"height_mm": [40.0, 20.0, 0.0], "torque_mNm": [0.0, 0.0, 0.0], "force_N": [2.0, 2.0, 2.0]}
    )
    run = tmp_path / "run"
    run.mkdir()
    ft4.write_curve(run / "ft4.csv", curve, 48e-3, math.radians(-5))
    assert ft4.curve_header(run / "ft4.csv") == {"blade_diameter_mm": 48.0, "helix_angle_deg": -5.0}
    for where in (run / "ft4.csv", run):
        assert main(["bfe", str(where)]) == 0
        out = capsys.readouterr().out
        assert out.startswith("BFE = 80.0000 mJ") and "blade 48 mm" in out and "note" not in out
    # an export that names no blade: the assumed one is said, and how to change it
    curve.to_csv(tmp_path / "export.csv", index=False)
    assert main(["bfe", str(tmp_path / "export.csv")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (
        "note: export.csv names no blade: assumed blade diameter 23.5 mm and helix angle -5 deg "
        "(change with --blade-diameter-mm, --helix-angle-deg)"
    )
    assert "blade 23.5 mm" in lines[1]
    # a directory without a curve
    assert main(["bfe", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == f"calib: error: {tmp_path}: not an FT4 run directory (no ft4.csv)\n"


def test_cli_bfe_bad_inputs(tmp_path, capsys):
    assert main(["bfe", str(tmp_path / "nope.csv")]) == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("height_mm,force_N\n1,2\n2,3\n3,4\n")
    assert main(["bfe", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "missing column(s) torque_mNm" in err and str(bad) in err
    assert err.count("\n") == 2  # one line per failure, no traceback
