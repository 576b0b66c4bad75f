"""The posterior of ``calib posterior`` on synthetic calibrations whose answer is known.

The quickstart's four parameters, runs at random points of the box whose BFE depends on the first
parameter only and whose bulk density on the second only (plus a known scatter): the posterior must
hold the truth, pin down those two, and leave the other two (which move nothing) as wide as the box.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.calibrate.posterior import posterior
from calib.calibrate.surrogate import fit_emulator
from calib.cli import main
from calib.config.experiment import load_experiment
from calib.study import trial as trials

QUICKSTART = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"
TRUTH = np.array([0.3, -0.4, 0.0, 0.0])  # coded
BFE_NOISE, BULK_NOISE = 0.08, 0.004


def synthetic_history(path: Path, experiment, n: int = 40, seed: int = 3) -> None:
    rng = np.random.default_rng(seed)
    t = trials.targets(experiment)
    X = rng.uniform(-1, 1, size=(n, len(experiment.space)))
    bfe = t["bfe_mJ"] + 1.5 * (X[:, 0] - TRUTH[0]) + rng.normal(0, BFE_NOISE, n)
    bulk = t["bulk_density_g_ml"] + 0.08 * (X[:, 1] - TRUTH[1]) + rng.normal(0, BULK_NOISE, n)
    table = pd.DataFrame(
        {f"coded_{name}": X[:, j] for j, name in enumerate(experiment.space.names)}
    )
    table["status"] = "ok"
    table["bfe_mJ"], table["bulk_density_g_ml"] = bfe, bulk
    table.loc[5, ["status", "bfe_mJ", "bulk_density_g_ml"]] = [
        "failed",
        np.nan,
        np.nan,
    ]  # a failure is left out
    path.mkdir(parents=True, exist_ok=True)
    table.to_csv(path / "history.csv", index=False)


def test_the_emulator_separates_its_own_uncertainty_from_the_scatter():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(40, 2))
    y = 5.0 + 2.0 * X[:, 0] + rng.normal(0, 0.1, 40)
    em = fit_emulator(X, y)
    assert em.noise_std == pytest.approx(0.1, rel=0.5)
    mean, latent = em.predict(np.array([[0.2, 0.0], [0.2, 0.0]]))
    assert mean[0] == pytest.approx(5.4, abs=0.1)
    assert (
        latent[0] < em.noise_std
    )  # among the runs the emulator knows the mean better than one run
    # the hand-evaluated kernel is scikit-learn's prediction (mean, and total variance minus the
    # white noise)
    Z = rng.uniform(-1.5, 1.5, size=(25, 2))
    mean, latent = em.predict(Z)
    ref_mean, ref_std = em.gp.predict(Z, return_std=True)
    assert mean == pytest.approx(em.centre + em.scale * ref_mean, rel=1e-9, abs=1e-9)
    ref_latent = em.scale * np.sqrt(
        np.clip(ref_std**2 - em.gp.kernel_.k2.noise_level, 0, None) * em.inflation
    )
    assert latent == pytest.approx(ref_latent, rel=1e-6, abs=1e-9)
    far = em.predict(np.array([[30.0, 30.0]]))[1][0]
    assert far > 5 * latent.max()  # far from every run it knows little


def test_the_latent_variance_is_widened_until_the_left_out_runs_fit_it():
    """The factor on the latent variance makes the mean squared leave-one-out z-score 1 (each run
    left out and predicted by the GP with the same hyperparameters, refitted by brute force here);
    an emulator told too small a scatter predicts new runs better for it."""
    from sklearn.gaussian_process import GaussianProcessRegressor

    def loo_z2(em, X, y):
        z2 = []
        for i in range(len(X)):
            keep = np.arange(len(X)) != i
            gp = GaussianProcessRegressor(em.gp.kernel_, optimizer=None).fit(
                X[keep], (y[keep] - em.centre) / em.scale
            )
            mean, std = gp.predict(X[i : i + 1], return_std=True)
            noise = em.gp.kernel_.k2.noise_level
            var = (std[0] ** 2 - noise) * em.inflation + noise
            z2.append(((y[i] - em.centre) / em.scale - mean[0]) ** 2 / var)
        return float(np.mean(z2))

    gains, widened = [], 0
    for seed in range(4):
        rng = np.random.default_rng(seed)

        def runs(n, rng=rng):
            X = rng.uniform(-1, 1, size=(n, 3))
            return X, np.sin(2.5 * X[:, 0]) + 0.5 * X[:, 1] + rng.normal(0, 0.15, n)

        X, y = runs(25)
        em = fit_emulator(X, y, noise_std=0.02)
        assert em.inflation >= 1.0
        if em.inflation > 1.0:
            widened += 1
            assert loo_z2(em, X, y) == pytest.approx(1.0, abs=0.01)
        Z, yz = runs(400)
        mean, latent = em.predict(Z)
        z2 = [
            np.mean((yz - mean) ** 2 / (lat**2 + 0.15**2))
            for lat in (latent, latent / np.sqrt(em.inflation))
        ]
        gains.append(abs(np.log(z2[1])) - abs(np.log(z2[0])))
    assert widened >= 2
    assert np.sum(gains) > 0.1  # new runs' z-scores nearer 1 with the factor than without


def test_the_posterior_holds_the_truth_and_pins_down_only_what_moves(tmp_path):
    exp = load_experiment(QUICKSTART)
    ws = tmp_path / "ws"
    synthetic_history(ws, exp)
    result = posterior(exp, ws, steps=1500, burn=500, seed=1)
    s = result.summary.set_index("parameter")
    space = exp.space
    for j, p in enumerate(space):
        truth = float(space.to_physical(TRUTH[None, :])[0, j]) / p.display_factor
        assert s.loc[p.name, "low90"] <= truth <= s.loc[p.name, "high90"], (
            p.name,
            truth,
            s.loc[p.name].to_dict(),
        )
    first, second, *others = space.names
    assert s.loc[first, "width_of_range"] < 0.25 and s.loc[second, "width_of_range"] < 0.3
    assert all(s.loc[o, "width_of_range"] > 0.7 for o in others)
    assert s["identified"].tolist() == [True, True, False, False]
    assert "emulator's white-noise term" in result.noise["bfe_mJ"][1] and result.notes
    assert 0.1 < result.acceptance < 0.9
    # the posterior predictive reproduces the target within its tolerance most of the time
    pred = result.predictive.set_index("observable")
    assert (
        pred.loc["bfe_mJ", "predictive_low90"]
        < pred.loc["bfe_mJ", "target"]
        < pred.loc["bfe_mJ", "predictive_high90"]
    )


def test_replicates_set_the_noise_and_the_files_are_written(tmp_path, png):
    exp_dir = tmp_path / "exp"
    shutil.copytree(QUICKSTART, exp_dir)
    exp = load_experiment(exp_dir)
    ws = tmp_path / "ws"
    synthetic_history(ws, exp)
    (ws / "noise.json").write_text(
        json.dumps(
            {
                "observables": [
                    {"observable": "bfe_mJ", "mean": 3.0, "std": 0.3},
                    {"observable": "bulk_density_g_ml", "mean": 1.25, "std": 0.01},
                    {"observable": "torque_mNm_at_50", "mean": 0.3, "std": 0.2},
                ]
            }
        )
    )
    (ws / "calibrated.toml").write_text(
        'contact_model = "hertz_sjkr2"\n[parameters]\nfriction = 0.5\n'
    )
    assert (
        main(
            ["posterior", str(exp_dir), "--workspace", str(ws), "--steps", "1200", "--burn", "400"]
        )
        == 0
    )
    data = json.loads((ws / "posterior.json").read_text())
    assert {r["noise_from"] for r in data["predictive"]} == {"replicates (noise.json)"}
    assert [r["noise_cv"] for r in data["predictive"]] == pytest.approx([0.1, 0.008])
    assert set(data["emulators"]) == {"bfe_mJ", "bulk_density_g_ml"}
    assert all(e["variance_factor"] >= 1.0 for e in data["emulators"].values())
    samples = pd.read_csv(ws / "posterior.csv")
    assert list(samples.columns) == [p.label for p in exp.space] and len(samples) > 500
    assert (
        data["strongest_pair"]["a"] in exp.space.names
        and abs(data["strongest_pair"]["correlation"]) <= 1
    )
    # the corner (square, its size corner's), the predictive band of each of the two observables
    # against its target and tolerance (grey), the strongest pair's compensation (its median line)
    png(ws / "posterior_corner.png", None, 90)
    predictive = png(ws / "posterior_predictive.png", (4.2 * 2, 3.4), 110)
    assert predictive.share("C0", slice(0, 462)) > 1e-4  # the BFE's panel
    assert predictive.share("C0", slice(462, None)) > 1e-4  # the bulk density's
    assert predictive.share("0.85") > 0.01
    assert png(ws / "posterior_profile.png", (5.5, 3.8), 110).share("C0") > 1e-3
    # the width budget: the two unseen parameters stay wide with every source off, and the two
    # directions the observables see are the first two parameters'
    budget = data["width_budget"]
    first, second, *unseen = exp.space.names
    for name in unseen:
        assert budget["verdicts"][name].startswith("structurally unidentified")
        assert budget["widths"][name]["every source off"] > 0.8
    assert budget["widths"][first]["every source off"] < budget["widths"][first]["as is"]
    assert len(budget["directions_seen"]) == 2
    assert {d["combination"].split()[1] for d in budget["directions_seen"]} == {first, second}
    assert png(ws / "posterior_budget.png", (7.5, 1.2 + 0.9 * 4), 110).share("C0") > 1e-3
    import tomllib

    cal = tomllib.loads((ws / "calibrated.toml").read_text())
    assert cal["parameters"] == {"friction": 0.5}  # kept
    first = exp.space.names[0]
    band = cal["uncertainty"]  # the posterior's, which replaced the screening estimate
    assert band["source"] == "posterior" and band["level"] == 0.9
    lo, hi = band[first]
    assert lo < band["median"][first] < hi
    assert set(band["not_identified"]) == set(exp.space.names[2:])
    # twice: the table is replaced, not repeated (and without the budget's samplings)
    argv = ["posterior", str(exp_dir), "--workspace", str(ws), "--steps", "1200", "--burn", "400"]
    assert main([*argv, "--no-budget"]) == 0
    assert (ws / "calibrated.toml").read_text().count("[uncertainty]") == 1
    assert "width_budget" not in json.loads((ws / "posterior.json").read_text())


def test_without_a_calibration_it_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["posterior", str(QUICKSTART), "--workspace", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "history.csv" in err[0] and "calib optimise" in err[0]


def test_a_curve_whose_points_move_together_counts_once(tmp_path):
    """Nine compressibility points that scatter together (one common factor per run) carry one
    point's information: the posterior's interval is the closed form's for one observable, not a
    third of it (nine independent observables would give that)."""
    exp = load_experiment(
        Path(__file__).resolve().parents[2] / "experiments" / "quickstart_compressibility"
    )
    t = trials.targets(exp)
    points = [k for k in t if k.startswith("compressibility_pct_at_")]
    assert len(points) == 9
    rng = np.random.default_rng(5)
    n, slope, scatter = 40, 0.5, 0.05
    X = rng.uniform(-1, 1, size=(n, len(exp.space)))
    common = rng.normal(0, scatter, n)
    table = pd.DataFrame({f"coded_{name}": X[:, j] for j, name in enumerate(exp.space.names)})
    table["status"] = "ok"
    for j, name in enumerate(points):
        shape = (
            1 + 0.02 * j * X[:, 1]
        )  # a little of the curve's shape moves with the second parameter
        table[name] = (
            t[name]
            * np.exp(slope * (X[:, 0] - TRUTH[0]) + common + rng.normal(0, 0.002, n))
            * shape
        )
    ws = tmp_path / "ws"
    ws.mkdir()
    table.to_csv(ws / "history.csv", index=False)
    result = posterior(exp, ws, steps=2000, burn=500, seed=2)
    assert (
        result.curves
        and result.curves[0]["points"] == points
        and result.curves[0]["components"] <= 3
    )
    s = result.summary.set_index("parameter")
    first = exp.space.names[0]
    # one observable of log-scatter sqrt(2) x 0.05 (the target is itself a twin run) and slope 0.5
    # per
    # coded unit: a 90 % interval of 2 x 1.645 x 0.141 coded units, 0.23 of the range
    assert 0.19 < s.loc[first, "width_of_range"] < 0.30, s.loc[
        first
    ].to_dict()  # nine independent points: 0.15
    truth = float(exp.space.to_physical(TRUTH[None, :])[0, 0])
    assert s.loc[first, "low90"] <= truth <= s.loc[first, "high90"]
    pred = result.predictive.set_index("observable")
    assert list(pred.index) == points  # the predictive is per point, rebuilt from the components
    assert (pred["predictive_low90"] < pred["target"]).all() and (
        pred["target"] < pred["predictive_high90"]
    ).all()
    # each point's scatter, from its components' (no replicates here: their fitted white noise): the
    # 5 %
    assert pred["noise_cv"].between(0.03, 0.08).all(), pred["noise_cv"].tolist()


def _curve_history(
    ws: Path, exp, t: dict, points: list[str], target_shape: np.ndarray, zero_run: bool
) -> None:
    """Forty runs whose nine points move with the first parameter; their shape is the target's
    divided by ``target_shape`` (ones: the target is a shape the runs span)."""
    rng = np.random.default_rng(6)
    X = rng.uniform(-1, 1, size=(40, len(exp.space)))
    table = pd.DataFrame({f"coded_{name}": X[:, j] for j, name in enumerate(exp.space.names)})
    table["status"] = "ok"
    common = rng.normal(0, 0.05, len(X))
    for j, name in enumerate(points):
        table[name] = (
            t[name]
            / target_shape[j]
            * np.exp(0.5 * (X[:, 0] - TRUTH[0]) + common + rng.normal(0, 0.002, len(X)))
        )
    if zero_run:
        table.loc[3, points[0]] = 0.0  # a bed that did not move at the first step
    ws.mkdir()
    table.to_csv(ws / "history.csv", index=False)


def test_a_measured_curve_outside_the_runs_shapes_and_a_dropped_run_are_said(tmp_path):
    exp = load_experiment(
        Path(__file__).resolve().parents[2] / "experiments" / "quickstart_compressibility"
    )
    t = trials.targets(exp)
    points = [k for k in t if k.startswith("compressibility_pct_at_")]
    plain = tmp_path / "plain"
    _curve_history(plain, exp, t, points, np.ones(len(points)), zero_run=False)
    notes = " ".join(posterior(exp, plain, steps=600, burn=200, seed=2).notes)
    assert "departs from the shapes" not in notes and "left out of" not in notes
    # the measured curve zig-zags by +-40 % about every shape the runs take (beyond its 25 %
    # tolerance)
    zigzag = tmp_path / "zigzag"
    _curve_history(
        zigzag, exp, t, points, np.exp(0.34 * (-1.0) ** np.arange(len(points))), zero_run=True
    )
    result = posterior(exp, zigzag, steps=600, burn=200, seed=2)
    notes = " ".join(result.notes)
    assert "the measured compressibility curve departs from the shapes the runs span" in notes, (
        notes
    )
    assert "1 finished run(s) left out of the compressibility curve" in notes, notes
    assert result.curves[0]["runs_dropped"] == 1 and result.curves[0]["target_outside_rms"] > 0.3


def test_the_given_uncertainty_is_the_targets_own_in_the_likelihood(tmp_path):
    # the quickstart as a measurement (not a twin) with a stated BFE uncertainty: the BFE term's
    # target noise is the one given, the bulk density's the FT4 default, each counted once
    exp_dir = tmp_path / "exp"
    shutil.copytree(QUICKSTART, exp_dir)
    toml = exp_dir / "experiment.toml"
    text = toml.read_text()
    start = text.index("source = ")
    end = text.index("\n", start)
    text = text[:start] + 'source = "FT4 export"' + text[end:]
    toml.write_text(text + "\n[measured.uncertainty]\nbfe_mJ = 0.07\n")
    ws = tmp_path / "ws"
    synthetic_history(ws, load_experiment(exp_dir))
    result = posterior(load_experiment(exp_dir), ws, steps=600, burn=200)
    bfe, bulk = result.terms["bfe_mJ"], result.terms["bulk_density_g_ml"]
    assert (bfe.target_noise, bfe.target_noise_from) == (0.07, "[measured.uncertainty]")
    assert bulk.target_noise == pytest.approx(0.01) and not bulk.simulated
    assert bfe.variance == pytest.approx(bfe.noise**2 + 0.07**2)
    # the twin as shipped: one simulation, its own scatter the runs'
    result = posterior(load_experiment(QUICKSTART), ws, steps=600, burn=200)
    for term in result.terms.values():
        assert term.simulated and term.target_noise == term.noise


def test_a_curves_points_uncertainty_is_projected_on_its_components(tmp_path):
    # every point at the same CV: the components are orthonormal, so each carries that CV
    exp_dir = tmp_path / "exp"
    shutil.copytree(QUICKSTART.parent / "quickstart_compressibility", exp_dir)
    toml = exp_dir / "experiment.toml"
    toml.write_text(
        toml.read_text().replace(
            "[targets]", '[measured.uncertainty]\n"compressibility_pct_at_*" = 0.03\n\n[targets]', 1
        )
    )
    exp = load_experiment(exp_dir)
    names = exp.response_names
    rng = np.random.default_rng(0)
    ws = tmp_path / "ws"
    ws.mkdir()
    X = rng.uniform(-1, 1, size=(30, len(exp.space)))
    t = trials.targets(exp)
    table = pd.DataFrame({f"coded_{n}": X[:, j] for j, n in enumerate(exp.space.names)})
    table["status"] = "ok"
    for j, n in enumerate(names):
        table[n] = t[n] * np.exp(0.3 * X[:, 0] + 0.05 * j * X[:, 1])
    table.to_csv(ws / "history.csv", index=False)
    result = posterior(exp, ws, steps=600, burn=200)
    components = [term for name, term in result.terms.items() if "component" in name]
    assert components
    for term in components:
        assert term.target_noise == pytest.approx(0.03, rel=1e-6)
        assert term.target_noise_from == "[measured.uncertainty]"


@pytest.mark.parametrize("mode", ["common", "per-trial"])
def test_each_noise_is_counted_once_in_each_seed_mode(tmp_path, mode):
    """A log-linear model, log BFE = log t + x0 - x0*, log rho = log r + 0.5 (x1 - x1*), scatter
    sigma (log units) measured by replicates, a twin target (one draw: its own scatter sigma).
    Common seeds: every run carries the one realisation's offset, and the likelihood counts the
    runs' sigma and the target's (2 sigma^2). Per-trial seeds: the runs scatter independently,
    the emulator averages them (its latent variance holds what is left), and only the target's
    sigma^2 is added. Either way the 90 % width of x0 is 1.645 sqrt(latent^2 + counted) / slope."""
    exp_dir = tmp_path / "exp"
    shutil.copytree(QUICKSTART, exp_dir)
    toml = exp_dir / "experiment.toml"
    toml.write_text(toml.read_text() + f'\n[calibration]\nseeds = "{mode}"\n')
    exp = load_experiment(exp_dir)
    t = trials.targets(exp)
    sigma, n = 0.05, 160
    rng = np.random.default_rng(11)
    X = rng.uniform(-1, 1, size=(n, 4))
    jitter = rng.normal(0, sigma, (n, 2)) if mode == "per-trial" else np.full((n, 2), 0.03)
    slopes = np.array([1.0, 0.5])
    logs = np.log([t["bfe_mJ"], t["bulk_density_g_ml"]]) + slopes * (X[:, :2] - TRUTH[:2]) + jitter
    table = pd.DataFrame({f"coded_{name}": X[:, j] for j, name in enumerate(exp.space.names)})
    table["status"] = "ok"
    table["bfe_mJ"], table["bulk_density_g_ml"] = np.exp(logs[:, 0]), np.exp(logs[:, 1])
    ws = tmp_path / "ws"
    ws.mkdir()
    table.to_csv(ws / "history.csv", index=False)
    (ws / "noise.json").write_text(
        json.dumps(
            {
                "observables": [
                    {"observable": "bfe_mJ", "mean": 1.0, "std": sigma},
                    {"observable": "bulk_density_g_ml", "mean": 1.0, "std": sigma},
                ]
            }
        )
    )
    result = posterior(exp, ws, steps=4000, burn=1000)
    counted = (2 if mode == "common" else 1) * sigma**2
    s = result.summary.set_index("parameter")
    for j, name in enumerate(["bfe_mJ", "bulk_density_g_ml"]):
        _, latent = result.emulators[name].predict(TRUTH[None, :])
        expected = 1.6449 * np.sqrt(latent[0] ** 2 + counted) / slopes[j]
        width = s.loc[exp.space.names[j], "width_of_range"]
        assert width == pytest.approx(expected, rel=0.15), (name, width, expected, latent[0])
        assert result.terms[name].runs_counted == (mode == "common")
