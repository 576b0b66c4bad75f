"""The width budget (calib.calibrate.budget): each source of a band's width switched off in turn,
checked against the closed-form widths of a linear model."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from calib.calibrate.budget import FLOOR, fisher, seen_directions, verdicts, width_budget
from calib.calibrate.posterior import PosteriorResult, Term, sample
from calib.calibrate.surrogate import fit_emulator

NAMES = ["a", "b", "c"]
SLOPE_A, SLOPE_B = 2.0, 1.0  # each term's log per coded unit
RUNS = 0.1  # the runs' scatter (log units)
Z90 = 1.6449  # a normal's 90 % half-width over its standard deviation


def linear_result(simulated: bool, steps: int = 3000) -> PosteriorResult:
    """A posterior over three coded parameters of two terms, log A = 2 a and log B = b (c moves
    nothing), measured at 0, each emulated from 40 exact runs: the emulators are all but exact."""
    rng = np.random.default_rng(5)
    X = rng.uniform(-1, 1, size=(40, 3))
    own = RUNS if simulated else 0.0  # a simulated target is one draw: the runs' scatter
    terms = {
        t: Term(fit_emulator(X, slope * X[:, j], 0, 1e-4), 0.0, RUNS, "given", simulated, own)
        for j, (t, slope) in enumerate((("A", SLOPE_A), ("B", SLOPE_B)))
    }
    chain, acceptance, tau = sample(
        {t: term.emulator for t, term in terms.items()},
        {t: 0.0 for t in terms},
        {t: RUNS for t in terms},
        {t: own for t in terms},
        3,
        steps=steps,
        burn=min(500, steps // 2),
    )
    empty = pd.DataFrame()
    return PosteriorResult(
        NAMES,
        chain,
        empty,
        empty,
        empty,
        {},
        acceptance,
        tau,
        emulators={t: term.emulator for t, term in terms.items()},
        terms=terms,
    )


def test_each_source_switched_off_gives_the_closed_form_width():
    # a simulated target: the likelihood's variance is the runs' scatter twice (the run and the
    # target, each one draw), so switching off either halves it; every source off leaves the floor
    budget = width_budget(linear_result(simulated=True), steps=3000, burn=500)
    w = budget.widths
    both, one = np.sqrt(2) * RUNS, RUNS
    for name, slope in (("a", SLOPE_A), ("b", SLOPE_B)):
        assert w.loc[name, "as is"] == pytest.approx(Z90 * both / slope, rel=0.12)
        assert w.loc[name, "target exact"] == pytest.approx(Z90 * one / slope, rel=0.12)
        assert w.loc[name, "runs without scatter"] == pytest.approx(Z90 * one / slope, rel=0.12)
        assert w.loc[name, "emulators exact"] == pytest.approx(w.loc[name, "as is"], rel=0.12)
        assert w.loc[name, "every source off"] == pytest.approx(Z90 * FLOOR / slope, rel=0.25)
        # the linearised width with the prior's precision, 1.645 / sqrt(slope^2 / var + 3)
        assert w.loc[name, "linearised"] == pytest.approx(
            Z90 / np.sqrt(slope**2 / both**2 + 3), rel=0.05
        )
    # c moves nothing: the prior's 90 % (0.9 of the range) in every case
    assert w.loc["c"].drop("linearised").to_numpy() == pytest.approx(0.9, abs=0.05)
    assert "structurally unidentified" in budget.verdicts["c"]
    assert budget.verdicts["a"].startswith("identified")
    # two terms see two directions, a's and b's, and c is in neither
    assert budget.seen == 2
    assert [set(d["combination"].split()[1::2]) for d in budget.directions] == [{"a"}, {"b"}]
    assert budget.directions[0]["width_over_prior"] == pytest.approx(
        np.sqrt(3 / (SLOPE_A**2 / both**2 + 3)), rel=0.05
    )


def test_a_measured_target_is_counted_once_and_has_no_scatter_to_switch_off():
    result = linear_result(simulated=False)
    w = width_budget(result, steps=1500, burn=500).widths
    assert w.loc["a", "as is"] == pytest.approx(Z90 * RUNS / SLOPE_A, rel=0.12)
    assert w.loc["a", "target exact"] == pytest.approx(w.loc["a", "as is"], rel=0.12)
    assert w.loc["a", "runs without scatter"] < 0.5 * w.loc["a", "as is"]


def test_the_information_matrix_is_the_sensitivities_over_the_noise():
    result = linear_result(simulated=False, steps=300)
    info = fisher(result, np.zeros(3))
    expected = np.diag([SLOPE_A**2, SLOPE_B**2, 0.0]) / RUNS**2
    assert info == pytest.approx(expected, rel=0.02, abs=0.5)
    # a direction below the prior's precision is not seen: here c, and b once its noise is large
    assert len(seen_directions(info, NAMES)) == 2
    assert len(seen_directions(np.diag([400.0, 2.0, 0.0]), NAMES)) == 1


def test_the_verdict_names_the_source_that_narrows_the_band_most():
    cases = ["as is", "emulators exact", "target exact", "runs without scatter"]
    w = pd.DataFrame(
        [[0.8, 0.3, 0.75, 0.75, 0.2], [0.85, 0.8, 0.82, 0.8, 0.3], [0.3, 0.3, 0.3, 0.3, 0.3]],
        index=["x", "y", "z"],
        columns=[*cases, "every source off"],
    )
    v = verdicts(w)
    assert v["x"].startswith("limited most by the emulators")
    assert v["y"].startswith("limited by the sources together")
    assert v["z"].startswith("identified")
