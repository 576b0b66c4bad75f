"""A real calib predict (never skipped in CI): a three-point posterior of the quickstart predicting
the angle of repose of its heap with LIGGGHTS, tiny preset; spheres in both (the quickstart's
cheaper deck, ``sphere_quickstart``) and the cylinder lifted at 20 mm/s, for a fraction of the
shipped heap's run time."""

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from calib.cli import main

pytestmark = pytest.mark.liggghts
EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


def test_a_small_posterior_predicts_the_heaps_angle(
    liggghts_bin, sphere_quickstart, tmp_path, capsys
):
    """Two of three posterior points (the draw of seed 3 takes rows 1 and 2, and row 1 is the
    posterior's median in every parameter) and two replicates at the median: the first replicate
    is the run of row 1, so three runs in all.  A rerun simulates nothing."""
    target = tmp_path / "heap"
    shutil.copytree(EXPERIMENTS / "quickstart_heap", target)
    toml = target / "experiment.toml"
    text = (
        toml.read_text()
        .replace("lift_speed_mm_s = 10", "lift_speed_mm_s = 20")
        .replace('particle_shape = "bisphere"', 'particle_shape = "sphere"')
        .replace("aspect_ratio = 1.25\n", "")
    )
    assert "lift_speed_mm_s = 20" in text and "aspect_ratio" not in text
    toml.write_text(text)
    ws = tmp_path / "ws"
    ws.mkdir()
    pd.DataFrame(
        {
            "friction": [0.5, 0.6, 0.7],
            "friction_wall": [0.25, 0.3, 0.35],
            "rolling_friction": [0.08, 0.1, 0.12],
            "cohesion_energy_density_kJ_m3": [12.0, 15.0, 18.0],
        }
    ).to_csv(ws / "posterior.csv", index=False)
    argv = [
        "predict",
        str(sphere_quickstart),
        str(target),
        "--workspace",
        str(ws),
        "--samples",
        "2",
        "--seed",
        "3",
        "--replicates",
        "2",
        "--jobs",
        "2",
        "--liggghts",
        liggghts_bin,
        "--no-progress",
    ]
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0, out
    assert "angle_of_repose_deg    median" in out and "measured 18.45 deg" in out
    folder = ws / "predict" / "quickstart_heap"
    table = pd.read_csv(folder / "predictive.csv")
    reps = pd.read_csv(folder / "replicates.csv")
    assert list(table["posterior_row"]) == [1, 2] and (table["status"] == "ok").all()
    assert (reps["status"] == "ok").all() and list(reps["insertion_seed"]) == [1, 2]
    assert reps["run_id"].iloc[0] == table["run_id"].iloc[0]  # the median's seed-1 run, once
    assert len(list((ws / "runs").iterdir())) == 3
    for angle in [*table["angle_of_repose_deg"], *reps["angle_of_repose_deg"]]:
        assert 5 < angle < 45  # a heap, not a puddle or a column
    record = json.loads((folder / "predictive.json").read_text())
    e = record["observables"]["angle_of_repose_deg"]
    assert e["unit"] == "deg" and e["runs"]["replicates"] == 2 and e["runs"]["std"] >= 0
    assert e["predictive"]["low90"] <= e["predictive"]["median"] <= e["predictive"]["high90"]
    assert (folder / "predictive.png").is_file()
    spec = json.loads((ws / "runs" / table["run_id"].iloc[1] / "spec.json").read_text())
    assert spec["material"]["friction"] == pytest.approx(0.7)
    assert spec["material"]["cohesion_energy_density"] == pytest.approx(18e3)
    # a rerun resumes: every run has its result
    before = sorted(p.name for p in (ws / "runs").iterdir())
    assert main(argv) == 0
    assert sorted(p.name for p in (ws / "runs").iterdir()) == before
    assert pd.read_csv(folder / "predictive.csv").equals(table)
