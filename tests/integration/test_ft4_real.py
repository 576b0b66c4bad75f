"""Real tiny FT4 runs with LIGGGHTS (never skipped in CI)."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.cli import main
from calib.rigs.ft4.parse import MAX_SPEED_TIP_SPEEDS

pytestmark = pytest.mark.liggghts
QUICKSTART = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"


def check_run(run_dir: Path, solid_density: float):
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "ok", result["reason"]
    assert result["lost_particles"] == 0
    # the descent's sanity checks ran: every sphere is in the vessel, nothing moved wildly faster
    # than the blade (the parser fails a run above MAX_SPEED_TIP_SPEEDS)
    assert result["escaped_spheres"] == 0
    assert (
        0 < result["max_speed_m_s"] < MAX_SPEED_TIP_SPEEDS * result["deck"]["tip_speed_mm_s"] * 1e-3
    )
    # a poured bed of bi-spheres packs at a solid fraction between loose and dense random packing
    assert 0.35 < result["bulk_density_g_ml"] * 1e3 / solid_density < 0.70
    assert math.isfinite(result["bfe_mJ"]) and result["bfe_mJ"] > 0
    curve = pd.read_csv(run_dir / "ft4.csv", comment="#")
    assert list(curve.columns) == ["time_s", "height_mm", "torque_mNm", "force_N", "energy_mJ"]
    assert np.all(np.diff(curve["height_mm"]) < 0)  # the blade only descends
    # the torque grows with depth: the deeper half of the traverse resists more than the upper half
    half = len(curve) // 2
    assert curve["torque_mNm"].iloc[half:].mean() > 1.5 * curve["torque_mNm"].iloc[:half].mean()
    # the cumulative energy column ends at the BFE (Eq. 1)
    assert curve["energy_mJ"].iloc[-1] == pytest.approx(result["bfe_mJ"], rel=1e-6)
    return result


def test_tiny_hertz_run_via_cli(liggghts_bin, tmp_path, capsys):
    ws = tmp_path / "ws"
    assert (
        main(["simulate", str(QUICKSTART), "--workspace", str(ws), "--liggghts", liggghts_bin]) == 0
    )
    out = capsys.readouterr().out
    assert "BFE" in out and "mJ" in out and "g/mL" in out and "timestep" in out
    (run_dir,) = (ws / "runs").iterdir()
    for name in (
        "spec.json",
        "in.liggghts",
        "meshes/vessel.stl",
        "meshes/blade.stl",
        "log.liggghts",
        "ft4.csv",
        "result.json",
    ):
        assert (run_dir / name).is_file(), name
    result = check_run(run_dir, 2500.0)
    assert f"{result['bfe_mJ']:.4g} mJ" in out
    # asking again re-uses the finished run: nothing is simulated twice
    before = (run_dir / "result.json").stat().st_mtime_ns
    assert (
        main(["simulate", str(QUICKSTART), "--workspace", str(ws), "--liggghts", liggghts_bin]) == 0
    )
    assert (run_dir / "result.json").stat().st_mtime_ns == before
    capsys.readouterr()
    # calib bfe on the run's ft4.csv, and on its directory, is the run's own BFE: the file names
    # the blade it was simulated with
    for where in (run_dir / "ft4.csv", run_dir):
        assert main(["bfe", str(where)]) == 0
        out = capsys.readouterr().out
        assert out.startswith(f"BFE = {result['bfe_mJ']:.4f} mJ"), out
        assert f"blade {result['deck']['blade_diameter_mm']:g} mm" in out


def test_tiny_eepa_spheres_run(liggghts_bin, tmp_path):
    """The default contact model (EEPA, with adhesion), plain spheres."""
    exp = tmp_path / "eepa"
    exp.mkdir()
    (exp / "experiment.toml").write_text("""
name = "eepa"
preset = "tiny"
[ft4]
contact_model = "eepa"
particle_shape = "sphere"
[material]
youngs_modulus = 5e6
restitution = 0.7  # the damping bound (twice that of 0.5) rises just above the elastic one
plasticity_ratio = 5
[parameters.surface_energy]
low = 0.001
high = 0.02
unit = "J/m2"
""")
    assert (
        main(
            ["simulate", str(exp), "--workspace", str(tmp_path / "ws"), "--liggghts", liggghts_bin]
        )
        == 0
    )
    (run_dir,) = (tmp_path / "ws" / "runs").iterdir()
    result = check_run(run_dir, 2500.0)
    assert result["deck"]["limited_by"] == "elastic"


def test_a_run_that_dies_shows_its_error(liggghts_bin, tmp_path, capsys):
    templates = tmp_path / "templates"
    (templates / "partials").mkdir(parents=True)
    src = QUICKSTART.parents[1] / "templates" / "partials" / "settle.j2"
    shutil.copy(src, templates / "partials" / "settle.j2")
    with open(templates / "partials" / "settle.j2", "a") as fh:
        fh.write("fix broken all no/such/style\n")
    code = main(
        [
            "simulate",
            str(QUICKSTART),
            "--workspace",
            str(tmp_path / "ws"),
            "--liggghts",
            liggghts_bin,
            "--templates",
            str(templates),
        ]
    )
    assert code == 1
    out = capsys.readouterr().out
    assert "FAILED" in out and "ERROR" in out and "Invalid fix style" in out
    (run_dir,) = (tmp_path / "ws" / "runs").iterdir()
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "failed" and "Invalid fix style" in result["reason"]


def test_tiny_cycle_conditions_splits_and_tests_down_and_up(liggghts_bin, tmp_path, capsys):
    """The FT4 cycle in one LIGGGHTS run: conditioning from the poured bed's top (its steps counted
    by the deck), the split, a test descent and the upward traverse; at 200 mm/s and a higher stop
    so that the test stays short."""
    exp = tmp_path / "cycle"
    exp.mkdir()
    text = (
        (QUICKSTART / "experiment.toml")
        .read_text()
        .replace(
            'contact_model = "hertz_sjkr2"\n',
            'contact_model = "hertz_sjkr2"\ndescent_face = "compacting"\n'
            "conditioning = true\nconditioning_tip_speed_mm_s = 200\nupward_traverse = true\n"
            "stop_clearance_mm = 3\n",
            1,
        )
    )
    text = text.replace("tip_speed_mm_s = 100", "tip_speed_mm_s = 200")
    (exp / "experiment.toml").write_text(text)
    shutil.copy(QUICKSTART / "measured_ft4.csv", exp / "measured_ft4.csv")
    ws = tmp_path / "ws"
    assert main(["simulate", str(exp), "--workspace", str(ws), "--liggghts", liggghts_bin]) == 0
    out = capsys.readouterr().out
    assert "conditioned bulk density" in out and "mJ/g" in out
    (run_dir,) = (ws / "runs").iterdir()
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "ok", result["reason"]
    assert result["lost_particles"] == 0 and result["escaped_spheres"] == 0
    energies = result["traverse_energy_mJ"]
    assert list(energies) == ["conditioning down", "conditioning up", "test 1 down", "test 1 up"]
    # the blade does work on the powder on every pass, and more pushing down than lifting
    assert all(e > 0 for e in energies.values())
    assert energies["test 1 down"] > energies["test 1 up"]
    assert result["bfe_mJ"] == energies["test 1 down"]
    # SE: the upward energy over the split mass (g)
    split_mass_g = (
        result["conditioned_bulk_density_g_ml"] * 1e3 * result["deck"]["split_volume_ml"] * 1e-3
    )
    assert result["specific_energy_mJ_g"] == pytest.approx(
        energies["test 1 up"] / split_mass_g, rel=1e-9
    )
    # conditioning rearranges the bed: its density below the split moves, but stays a packing
    assert 0.9 < result["conditioned_bulk_density_g_ml"] / result["bulk_density_g_ml"] < 1.2
    curves = pd.read_csv(run_dir / "ft4_traverses.csv")
    for label, c in curves.groupby("traverse", sort=False):
        step = np.diff(c["height_mm"].to_numpy())
        assert np.all(step < 0) if label.endswith("down") else np.all(step > 0), label
    # the conditioning began above the poured bed's top, which the deck measured
    first = curves[curves["traverse"] == "conditioning down"]["height_mm"].iloc[0]
    assert first > result["bed_top_mm"]
    # the upward traverse brings the blade back to where the test descent started
    up = curves[curves["traverse"] == "test 1 up"]["height_mm"]
    assert up.iloc[-1] == pytest.approx(result["deck"]["start_height_mm"], abs=0.2)
