"""The loop's verdict on many rows of predicted responses at once is each row's own score."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from calib.calibrate.objective import verdict
from calib.config.experiment import load_experiment
from calib.study import trial as trials

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
SHIPPED = [
    "quickstart",
    "quickstart_two_beds",
    "quickstart_cycle",
    "quickstart_heap",
    "quickstart_compressibility",
    "quickstart_shear_cell",
]


@pytest.mark.parametrize("name", SHIPPED)
def test_the_verdict_of_a_table_is_each_rows_score(name):
    exp = load_experiment(EXPERIMENTS / name)
    targets, tol = trials.targets(exp), exp.tolerances
    names = [n for n in exp.response_names if n in targets]
    rng = np.random.default_rng(3)
    # responses about the targets, some near enough to meet them, one response missing in some rows
    spread = np.where(np.arange(200) % 2, 0.15, 0.003)[:, None]
    Y = np.array([targets[n] for n in names]) * np.exp(spread * rng.normal(0, 1, (200, len(names))))
    Y[::7, 0] = np.nan
    got = verdict(exp, names, targets, tol)(Y)
    # an error whose target exists must be computable; the others (no target) do not count
    at_targets = trials.errors(
        exp, {n: targets.get(n, math.nan) for n in exp.response_names}, targets
    )
    targeted = [e for e, v in at_targets.items() if not math.isnan(v)]
    want = []
    for y in Y:
        row = {**dict.fromkeys(exp.response_names, math.nan), **dict(zip(names, y, strict=True))}
        errs = trials.errors(exp, row, targets)
        unknown = any(math.isnan(errs[e]) for e in targeted)
        want.append(math.inf if unknown else trials.score(exp, errs, tol))
    np.testing.assert_array_equal(got, np.array(want))
    assert np.isinf(got[::7]).all() and (got <= 1).any() and (got[np.isfinite(got)] > 1).any()
