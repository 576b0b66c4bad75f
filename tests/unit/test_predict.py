"""calib predict: the quickstart's posterior predicting its heap, on a fake backend whose angle of
repose is a known function of the friction and the insertion seed (the split, the prior's ratio,
the resume), and the bad input it refuses."""

from __future__ import annotations

import json
import shutil
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.cli import main
from calib.config.experiment import load_experiment
from calib.runs.spec import run_id
from calib.runs.workspace import RESULT, atomic_write_json
from calib.study.predict import Z90, plan, predict

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
QUICKSTART = EXPERIMENTS / "quickstart"
HEAP = EXPERIMENTS / "quickstart_heap"
#: the fake angle's step per insertion seed (deg): the replicates' scatter
SEED_STEP = 0.5


def angle(spec: dict) -> float:
    """The fake heap's angle of repose (deg): 10 + 20 x friction, plus SEED_STEP per insertion
    seed above 1."""
    return 10.0 + 20.0 * spec["material"]["friction"] + SEED_STEP * (int(spec["seed"]) - 1)


class HeapBackend:
    jobs = 1

    def __init__(self):
        self.submitted = 0

    def submit(self, run_dir, spec, *, binary, timeout_s, mpi):
        self.submitted += 1
        result = {
            "status": "ok",
            "reason": None,
            "run_id": run_id(spec),
            "angle_of_repose_deg": angle(spec),
        }
        atomic_write_json(Path(run_dir) / RESULT, result)
        fut: Future = Future()
        fut.set_result(result)
        return fut

    def cancel(self):
        pass

    def close(self):
        pass


def _posterior(ws: Path, frictions) -> Path:
    """A posterior.csv of the quickstart: the friction varies, the rest is fixed."""
    ws.mkdir(parents=True, exist_ok=True)
    path = ws / "posterior.csv"
    pd.DataFrame(
        {
            "friction": frictions,
            "friction_wall": 0.3,
            "rolling_friction": 0.1,
            "cohesion_energy_density_kJ_m3": 7.5,
        }
    ).to_csv(path, index=False)
    return path


def _run(ws, *, samples=6, replicates=3, seed=0, prior=False, target=HEAP, binary):
    source, tgt = load_experiment(QUICKSTART), load_experiment(target)
    p = plan(source, tgt, ws, samples=samples, seed=seed, prior=prior)
    backend = HeapBackend()
    result = predict(p, ws, replicates=replicates, binary=binary, backend=backend, progress=False)
    return result, backend


def test_the_predictive_is_split_into_the_parameters_and_the_runs_share(tmp_path, binary):
    ws = tmp_path / "ws"
    _posterior(ws, np.linspace(0.3, 0.7, 20))
    result, backend = _run(ws, binary=binary)
    out = ws / "predict" / "quickstart_heap"
    table = pd.read_csv(out / "predictive.csv")
    assert len(table) == 6 and (table["status"] == "ok").all()
    assert "cohesion_energy_density_kJ_m3" in table.columns  # the posterior's labels and units
    expected = 10 + 20 * table["friction"]
    assert np.allclose(table["angle_of_repose_deg"], expected)
    reps = pd.read_csv(out / "replicates.csv")
    assert list(reps["insertion_seed"]) == [1, 2, 3]
    record = json.loads((out / "predictive.json").read_text())
    e = record["observables"]["angle_of_repose_deg"]
    assert e["unit"] == "deg"
    assert e["predictive"]["median"] == pytest.approx(np.median(expected))
    assert e["predictive"]["low90"] == pytest.approx(np.percentile(expected, 5))
    assert e["runs"]["std"] == pytest.approx(SEED_STEP)  # seeds 1, 2, 3: steps of 0.5 deg
    var = np.var(expected, ddof=1)
    assert e["runs_share"] == pytest.approx(SEED_STEP**2 / var)
    assert e["parameters_share"] == pytest.approx(1 - SEED_STEP**2 / var)
    assert e["parameters_width90"] == pytest.approx(
        e["predictive"]["width90"] * np.sqrt(1 - SEED_STEP**2 / var)
    )
    assert e["runs"]["width90"] == pytest.approx(2 * Z90 * SEED_STEP)
    # the replicates are at the posterior median: friction 0.5
    assert record["median_point"]["friction"] == pytest.approx(0.5)
    assert reps["angle_of_repose_deg"].iloc[0] == pytest.approx(20.0)
    assert e["measured"] == pytest.approx(18.451719013291164)  # the heap's [measured] angle
    assert (out / "predictive.png").read_bytes()[:4] == b"\x89PNG"
    assert backend.submitted == 6 + 3
    assert "width_ratio_to_prior" not in record


def test_a_rerun_resumes_the_same_draw_and_another_seed_draws_other_rows(tmp_path, binary):
    ws = tmp_path / "ws"
    _posterior(ws, np.linspace(0.3, 0.7, 40))
    first, _ = _run(ws, binary=binary, seed=3)
    again, backend = _run(ws, binary=binary, seed=3)
    assert backend.submitted == 0  # every run has its result
    assert list(again.table["posterior_row"]) == list(first.table["posterior_row"])
    other, _ = _run(ws, binary=binary, seed=4)
    assert list(other.table["posterior_row"]) != list(first.table["posterior_row"])


def test_more_samples_keep_the_rows_and_runs_of_fewer(tmp_path, binary):
    """The rows of --samples 3 are among those of --samples 6 with the same seed, so the larger
    prediction runs only the new rows."""
    ws = tmp_path / "ws"
    _posterior(ws, np.linspace(0.3, 0.7, 40))
    few, _ = _run(ws, binary=binary, samples=3, replicates=0, seed=5)
    more, backend = _run(ws, binary=binary, samples=6, replicates=0, seed=5)
    assert set(few.table["posterior_row"]) < set(more.table["posterior_row"])
    assert backend.submitted == 3


def test_the_prior_predictive_and_the_width_ratio(tmp_path, binary):
    ws = tmp_path / "ws"
    _posterior(ws, np.linspace(0.45, 0.55, 20))  # a narrow posterior: the ratio is small
    _run(ws, binary=binary)
    prior, _ = _run(ws, binary=binary, prior=True, samples=8)
    out = ws / "predict" / "quickstart_heap"
    pri = json.loads((out / "prior_predictive.json").read_text())
    post = json.loads((out / "predictive.json").read_text())
    assert pri["kind"] == "prior predictive" and len(pd.read_csv(out / "prior_predictive.csv")) == 8
    assert pri["median_point"]["friction"] == pytest.approx(0.5)  # the box's centre
    width = {
        k: d["observables"]["angle_of_repose_deg"]["predictive"]["width90"]
        for k, d in (("post", post), ("prior", pri))
    }
    ratio = post["width_ratio_to_prior"]["angle_of_repose_deg"]
    assert ratio == pytest.approx(width["post"] / width["prior"])
    assert 0 < ratio < 0.5
    # the prior's frictions are uniform in the quickstart's box [0.2, 0.8]
    frictions = pd.read_csv(out / "prior_predictive.csv")["friction"]
    assert frictions.between(0.2, 0.8).all() and frictions.std() > 0.1


def test_a_target_parameter_the_posterior_does_not_cover_is_held_at_its_centre(tmp_path, binary):
    target = tmp_path / "heap_wall"
    shutil.copytree(HEAP, target)
    toml = target / "experiment.toml"
    toml.write_text(toml.read_text() + "\n[parameters.restitution_wall]\nlow = 0.3\nhigh = 0.9\n")
    ws = tmp_path / "ws"
    _posterior(ws, np.linspace(0.3, 0.7, 10))
    result, _ = _run(ws, binary=binary, target=target, samples=3, replicates=0)
    assert result.plan.held == {"restitution_wall": pytest.approx(0.6)}
    assert any("restitution_wall is not calibrated" in n for n in result.plan.notes)
    spec = json.loads((ws / "runs" / result.table["run_id"].iloc[0] / "spec.json").read_text())
    assert spec["material"]["restitution_wall"] == pytest.approx(0.6)
    assert spec["material"]["friction"] == pytest.approx(result.table["friction"].iloc[0])
    record = json.loads((ws / "predict" / "quickstart_heap" / "predictive.json").read_text())
    assert record["held_at_centre"] == {"restitution_wall": pytest.approx(0.6)}
    assert np.isnan(record["observables"]["angle_of_repose_deg"]["runs_share"])


def _restitution_target(tmp_path, low: float, high: float) -> Path:
    """The heap with the restitution a parameter of its own, in [low, high]."""
    target = tmp_path / "heap_restitution"
    shutil.copytree(HEAP, target)
    toml = target / "experiment.toml"
    text = toml.read_text().replace("restitution = 0.5\n", "", 1)
    toml.write_text(text + f"\n[parameters.restitution]\nlow = {low}\nhigh = {high}\n")
    return target


def test_a_target_parameter_the_calibration_fixes_takes_the_calibrated_value(tmp_path, binary):
    ws = tmp_path / "ws"
    _posterior(ws, [0.4, 0.5, 0.6])
    result, _ = _run(
        ws, binary=binary, target=_restitution_target(tmp_path, 0.3, 0.7), samples=2, replicates=0
    )
    assert result.plan.from_calibration == {"restitution": 0.5} and result.plan.held == {}
    spec = json.loads((ws / "runs" / result.table["run_id"].iloc[0] / "spec.json").read_text())
    assert spec["material"]["restitution"] == 0.5


def _edited(tmp_path, old: str, new: str, source=HEAP) -> Path:
    target = tmp_path / "target"
    shutil.copytree(source, target)
    toml = target / "experiment.toml"
    text = toml.read_text()
    assert old in text
    toml.write_text(text.replace(old, new, 1))
    return target


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("no posterior", "posterior.csv: no posterior in this workspace"),
        ("other density", "material.density: 3000 differs from the calibrated material's 2500"),
        ("fixes friction", "material.friction: fixes friction, which the calibration's posterior"),
        ("eepa", "contact_model: the target's rig takes contact model 'eepa'"),
        ("spheres", "heap.particle_shape: the target's particles have particle_shape 'sphere'"),
        ("one sample", "--samples: needs at least 2 samples, got 1"),
        ("one replicate", "--replicates: needs 0 (no split) or at least 2 replicates, got 1"),
        ("outside", "friction (line 3): 0.95 lies outside the parameter's range [0.2, 0.8]"),
        (
            "restitution",
            "parameters.restitution: the calibrated material fixes restitution = 0.5, outside",
        ),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(
    tmp_path, capsys, case, message, eepa_compressibility, binary
):
    ws = tmp_path / "ws"
    target, extra = HEAP, []
    if case != "no posterior":
        _posterior(ws, [0.4, 0.95] if case == "outside" else [0.4, 0.5, 0.6])
    if case == "other density":
        target = _edited(tmp_path, "density = 2500", "density = 3000")
    elif case == "fixes friction":
        target = _edited(tmp_path, "[parameters.friction]\nlow = 0.2\nhigh = 0.8\n", "")
        toml = target / "experiment.toml"
        toml.write_text(toml.read_text().replace("[material]\n", "[material]\nfriction = 0.5\n"))
    elif case == "eepa":
        target = eepa_compressibility
    elif case == "spheres":
        target = _edited(tmp_path, 'particle_shape = "bisphere"', 'particle_shape = "sphere"')
        toml = target / "experiment.toml"
        toml.write_text(toml.read_text().replace("aspect_ratio = 1.25\n", ""))
    elif case == "restitution":
        target = _restitution_target(tmp_path, 0.6, 0.9)
    elif case == "one sample":
        extra = ["--samples", "1"]
    elif case == "one replicate":
        extra = ["--replicates", "1"]
    before = sorted(p.name for p in ws.iterdir()) if ws.exists() else None
    code = main(
        ["predict", str(QUICKSTART), str(target), "--workspace", str(ws), "--liggghts", binary]
        + extra
    )
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert (sorted(p.name for p in ws.iterdir()) if ws.exists() else None) == before


class FT4Backend(HeapBackend):
    """The FT4's responses from the friction (a BFE of 5 mJ per unit friction)."""

    def submit(self, run_dir, spec, *, binary, timeout_s, mpi):
        self.submitted += 1
        mu = spec["material"]["friction"]
        result = {
            "status": "ok",
            "reason": None,
            "run_id": run_id(spec),
            "bfe_mJ": 5.0 * mu + 0.1 * int(spec["seed"]),
            "bulk_density_g_ml": 2.8,
            "torque_curve": {f"torque_mNm_at_{10 * i}pct": 0.1 * i for i in range(1, 10)},
        }
        atomic_write_json(Path(run_dir) / RESULT, result)
        fut: Future = Future()
        fut.set_result(result)
        return fut


def test_an_eepa_powder_with_bond_numbers_predicts_its_own_ft4(tmp_path, binary):
    """Powder 1 (EEPA, a pull-off Bond number among its parameters) predicting its own FT4 test:
    every sample's Bond number becomes the SI property at the target's preset."""
    powder = EXPERIMENTS / "powder1_free_flowing"
    exp = load_experiment(powder)
    ws = tmp_path / "ws"
    ws.mkdir()
    rows = {
        p.label: [(p.low + (p.high - p.low) * f) / p.display_factor for f in (0.2, 0.5, 0.8)]
        for p in exp.space
    }
    pd.DataFrame(rows).to_csv(ws / "posterior.csv", index=False)
    p = plan(exp, exp, ws, samples=3, seed=0)
    assert p.notes == [] and p.held == {}
    result = predict(p, ws, replicates=2, binary=binary, backend=FT4Backend(), progress=False)
    assert (result.table["status"] == "ok").all() and len(result.table) == 3
    spec = json.loads((ws / "runs" / result.table["run_id"].iloc[0] / "spec.json").read_text())
    assert spec["contact_model"] == "eepa" and "pull_off_bond" not in spec["material"]
    e = result.summary["bfe_mJ"]
    # the stand-in curve's BFE (run 5f3c8812a5941ddf, its header)
    assert e["measured"] == pytest.approx(9.993693352109034)
    assert e["runs"]["std"] == pytest.approx(np.std([0.1, 0.2], ddof=1))


def test_the_prior_predictive_needs_no_posterior(tmp_path, binary):
    ws = tmp_path / "ws"
    result, backend = _run(ws, binary=binary, prior=True, samples=4, replicates=2)
    out = ws / "predict" / "quickstart_heap"
    assert sorted(p.name for p in out.iterdir()) == [
        "predictive.png",
        "prior_predictive.csv",
        "prior_predictive.json",
        "prior_replicates.csv",
    ]
    assert backend.submitted == 6 and result.ratio == {}
    # the draw is the seed's: the same four points again
    again, _ = _run(ws, binary=binary, prior=True, samples=4, replicates=2)
    assert again.table["friction"].tolist() == result.table["friction"].tolist()
