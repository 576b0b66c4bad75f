"""calib plan: the linearised expected widths from a screening study, against their closed form."""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest
from rich.console import Console

from calib.calibrate.plan import make_plan
from calib.cli import main
from calib.config.experiment import load_experiment
from calib.study.screening import run_plackett_burman

SIGMA = 0.05  # the replicates' coefficient of variation of both observables


def screened(tmp_path, quickstart, binary, fake_backend, name="exp"):
    shutil.copytree(quickstart, tmp_path / name)
    exp = load_experiment(tmp_path / name)
    ws = tmp_path / f"ws-{name}"
    run_plackett_burman(
        exp,
        ws,
        binary=binary,
        backend=fake_backend(exp, [0.2, -0.1, 0.0, 0.3]),
        console=Console(file=io.StringIO()),
    )
    (ws / "noise.json").write_text(
        json.dumps(
            {
                "observables": [
                    {"observable": "bfe_mJ", "mean": 1.0, "std": SIGMA},
                    {"observable": "bulk_density_g_ml", "mean": 1.0, "std": SIGMA},
                ]
            }
        )
    )
    return exp, ws


def test_the_expected_widths_are_the_closed_form_of_the_screenings_sensitivities(
    tmp_path, quickstart, binary, fake_backend
):
    exp, ws = screened(tmp_path, quickstart, binary, fake_backend)
    from calib.runs.liggghts import build_id

    plan = make_plan(exp, ws, build_id(binary), n_trials=20, pinned=0.3)
    # the fake runs: log BFE = const + 1.2 x0 + 0.8 x1 + 0.3 x2 + 0.6 x3 exactly, and the bulk
    # density 1 + 0.02 d0 + 0.03 d2 - 0.04 d3 (nearly linear in its logarithm)
    bfe = next(t for t in plan.terms if t.label == "bfe_mJ")
    assert bfe.sensitivity == pytest.approx([1.2, 0.8, 0.3, 0.6], rel=1e-6)
    assert (bfe.scatter, bfe.scatter_from) == (SIGMA, "replicates (noise.json)")
    assert bfe.target == SIGMA  # a twin target: one draw, its scatter the runs'
    rho = next(t for t in plan.terms if t.label == "bulk_density_g_ml")
    # closed form: information c c^T / (sigma^2 (1 + p / n) + sigma^2) summed, plus 3 I
    var = SIGMA**2 * (1 + 5 / 20) + SIGMA**2
    info = sum(np.outer(t.sensitivity, t.sensitivity) for t in (bfe, rho)) / var
    expected = 1.6449 * np.sqrt(np.diag(np.linalg.inv(info + 3 * np.eye(4))))
    alone = plan.widths[plan.measurements[0]].to_numpy()
    assert alone == pytest.approx(expected, rel=1e-9)
    # with many trials the emulator's share goes: narrower, never wider
    assert all(plan.widths["all, n=inf"] <= plan.widths["all"] + 1e-12)
    # the largest sensitivity over the scatter, per parameter: the BFE's 1.2 / 0.05 for friction
    assert plan.signal.iloc[0, 0] == pytest.approx(1.2 / SIGMA, rel=1e-6)
    # global Sobol' indices over the BFE's emulator of its 12 runs: a linear log BFE on the
    # uniform box has first-order indices c_j^2 / sum c^2 and no interaction (total = first)
    c2 = np.array([1.2, 0.8, 0.3, 0.6]) ** 2
    assert bfe.sobol_first == pytest.approx(c2 / c2.sum(), abs=0.05)
    assert bfe.sobol_total == pytest.approx(bfe.sobol_first, abs=0.05)
    # the bulk density's mean varies across the box by sqrt((0.02^2 + 0.03^2 + 0.04^2) / 3) =
    # 0.031, under what a fit of 12 runs errs at 5 % scatter (0.05 sqrt(5 / 12) = 0.032): none
    assert np.isnan(rho.sobol_first).all() and np.isnan(rho.sobol_total).all()
    # one measurement: the cheapest set that pins a parameter is it, where its width is below 30 %
    for name, best in plan.cheapest.items():
        j = exp.space.names.index(name)
        assert (best is not None) == (expected[j] < 0.3)


def test_a_workspace_without_a_screening_or_of_another_experiment_is_one_line(
    tmp_path, quickstart, binary, fake_backend, capsys
):
    exp, ws = screened(tmp_path, quickstart, binary, fake_backend)
    argv = ["plan", str(tmp_path / "exp"), "--liggghts", binary]
    assert main([*argv, "--workspace", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "calib run plackett-burman" in err[0], err
    # another experiment (a narrower box): its design's runs are not these
    other = tmp_path / "other"
    shutil.copytree(quickstart, other)
    toml = other / "experiment.toml"
    toml.write_text(toml.read_text().replace("high = 0.8", "high = 0.7", 1))
    assert main(["plan", str(other), "--liggghts", binary, "--workspace", str(ws)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not of" in err[0], err
    assert main([*argv, "--workspace", str(ws)]) == 0
    out = capsys.readouterr().out
    assert "expected 90 % width" in out and "friction" in out
