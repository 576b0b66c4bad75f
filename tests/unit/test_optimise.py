"""Pure parts of the calibration loop: errors, score, proposals, identifiability."""

import math

import numpy as np
import pytest

from calib.calibrate.proposals import (
    Residuals,
    candidates,
    fill_points,
    identifiability,
    propose,
    propose_surrogate,
)
from calib.calibrate.surrogate import Surrogate
from calib.config.experiment import load_experiment
from calib.doe.designs import plackett_burman
from calib.doe.response import LinearResponseModel
from calib.resources import data_dir
from calib.rigs.ft4.rig import RIG
from calib.study import trial as trials

errors = RIG.errors
QUICKSTART = load_experiment(data_dir("experiments") / "quickstart")


def score(errs, tol):
    return trials.score(QUICKSTART, errs, tol)


def residuals(targets, tol, model):
    return Residuals.build(RIG.residual_terms(targets, tol, model.response_names_), model)


TOL = {"bfe": 0.05, "bulk_density": 0.02, "torque_nrmse": 0.10}


def test_errors_and_score_closed_form():
    targets = {
        "bfe_mJ": 10.0,
        "bulk_density_g_ml": 1.0,
        "torque_mNm_at_10pct": 1.0,
        "torque_mNm_at_20pct": 3.0,
    }
    run = {
        "bfe_mJ": 11.0,
        "bulk_density_g_ml": 0.99,
        "torque_mNm_at_10pct": 2.0,
        "torque_mNm_at_20pct": 3.0,
    }
    e = errors(run, targets)
    assert e["bfe_error"] == pytest.approx(0.1)
    assert e["bulk_density_error"] == pytest.approx(0.01)
    assert e["torque_nrmse"] == pytest.approx(math.sqrt(0.5) / math.sqrt(5.0))
    assert score(e, TOL) == pytest.approx(max(0.1 / 0.05, 0.01 / 0.02, e["torque_nrmse"] / 0.10))
    # a target that is absent does not count; a run with none scores inf
    assert math.isnan(errors(run, {"bfe_mJ": 10.0})["torque_nrmse"])
    assert score(errors({}, {}), TOL) == math.inf


def linear_truth(x):
    return np.column_stack([5 + 2 * x[:, 0] - x[:, 1], 1.2 - 0.1 * x[:, 2], 0.5 + 0.2 * x[:, 0]])


NAMES = ["bfe_mJ", "bulk_density_g_ml", "torque_mNm_at_50pct"]


def test_propose_finds_the_point_of_a_linear_world():
    X = plackett_burman(3, smallest=True).factors.astype(float)
    model = LinearResponseModel().fit(X, linear_truth(X))
    model.response_names_ = NAMES
    truth = np.array([[0.3, -0.2, 0.5]])
    t = dict(zip(NAMES, linear_truth(truth)[0], strict=True))
    res = residuals(t, TOL, model)
    x = propose(model, res, np.zeros(3), 1.0, 1, X, np.random.default_rng(0))[0]
    np.testing.assert_allclose(linear_truth(x[None, :]), linear_truth(truth), atol=1e-6)


def test_surrogate_proposal_approaches_a_curved_optimum():
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, size=(20, 2))

    def f(x):  # a threshold in x1, like cohesion on the bulk density
        return np.column_stack([1.3 - 0.3 / (1 + np.exp(-6 * (x[:, 1] - 0.3))), 2 + x[:, 0]])

    s = Surrogate(0).fit(X, f(X), ["bulk_density_g_ml", "bfe_mJ"])
    target = {"bulk_density_g_ml": float(f(np.array([[0.0, 0.6]]))[0, 0]), "bfe_mJ": 2.0}
    pts = propose_surrogate(s, target, {"bulk_density_g_ml": 0.02, "bfe_mJ": 0.1}, 2, X, rng)
    assert pts.shape == (2, 2) and np.linalg.norm(pts[0] - pts[1]) > 0.05
    got = f(pts[:1])[0]
    assert abs(got[0] - target["bulk_density_g_ml"]) < 0.03 and abs(got[1] - 2.0) < 0.15


def test_the_surrogate_predicts_what_scikit_learn_predicts():
    """The numpy evaluation of the fitted kernels is scikit-learn's predict, mean and std, with a
    response that has a missing run (its own training set) and one on another scale."""
    rng = np.random.default_rng(4)
    X = rng.uniform(-1, 1, size=(15, 3))
    Y = np.column_stack(
        [
            100 + 30 * np.sin(2 * X[:, 0]) + 5 * X[:, 1] + rng.normal(0, 1, 15),
            1.2 - 0.1 * X[:, 2] ** 2,
        ]
    )
    Y[4, 1] = np.nan
    s = Surrogate(0, widen=False).fit(X, Y, ["bfe_mJ", "bulk_density_g_ml"])
    new = rng.uniform(-1, 1, size=(40, 3))
    mean, std = s.predict_std(new, ["bfe_mJ", "bulk_density_g_ml"])
    np.testing.assert_array_equal(s.predict(new, ["bfe_mJ", "bulk_density_g_ml"]), mean)
    for j, name in enumerate(["bfe_mJ", "bulk_density_g_ml"]):
        em = s.models_[name]
        m, sd = em.gp.predict(new, return_std=True)  # scikit-learn's, in standardised units
        np.testing.assert_allclose(mean[:, j], em.centre + em.scale * m, rtol=1e-10)
        np.testing.assert_allclose(std[:, j], em.scale * sd, rtol=1e-8, atol=1e-12)
    assert len(s.models_["bulk_density_g_ml"].gp.X_train_) == 14
    # both kernels of the family are the fast path's: the smooth one alone and with a linear trend
    trends = {hasattr(s.models_[n].gp.kernel_.k1.k1, "k1") for n in s.models_}
    for trend in (False, True):
        X2 = rng.uniform(-1, 1, size=(12, 2))
        y2 = 3 * X2[:, 0] + (0 if trend else 2 * np.sin(4 * X2[:, 1]))
        em = Surrogate(0, widen=False).fit(X2, y2[:, None], ["y"]).models_["y"]
        trends.add(hasattr(em.gp.kernel_.k1.k1, "k1"))
        m, sd = em.gp.predict(new[:, :2], return_std=True)
        mine, run = em.predict_run(new[:, :2])
        np.testing.assert_allclose(mine, em.centre + em.scale * m, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(run, em.scale * sd, rtol=1e-8, atol=1e-12)
    assert trends == {False, True}


def test_the_surrogate_takes_the_measured_scatter_and_widens_its_own_uncertainty():
    """With a response's run-to-run scatter given (calib noise's replicates), its white noise is
    that scatter, not fitted (six runs fit it to its lower bound, and a new run then looks exactly
    predictable); the latent variance is widened by the leave-one-out factor, the mean untouched."""
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, size=(6, 4))
    y = 3.0 + 1.5 * np.sin(2 * X[:, 0]) + X[:, 1] + rng.normal(0, 0.3, 6)
    new = rng.uniform(-1, 1, size=(50, 4))
    fitted = Surrogate(0).fit(X, y[:, None], ["bfe_mJ"])
    measured = Surrogate(0, noise={"bfe_mJ": 0.3}).fit(X, y[:, None], ["bfe_mJ"])
    assert fitted.models_["bfe_mJ"].noise_std ** 2 < 0.01 * 0.3**2
    assert measured.models_["bfe_mJ"].noise_std ** 2 == pytest.approx(0.09)
    _, std = measured.predict_std(new, ["bfe_mJ"])
    assert std.min() >= 0.3 * (1 - 1e-9)
    assert (
        measured.predict_std(X, ["bfe_mJ"])[1].min()
        > 5 * fitted.predict_std(X, ["bfe_mJ"])[1].max()
    )

    # a threshold, like cohesion on the bulk density, whose left-out runs miss by more than the
    # variance says (20 runs of this draw: the factor is 1.26)
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, size=(20, 3))
    y = np.tanh(8 * X[:, 0]) + 0.3 * X[:, 1] + rng.normal(0, 0.02, 20)
    plain, wide = (Surrogate(0, widen=w).fit(X, y[:, None], ["bfe_mJ"]) for w in (False, True))
    a = wide.inflation_["bfe_mJ"]
    assert plain.inflation_["bfe_mJ"] == 1.0 and a > 1.0
    noise = wide.models_["bfe_mJ"].noise_std ** 2
    (m0, s0), (m1, s1) = (
        plain.predict_std(new[:, :3], ["bfe_mJ"]),
        wide.predict_std(new[:, :3], ["bfe_mJ"]),
    )
    np.testing.assert_allclose(m1, m0, rtol=1e-12)
    np.testing.assert_allclose(s1**2 - noise, a * (s0**2 - noise), rtol=1e-6, atol=1e-12)


def test_the_proposals_random_points_follow_from_the_saved_random_state_alone():
    """A resumed loop restores its generator from ``bit_generator.state``: the candidates and the
    space-filling points drawn from it must be those the running loop drew (scipy's QMC engines
    spawn from a Generator's SeedSequence, whose spawn count that state does not hold)."""
    existing, best = np.zeros((3, 4)), np.zeros((1, 4))
    running = np.random.default_rng(5)
    candidates(existing, best, running)  # the loop has drawn before
    fill_points(2, existing, running)
    saved = running.bit_generator.state
    resumed = np.random.default_rng(5)
    resumed.bit_generator.state = saved
    np.testing.assert_array_equal(
        candidates(existing, best, running), candidates(existing, best, resumed)
    )
    np.testing.assert_array_equal(
        fill_points(3, existing, running), fill_points(3, existing, resumed)
    )


def test_identifiability_flags_a_parameter_without_influence():
    X = plackett_burman(3, smallest=True).factors.astype(float)
    Y = np.column_stack([5 + 2 * X[:, 0], 1.2 - 0.1 * X[:, 1]])  # x2 acts on nothing
    model = LinearResponseModel().fit(X, Y)
    model.response_names_ = NAMES[:2]
    res = residuals({"bfe_mJ": 5.0, "bulk_density_g_ml": 1.2}, TOL, model)
    ident = identifiability(model, res, ["a", "b", "c"], noise=np.array([0.1, 0.01]))
    assert ident.poorly_determined == ["c"]
    # sigma of a = noise / slope = 0.1 / 2
    assert ident.std_coded[0] == pytest.approx(0.05, rel=1e-6)


def test_fill_points_replace_failed_runs_far_from_the_finished_ones():
    rng = np.random.default_rng(0)
    existing = np.array([[1.0, 1.0, 1.0], [-1.0, -1.0, 1.0], [1.0, -1.0, -1.0]])
    pts = fill_points(2, existing, rng)
    assert pts.shape == (2, 3) and np.all(np.abs(pts) <= 1.0)

    # each new point is farther from the existing ones than a random candidate typically is
    def nearest(x, ref):
        return np.min(np.linalg.norm(ref - x, axis=1))

    random = 2 * rng.random((500, 3)) - 1
    typical = np.median([nearest(x, existing) for x in random])
    assert nearest(pts[0], existing) > typical
    assert nearest(pts[1], np.vstack([existing, pts[:1]])) > 0.5  # the two do not crowd each other
