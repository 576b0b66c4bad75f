"""The calibration loop with the real tiny deck: a twin target, an unreachable target, resume."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import tomllib

from calib.cli import main
from calib.config.experiment import load_experiment
from calib.study import trial as trials

# one xdist worker for the module: its module-scoped fixtures are computed once
pytestmark = [pytest.mark.liggghts, pytest.mark.xdist_group("optimise")]
QUICKSTART = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"

# Tolerances at what the tiny deck resolves, so that a run at the truth can meet every target:
# replicates differing only in the insertion seed scatter by up to 41 % in BFE, 2.1 % in bulk
# density and 59 % in torque NRMSE (90th percentiles of benchmarks/replicates.py, the comments of
# the quickstart's [targets]).  Bulk density and torque: the quickstart's own tolerances (2 %,
# 60 %); BFE: 50 %, a little above the 45 % the quickstart's rule gives for that scatter, so that
# the few simulations of the test find a run within it.
TARGETS = """
[targets]
bfe_tolerance = 0.5
bulk_density_tolerance = 0.02
torque_nrmse_tolerance = 0.60

[calibration]
smallest_design = true
"""


@pytest.fixture(scope="module")
def base(tmp_path_factory, liggghts_bin, sphere_quickstart):
    """A 3-parameter quickstart of spheres (4 screening runs) and a twin target made by `calib
    twin`."""
    root = tmp_path_factory.mktemp("opt")
    exp = root / "exp"
    shutil.copytree(sphere_quickstart, exp)
    text = (exp / "experiment.toml").read_text()
    text = text.replace(
        '[parameters.rolling_friction]\nlow = 0.02\nhigh = 0.3\nscale = "log"\n', ""
    )
    text = text.split("[targets]")[0].split("[calibration]")[0] + TARGETS
    (exp / "experiment.toml").write_text(text)
    twin = root / "twin"
    code = main(
        [
            "twin",
            str(exp),
            "--out",
            str(twin),
            "--seed",
            "3",
            "--workspace",
            str(root / "ws"),
            "--liggghts",
            liggghts_bin,
        ]
    )
    assert code == 0
    return root, exp, twin


def test_twin_experiment_is_well_formed(base):
    root, exp, twin = base
    truth = tomllib.loads((twin / "truth.toml").read_text())
    loaded = load_experiment(twin)
    assert loaded.measurements[0].measured.bulk_density_g_ml == pytest.approx(
        truth["responses"]["bulk_density_g_ml"]
    )
    assert set(truth["parameters"]) == set(loaded.space.names)
    for name, value in truth["parameters"].items():
        p = loaded.space[name]
        assert p.low / p.display_factor <= value <= p.high / p.display_factor
    assert "TWIN TARGET" in (twin / "measured_ft4.csv").read_text().splitlines()[0]
    # the target is another realisation of the powder than the calibration's runs
    assert truth["responses"]["insertion_seed"] != loaded.seed


def test_converges_on_the_twin_inside_the_budget(base, liggghts_bin, capsys, png):
    root, exp, twin = base
    ws = root / "ws"  # the twin's own run is in this workspace too: reused, never re-run
    code = main(
        [
            "optimise",
            str(twin),
            "--workspace",
            str(ws),
            "--jobs",
            "2",
            "--max-runs",
            "20",
            "--liggghts",
            liggghts_bin,
            "--no-progress",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    assert "converged after" in out
    history = pd.read_csv(ws / "history.csv")
    assert history["run_id"].nunique() <= 20
    # every target is one a run can miss: the screening's corners miss the torque curve's too
    assert (history["torque_nrmse"] > 0.60).any() and (history["bfe_error"] > 0.5).any()
    cal = tomllib.loads((ws / "calibrated.toml").read_text())
    assert cal["converged"] is True and cal["contact_model"] == "hertz_sjkr2"
    # the best run is the lowest score (when a batch's two runs both meet the targets, not the
    # first)
    best = history[history["run_id"] == cal["run_id"]].iloc[0]
    assert best["meets_targets"] and best["score"] == history["score"].min()
    # the verdict is recomputed from the run's own result, against every measured target
    result = json.loads((ws / "runs" / best["run_id"] / "result.json").read_text())
    twin_exp = load_experiment(twin)
    measured = twin_exp.measurements[0].measured
    assert abs(result["bulk_density_g_ml"] / measured.bulk_density_g_ml - 1) <= 0.02
    rig = twin_exp.measurements[0].rig
    errors = rig.errors(rig.responses(result), trials.targets(twin_exp))
    assert errors == pytest.approx({k: best[k] for k in errors}, rel=1e-6)
    assert errors["bfe_error"] <= 0.5 and errors["bulk_density_error"] <= 0.02
    assert errors["torque_nrmse"] <= 0.60
    spec = json.loads((ws / "runs" / best["run_id"] / "spec.json").read_text())
    assert cal["material"] == pytest.approx(spec["material"])  # the full material of the best run
    # the best run's torque and force over the twin's curves, every run's BFE over its target
    # band, each error falling run by run
    curves = png(ws / "calibration_curves.png", (9, 3.5), 120)
    assert curves.share("C0", slice(0, 540)) > 1e-3 and curves.share("C0", slice(540, None)) > 1e-3
    bfe = png(ws / "calibration_bfe.png", (6, 3.5), 120)
    assert bfe.share("C0") > 1e-4 and bfe.share("0.85") > 0.05
    convergence = png(ws / "calibration_convergence.png", (6, 3.5), 120)
    assert all(convergence.share(f"C{k}") > 1e-4 for k in range(3))


def test_unreachable_target_stops_honestly(base, liggghts_bin, tmp_path, capsys):
    root, exp, twin = base
    impossible = tmp_path / "impossible"
    shutil.copytree(twin, impossible)
    path = impossible / "experiment.toml"
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("bulk_density_g_ml")]
    path.write_text(
        "\n".join(lines).replace("[measured]", "[measured]\nbulk_density_g_ml = 2.4") + "\n"
    )
    ws = tmp_path / "ws"
    shutil.copytree(root / "ws" / "runs", ws / "runs")  # the screening runs are the same specs
    code = main(
        [
            "optimise",
            str(impossible),
            "--workspace",
            str(ws),
            "--jobs",
            "2",
            "--max-runs",
            "6",
            "--liggghts",
            liggghts_bin,
            "--no-progress",
        ]
    )
    out = capsys.readouterr().out
    assert code == 3
    assert "not converged: the budget ran out after 6 runs" in out
    assert "bulk density" in out and "MISSED" in out
    history = pd.read_csv(ws / "history.csv")
    assert history["run_id"].nunique() == 6 and not history["meets_targets"].any()
    assert (ws / "calibrated.toml").exists()
    assert tomllib.loads((ws / "calibrated.toml").read_text())["converged"] is False


def test_resume_continues_the_same_history(base, liggghts_bin, tmp_path):
    root, exp, twin = base
    strict = tmp_path / "strict"
    shutil.copytree(twin, strict)
    (strict / "experiment.toml").write_text(
        (strict / "experiment.toml")
        .read_text()
        .replace("bulk_density_tolerance = 0.02", "bulk_density_tolerance = 0.0001")
    )
    ws = tmp_path / "ws"
    shutil.copytree(root / "ws" / "runs", ws / "runs")
    argv = [
        sys.executable,
        "-m",
        "calib.cli",
        "optimise",
        str(strict),
        "--workspace",
        str(ws),
        "--jobs",
        "1",
        "--max-runs",
        "7",
        "--liggghts",
        liggghts_bin,
        "--no-progress",
    ]
    proc = subprocess.Popen(
        argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.monotonic() + 180

    def iteration_results():
        if not (ws / "proposals.json").exists():
            return 0
        ids = [p["run_id"] for p in json.loads((ws / "proposals.json").read_text())["proposals"]]
        return sum((ws / "runs" / i / "result.json").exists() for i in ids)

    while time.monotonic() < deadline and iteration_results() < 1:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = json.loads((ws / "proposals.json").read_text())["proposals"]
    done_before = {
        p["run_id"]: (ws / "runs" / p["run_id"] / "result.json").stat().st_mtime_ns
        for p in before
        if (ws / "runs" / p["run_id"] / "result.json").exists()
    }
    assert done_before
    code = main(
        [
            "optimise",
            str(strict),
            "--workspace",
            str(ws),
            "--jobs",
            "1",
            "--max-runs",
            "7",
            "--liggghts",
            liggghts_bin,
            "--no-progress",
        ]
    )
    assert code == 3
    after = json.loads((ws / "proposals.json").read_text())["proposals"]
    assert after[: len(before)] == before  # the same history, continued
    for rid, mtime in done_before.items():
        assert (ws / "runs" / rid / "result.json").stat().st_mtime_ns == mtime
    assert pd.read_csv(ws / "history.csv")["run_id"].nunique() == 7
