"""calib noise: the statistics of replicates (a fake backend that answers by seed) and the point."""

from __future__ import annotations

import json
import math
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.config.experiment import load_experiment
from calib.errors import CalibError
from calib.runs.spec import run_id
from calib.runs.workspace import RESULT, atomic_write_json
from calib.study.noise import failure_rate, noise_study, point_at

QUICKSTART = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"
BFE = {1: 10.0, 2: 11.0, 3: 12.0}  # by insertion seed
RHO = {1: 1.30, 2: 1.32, 3: 1.28}


class SeedBackend:
    jobs = 1

    def __init__(self, fail_seed: int | None = None):
        self.fail_seed = fail_seed
        self.values = []

    def submit(self, run_dir, spec, *, binary, timeout_s, mpi):
        seed = spec["seed"]
        self.values.append(spec["material"])
        torque = {f"torque_mNm_at_{p}pct": 1.0 + 0.1 * seed for p in range(10, 100, 10)}
        result = {
            "status": "ok",
            "reason": None,
            "run_id": run_id(spec),
            "bfe_mJ": BFE[seed],
            "bulk_density_g_ml": RHO[seed],
            "torque_curve": torque,
        }
        if seed == self.fail_seed:
            result = {
                "status": "failed",
                "reason": "1 particles were lost during the descent",
                "run_id": run_id(spec),
            }
        atomic_write_json(Path(run_dir) / RESULT, result)
        fut: Future = Future()
        fut.set_result(result)
        return fut

    def cancel(self):
        pass

    def close(self):
        pass


def test_scatter_and_pair_errors_of_three_replicates(tmp_path, binary):
    exp = load_experiment(QUICKSTART)
    tol = {"bfe": 0.15, "bulk_density": 0.02, "torque_nrmse": 0.6}
    rep = noise_study(
        exp,
        tmp_path / "ws",
        exp.values_at(),
        "centre",
        seeds=3,
        binary=binary,
        tolerances=tol,
        backend=SeedBackend(),
        progress=False,
    )
    assert rep.seeds == [1, 2, 3] and not rep.failed
    t = rep.table.set_index("observable")
    assert t.loc["bfe_mJ", "mean"] == pytest.approx(11.0)
    assert t.loc["bfe_mJ", "std"] == pytest.approx(1.0)
    assert t.loc["bfe_mJ", "cv_pct"] == pytest.approx(100 / 11)
    assert t.loc["bulk_density_g_ml", "std"] == pytest.approx(0.02)
    assert (
        t.loc["bulk_density_g_ml", "unit"] == "g/mL"
        and t.loc["torque_mNm_at_50pct", "unit"] == "mN m"
    )
    # the six ordered pairs of BFE: |a - b| / b
    bfe_pairs = sorted(abs(a - b) / b for a in BFE.values() for b in BFE.values() if a != b)
    e = rep.pair_errors.set_index("error")
    assert e.loc["bfe_error", "median"] == pytest.approx(np.median(bfe_pairs))
    assert e.loc["bfe_error", "p90"] == pytest.approx(np.percentile(bfe_pairs, 90))
    rho_pairs = [abs(a - b) / b for a in RHO.values() for b in RHO.values() if a != b]
    torque = {s: 1.0 + 0.1 * s for s in (1, 2, 3)}
    torque_pairs = [
        abs(torque[a] - torque[b]) / torque[b] for a in torque for b in torque if a != b
    ]
    meets = [
        b <= 0.15 and r <= 0.02 and q <= 0.6
        for b, r, q in zip(
            [abs(BFE[a] - BFE[b]) / BFE[b] for a in BFE for b in BFE if a != b],
            rho_pairs,
            torque_pairs,
            strict=True,
        )
    ]
    assert rep.pairs_meeting == pytest.approx(np.mean(meets))
    written = pd.read_csv(tmp_path / "ws" / "noise.csv")
    assert list(written["observable"])[:2] == ["bfe_mJ", "bulk_density_g_ml"]
    saved = json.loads((tmp_path / "ws" / "noise.json").read_text())
    assert (
        saved["seeds"] == [1, 2, 3]
        and saved["run_ids"] == rep.run_ids
        and len(set(rep.run_ids)) == 3
    )


def test_a_failed_replicate_is_listed_and_not_counted(tmp_path, binary):
    exp = load_experiment(QUICKSTART)
    rep = noise_study(
        exp,
        tmp_path / "ws",
        exp.values_at(),
        "centre",
        seeds=3,
        binary=binary,
        tolerances={"bfe": 0.25, "bulk_density": 0.02, "torque_nrmse": 0.6},
        backend=SeedBackend(fail_seed=2),
        progress=False,
    )
    assert rep.failed == [(2, "1 particles were lost during the descent")]
    t = rep.table.set_index("observable")
    assert t.loc["bfe_mJ", "replicates"] == 2 and t.loc["bfe_mJ", "mean"] == pytest.approx(11.0)
    assert t.loc["bfe_mJ", "std"] == pytest.approx(math.sqrt(2))
    rate, low, high = rep.failure_rate
    assert rate == pytest.approx(1 / 3) and 0 < low < 1 / 3 < high < 1
    saved = json.loads((tmp_path / "ws" / "noise.json").read_text())
    assert saved["failure_rate"] == pytest.approx({"rate": rate, "low_90": low, "high_90": high})
    assert saved["failed"] == [{"seed": 2, "reason": "1 particles were lost during the descent"}]


def test_the_failure_rate_interval_is_the_exact_binomial_one():
    # no failure in n runs: the upper bound p solves (1 - p)^n = 0.05 (one side of a 90 % interval)
    assert failure_rate(0, 8) == pytest.approx((0.0, 0.0, 1 - 0.05 ** (1 / 8)))
    # all failed: the mirror image
    assert failure_rate(8, 8) == pytest.approx((1.0, 0.05 ** (1 / 8), 1.0))
    # one in four: P(X >= 1 | p_low) = 0.05 and P(X <= 1 | p_high) = 0.05
    _, low, high = failure_rate(1, 4)
    assert 1 - (1 - low) ** 4 == pytest.approx(0.05)
    assert (1 - high) ** 4 + 4 * high * (1 - high) ** 3 == pytest.approx(0.05)


def test_the_point(tmp_path):
    exp = load_experiment(QUICKSTART)
    values, where = point_at(exp, [])
    assert values == exp.values_at() and "centre" in where
    truth, where = point_at(exp, ["truth"])
    assert truth["cohesion_energy_density"] == pytest.approx(15e3) and where.endswith("truth.toml")
    given, _ = point_at(exp, ["friction=0.7"])
    assert given["friction"] == 0.7 and given["friction_wall"] == exp.values_at()["friction_wall"]
    with pytest.raises(CalibError, match="no calibrated.toml here"):
        point_at(exp, ["best"], tmp_path)
    with pytest.raises(CalibError, match="unknown point 'middle'"):
        point_at(exp, ["middle"])
    with pytest.raises(CalibError, match="give one of"):
        point_at(exp, ["truth", "friction=0.3"])


def test_measurements_sharing_a_run_are_summarised_once():
    """Two beds of quickstart_two_beds ask for the same physics: each replicate is one run whose
    result both measurements read, so the printout shows each observable once."""
    from calib.config.experiment import load_experiment
    from calib.study.noise import summarise

    exp = load_experiment(
        Path(__file__).resolve().parents[2] / "experiments" / "quickstart_two_beds"
    )
    torque = {f"torque_mNm_at_{p}pct": 0.3 for p in range(10, 100, 10)}
    results = []
    for k, bfe in enumerate([2.0, 2.5, 3.1]):
        r = {
            "status": "ok",
            "run_id": f"r{k}",
            "bfe_mJ": bfe,
            "bulk_density_g_ml": 1.27 + 0.01 * k,
            "torque_curve": torque,
        }
        results.append([r, r])
    table, errors, meets, failed = summarise(exp, results, [1, 2, 3], exp.tolerances)
    shown = table[~table["repeat"]]
    assert "bed_a.bfe_mJ" in set(shown["observable"]) and "bed_b.bfe_mJ" not in set(
        shown["observable"]
    )
    assert len(shown) == 11 and (~errors["repeat"]).sum() == 3
    # every measurement keeps its own rows: the posterior reads each one's noise by its name
    assert len(table) == 22 and len(errors) == 6
    rows = table.set_index("observable")
    assert (
        rows.loc["bed_a.bfe_mJ", "mean"]
        == pytest.approx(2.5333333)
        == rows.loc["bed_b.bfe_mJ", "mean"]
    )
    assert not failed
