"""Real Plackett-Burman studies on the tiny deck: the full study, resume, failures."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomllib

from calib.cli import main
from calib.config.experiment import load_experiment
from calib.doe.designs import plackett_burman

pytestmark = pytest.mark.liggghts
QUICKSTART = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"


def small_experiment(tmp_path: Path, source: Path, extra: str = "") -> Path:
    """A quickstart (``source``: the cheaper sphere deck here) with three parameters and the
    smallest design (4 runs)."""
    exp = tmp_path / "small"
    shutil.copytree(source, exp)
    text = (exp / "experiment.toml").read_text()
    text = text.replace("[parameters.rolling_friction]\nlow = 0.02\nhigh = 0.3\nscale = \"log\"\n", "")
    text += "\n[calibration]\nsmallest_design = true\n" + extra
    (exp / "experiment.toml").write_text(text)
    assert len(load_experiment(exp).space) == 3
    return exp


def test_full_study_on_the_tiny_deck(liggghts_bin, sphere_quickstart, tmp_path, capsys):
    """The paper's 12-run study over the quickstart's four parameters, on the cheaper sphere deck."""
    ws = tmp_path / "ws"
    code = main(["run", "plackett-burman", str(sphere_quickstart), "--workspace", str(ws), "--jobs", "2",
                 "--liggghts", liggghts_bin, "--no-progress"])
    out = capsys.readouterr().out
    assert code in (0, 1), out  # 1: some runs failed, which the study reports and survives
    design = pd.read_csv(ws / "design.csv")
    assert len(design) == 12 and "friction" in design.columns and "cohesion_energy_density_kJ_m3" in design.columns
    responses = pd.read_csv(ws / "responses.csv")
    assert len(responses) == 12
    ok = responses[responses["status"] == "ok"]
    assert len(ok) >= 9, responses[["status", "reason"]]
    # responses.csv is exactly what the run directories hold
    for _, row in responses.iterrows():
        result = json.loads((ws / "runs" / row["run_id"] / "result.json").read_text())
        assert result["status"] == row["status"]
        if row["status"] == "ok":
            assert row["bfe_mJ"] == pytest.approx(result["bfe_mJ"], rel=1e-8)
            assert row["bulk_density_g_ml"] == pytest.approx(result["bulk_density_g_ml"], rel=1e-8)
        else:
            assert row["reason"] and row["run_id"] in out  # failures are listed with their reason
    effects = pd.read_csv(ws / "effects.csv")
    bd = effects[effects["response"] == "bulk_density_g_ml"].sort_values("rank")
    assert list(bd["rank"]) == [1, 2, 3, 4]
    # cohesion loosens a poured bed: its effect on the bulk density is negative
    ced = bd[bd["parameter"] == "cohesion_energy_density"].iloc[0]
    assert ced["effect"] < 0
    est = tomllib.loads((ws / "estimate.toml").read_text())
    assert set(est["parameters"]) == {"friction", "friction_wall", "rolling_friction", "cohesion_energy_density"}
    for name, (lo, hi) in {"friction": (0.2, 0.8), "friction_wall": (0.1, 0.6), "rolling_friction": (0.02, 0.3),
                           "cohesion_energy_density": (1, 50)}.items():
        assert lo - 1e-9 <= est["parameters"][name] <= hi + 1e-9
    for png in ("effects.png", "main_effects.png"):
        assert (ws / png).stat().st_size > 10_000


def test_dry_run_is_reproducible(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", "plackett-burman", str(QUICKSTART), "--workspace", str(a), "--dry-run"]) == 0
    assert main(["run", "plackett-burman", str(QUICKSTART), "--workspace", str(b), "--dry-run"]) == 0
    assert (a / "design.csv").read_bytes() == (b / "design.csv").read_bytes()
    decks_a = sorted((a / "runs").glob("*/in.liggghts"))
    # a repeated design point is the same spec: one run directory (PB-12 on 4 factors repeats one row)
    design = pd.read_csv(a / "design.csv")
    assert len(decks_a) == design["run_id"].nunique() == len({tuple(r) for r in plackett_burman(4).factors})
    for deck in decks_a:
        assert deck.read_bytes() == (b / "runs" / deck.parent.name / "in.liggghts").read_bytes()
        assert not (deck.parent / "result.json").exists()
    coded = pd.read_csv(a / "design.csv")[[c for c in pd.read_csv(a / "design.csv").columns if c.startswith("coded_")]]
    assert np.array_equal(np.sort(coded.to_numpy(), axis=0), np.sort(plackett_burman(4).coded, axis=0))


def test_kill_9_leaves_no_liggghts_and_resumes_cleanly(liggghts_bin, sphere_quickstart, tmp_path):
    """kill -9 of calib (no clean-up at all): its LIGGGHTS runs die with it, a second command is
    refused while the resume holds the workspace, and the resume runs only what has no result."""
    from calib.runs.liggghts import PIDFILE, running_in

    exp = small_experiment(tmp_path, sphere_quickstart)
    ws = tmp_path / "ws"
    argv = [sys.executable, "-m", "calib.cli", "run", "plackett-burman", str(exp), "--workspace", str(ws),
            "--jobs", "2", "--liggghts", liggghts_bin, "--no-progress"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and not (list(ws.glob("runs/*/result.json"))
                                                and len(running_in(ws, "liggghts")) == 2
                                                and len(list(ws.glob(f"runs/*/{PIDFILE}"))) == 2):
        time.sleep(0.1)
    assert len(running_in(ws, "liggghts")) == 2, "expected two LIGGGHTS runs going at the moment of the kill"
    os.kill(proc.pid, signal.SIGKILL)  # calib only: LIGGGHTS runs in its own session
    proc.wait()
    deadline = time.monotonic() + 5
    while running_in(ws) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert running_in(ws) == [], "a LIGGGHTS (or its orted) outlived calib"
    finished = {p.parent.name: p.stat().st_mtime_ns for p in ws.glob("runs/*/result.json")}
    assert 1 <= len(finished) < 4
    assert len(list(ws.glob(f"runs/*/{PIDFILE}"))) == 2  # the records of the two killed runs
    resume = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not running_in(ws):
        time.sleep(0.1)
    # a second command while the resume holds the workspace is refused with one line, exit 2
    second = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert second.returncode == 2, second.stderr
    assert second.stderr.strip().splitlines() == [
        f"calib: error: {ws}: another calib command is using this workspace; wait for it to finish or use another "
        "--workspace"]
    out, _ = resume.communicate(timeout=600)
    results = [json.loads(p.read_text()) for p in ws.glob("runs/*/result.json")]
    assert len(results) == 4
    assert resume.returncode == (0 if all(r["status"] == "ok" for r in results) else 1), out
    assert "killed a LIGGGHTS" not in out  # nothing was left running to be reaped
    assert not list(ws.glob(f"runs/*/{PIDFILE}"))  # every record was cleared: each dir had one live writer
    after = {p.parent.name: p.stat().st_mtime_ns for p in ws.glob("runs/*/result.json")}
    for name, mtime in finished.items():
        assert after[name] == mtime, "a finished run was run again"
    # and a third time nothing runs at all
    code = main(["run", "plackett-burman", str(exp), "--workspace", str(ws), "--liggghts", liggghts_bin, "--no-progress"])
    assert code == resume.returncode
    assert {p.parent.name: p.stat().st_mtime_ns for p in ws.glob("runs/*/result.json")} == after


def test_time_outs_are_recorded_and_the_study_goes_on(liggghts_bin, sphere_quickstart, tmp_path, capsys):
    exp = small_experiment(tmp_path, sphere_quickstart)
    ws = tmp_path / "ws"
    code = main(["run", "plackett-burman", str(exp), "--workspace", str(ws), "--jobs", "2", "--timeout", "2",
                 "--liggghts", liggghts_bin, "--no-progress"])
    out = capsys.readouterr().out
    assert code == 1
    responses = pd.read_csv(ws / "responses.csv")
    assert len(responses) == 4 and (responses["status"] == "failed").all()
    assert responses["reason"].str.startswith("timed out after 2 s").all()
    assert responses["bfe_mJ"].isna().all()  # a failed run never counts
    assert "4 failed" in out and "no response model: not enough finished runs" in out
    assert not (ws / "estimate.toml").exists()


def test_lock_refuses_a_second_command(tmp_path, capsys):
    from calib.runs.workspace import Workspace

    ws = tmp_path / "ws"
    with Workspace(ws):
        code = main(["run", "plackett-burman", str(QUICKSTART), "--workspace", str(ws), "--dry-run"])
    assert code == 2
    assert "another calib command is using this workspace" in capsys.readouterr().err
