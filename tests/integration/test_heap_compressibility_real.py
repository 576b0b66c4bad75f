"""Real tiny runs of the heap and compressibility rigs with LIGGGHTS (never skipped in CI)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.cli import main

pytestmark = pytest.mark.liggghts
EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


def _simulate(exp: Path, ws: Path, binary: str, capsys, **values) -> dict:
    argv = ["simulate", str(exp), "--workspace", str(ws), "--liggghts", binary, "--no-progress"]
    for k, v in values.items():
        argv += ["--set", f"{k}={v}"]
    code = main(argv)
    out = capsys.readouterr().out
    run_dir = next(
        line.split()[-1] for line in out.splitlines() if line.startswith("run directory")
    )
    result = json.loads((Path(run_dir) / "result.json").read_text())
    assert code == 0 and result["status"] == "ok", (result.get("reason"), out)
    return result


def test_a_cohesionless_heap_steepens_with_sliding_and_rolling_friction(
    liggghts_bin, tmp_path, capsys
):
    """Two heaps of the quickstart's powder without cohesion (1 kJ/m3, the range's floor), the
    cylinder lifted at 20 mm/s (half the shipped experiment's run time): low friction and rolling
    friction slump flatter than high.  Measured over three insertion seeds each
    (docs/rigs/heap.md): 6.7 +- 0.4 deg against 15.3 +- 1.1 deg."""
    exp = tmp_path / "heap"
    shutil.copytree(EXPERIMENTS / "quickstart_heap", exp)
    toml = (
        (exp / "experiment.toml")
        .read_text()
        .replace("lift_speed_mm_s = 10", "lift_speed_mm_s = 20")
    )
    (exp / "experiment.toml").write_text(toml)
    low = _simulate(
        exp,
        tmp_path / "ws",
        liggghts_bin,
        capsys,
        friction=0.2,
        friction_wall=0.3,
        rolling_friction=0.02,
        cohesion_energy_density=1,
    )
    high = _simulate(
        exp,
        tmp_path / "ws",
        liggghts_bin,
        capsys,
        friction=0.8,
        friction_wall=0.3,
        rolling_friction=0.3,
        cohesion_energy_density=1,
    )
    for r in (low, high):
        assert set(r["flank_angles_deg"]) == {"+x", "-x", "+y", "-y"}
        assert 0 < r["heap_height_mm"] < r["fill_height_mm"]  # the column slumped
        assert r["toe_radius_mm"] < r["deck"]["plate_radius_mm"]
    assert high["angle_of_repose_deg"] > low["angle_of_repose_deg"] + 4.0


def _edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    exp = tmp_path / name
    shutil.copytree(EXPERIMENTS / name, exp)
    text = (exp / "experiment.toml").read_text()
    assert old in text
    (exp / "experiment.toml").write_text(text.replace(old, new, 1))
    return exp


def test_compressibility_grows_with_the_normal_stress(liggghts_bin, tmp_path, capsys):
    """The shipped compressibility experiment at its truth, three of its nine stresses (a third of
    the run): every step held at its force, the bed compressed further at each higher stress."""
    exp = _edited(
        tmp_path,
        "quickstart_compressibility",
        "normal_stresses_kPa = [0.5, 1, 2, 4, 6, 8, 10, 12, 15]",
        "normal_stresses_kPa = [1, 4, 15]",
    )
    (exp / "experiment.toml").write_text(
        (exp / "experiment.toml").read_text().split("[measured]")[0]
    )
    r = _simulate(
        exp,
        tmp_path / "ws",
        liggghts_bin,
        capsys,
        friction=0.6,
        friction_wall=0.3,
        rolling_friction=0.1,
        cohesion_energy_density=15,
    )
    curve = pd.read_csv(Path(tmp_path / "ws" / "runs" / r["run_id"] / "compressibility.csv"))
    stresses = r["deck"]["normal_stresses_kPa"]
    assert curve["normal_stress_kPa"].tolist() == stresses
    assert np.allclose(curve["force_N"], np.array(r["deck"]["piston_forces_N"][1:]), rtol=0.02)
    cps = curve["compressibility_pct"].to_numpy()
    assert cps[0] > 0 and np.all(np.diff(cps) > 0)
    # a bed of 5 MPa particles gives way by a few to tens of % at 15 kPa, not by nothing or by half
    assert 2 < cps[-1] < 40
    assert r["touch_height_mm"] > r["deck"]["split_height_mm"] - 1.0


def test_an_eepa_bed_holds_every_step_of_the_compressibility(
    liggghts_bin, eepa_compressibility, tmp_path, capsys
):
    """Powder 1's EEPA material at k2/k1 = 10 (friction 0.5), two of the nine stresses: at the
    Hertz gain the piston chattered and no EEPA run held its steps (docs/rigs/compressibility.md);
    at the EEPA gains each step holds its force within the 2 % the result checks."""
    exp = eepa_compressibility
    text = (exp / "experiment.toml").read_text()
    old = "normal_stresses_kPa = [0.5, 1, 2, 4, 6, 8, 10, 12, 15]"
    assert old in text
    (exp / "experiment.toml").write_text(text.replace(old, "normal_stresses_kPa = [1, 6]"))
    r = _simulate(exp, tmp_path / "ws", liggghts_bin, capsys, plasticity_ratio=10, friction=0.5)
    assert r["deck"]["contact_model"] == "eepa"
    curve = pd.read_csv(Path(tmp_path / "ws" / "runs" / r["run_id"] / "compressibility.csv"))
    assert np.allclose(curve["force_N"], np.array(r["deck"]["piston_forces_N"][1:]), rtol=0.02)
    cps = curve["compressibility_pct"].to_numpy()
    assert cps[0] > 0 and cps[1] > cps[0]


def test_the_shear_cell_fails_at_more_shear_under_more_normal_stress(
    liggghts_bin, tmp_path, capsys
):
    """The shipped shear cell at its truth with two shear points and shorter turns (about half the
    run): each stress held, each shear point below the pre-shear's steady stress, the point at
    2 kPa above the one at 1 kPa, and the yield locus's numbers finite."""
    exp = _edited(
        tmp_path,
        "quickstart_shear_cell",
        "shear_stresses_kPa = [2, 1.5, 1]",
        "shear_stresses_kPa = [2, 1]\nconsolidation_angle_deg = 40\npreshear_angle_deg = 15",
    )
    (exp / "experiment.toml").write_text(
        (exp / "experiment.toml").read_text().split("[measured]")[0]
    )
    r = _simulate(
        exp,
        tmp_path / "ws",
        liggghts_bin,
        capsys,
        friction=0.6,
        friction_wall=0.3,
        rolling_friction=0.1,
        cohesion_energy_density=15,
    )
    stages = pd.read_csv(tmp_path / "ws" / "runs" / r["run_id"] / "shear_stages.csv")
    assert stages["kind"].tolist() == ["preshear", "shear", "preshear", "shear"]
    assert np.allclose(stages["normal_stress_kPa"], [3, 2, 3, 1], rtol=0.05)
    high, low = r["shear_stress_kPa_at_2000Pa"], r["shear_stress_kPa_at_1000Pa"]
    assert 0 < low < high
    assert 20 < r["internal_friction_angle_deg"] < 70
    assert r["major_principal_stress_kPa"] > 3.0
