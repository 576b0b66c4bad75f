"""One Gaussian-process emulator of a response over the coded box, for the loop and the posterior.

A dozen to a few dozen runs in four to six dimensions: each response gets a GP (scikit-learn) of
the response standardised by its mean and standard deviation, with a constant x anisotropic RBF
kernel, or that plus a linear trend (a screening's runs show a trend, as its main effects do,
long before they show curvature), whichever has the larger marginal likelihood, and a white-noise
term for the run-to-run scatter: fitted, or fixed at the scatter ``calib noise`` measured (fitted
to a dozen runs it runs to its lower bound and the GP interpolates every run).  The latent
variance is widened until the leave-one-out errors fit it (``loo_inflation``).

The loop asks a ``Surrogate`` (an emulator per response, in the responses' units) for one new
run's predictive distribution; the posterior fits an ``Emulator`` per likelihood term (an
observable's logarithm, a curve's principal component) and asks for its mean and latent spread.
Both evaluate the fitted kernel in numpy (``Emulator.predict``): the loop's optimiser calls it
for one point at a time tens of thousands of times, where scikit-learn's ``predict`` validates
its input and walks the kernel tree on every call; the tests compare the two.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.optimize import brentq
from scipy.spatial.distance import cdist

from ..errors import CalibError

RESTARTS = 3  # optimiser restarts of each kernel's hyperparameters


@dataclass
class Emulator:
    """A fitted GP of one response: mean and latent standard deviation in the response's units;
    the white noise it holds (the run-to-run scatter) apart, as ``noise_std``."""

    gp: object
    centre: float
    scale: float
    inflation: float = 1.0  # the latent variance's factor its leave-one-out errors ask for (>= 1)

    def __post_init__(self) -> None:
        kernel = self.gp.kernel_
        signal, self._noise = kernel.k1, float(kernel.k2.noise_level)
        smooth, trend = (signal.k1, signal.k2) if hasattr(signal.k1, "k1") else (signal, None)
        self._constant = float(smooth.k1.constant_value)
        self._length = np.asarray(smooth.k2.length_scale, dtype=float)
        self._trend = (
            (0.0, 0.0)
            if trend is None
            else (float(trend.k1.constant_value), float(trend.k2.sigma_0) ** 2)
        )

    @property
    def noise_std(self) -> float:
        """The white noise's standard deviation (the response's units)."""
        return math.sqrt(self._noise) * self.scale

    def _kernel_row(self, X: np.ndarray) -> np.ndarray:
        train = self.gp.X_train_
        k = self._constant * np.exp(
            -0.5 * cdist(X / self._length, train / self._length, "sqeuclidean")
        )
        c2, s0 = self._trend
        return k + c2 * (s0 + X @ train.T) if c2 else k

    def predict(self, X: np.ndarray, with_std: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Mean and latent standard deviation (widened; without the white noise) at coded points."""
        X = np.atleast_2d(X)
        k_star = self._kernel_row(X)
        mean = self.centre + self.scale * (k_star @ self.gp.alpha_).ravel()
        if not with_std:
            return mean, None
        c2, s0 = self._trend
        prior = self._constant + (c2 * (s0 + np.sum(X * X, axis=1)) if c2 else 0.0)
        v = solve_triangular(self.gp.L_, k_star.T, lower=True, check_finite=False)
        latent = np.clip(prior - np.sum(v * v, axis=0), 0.0, None) * self.inflation
        return mean, self.scale * np.sqrt(latent)

    def predict_run(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of one new run's response: the latent spread and the
        scatter."""
        mean, latent = self.predict(X)
        return mean, np.sqrt(latent**2 + self.noise_std**2)


def fit_emulator(
    X: np.ndarray,
    y: np.ndarray,
    seed: int = 0,
    noise_std: float | None = None,
    *,
    widen: bool = True,
    min_runs: int | None = None,
) -> Emulator:
    """The emulator of ``y`` (its finite values) over coded points ``X``.  ``noise_std`` (the
    response's units) fixes the white noise at the measured scatter; ``min_runs`` (default: the
    parameters + 2) is the fewest finished runs it is fitted to.  The fit is deterministic, so the
    same inputs (a resumed calibration refitting what it fitted before) return the same emulator
    from a cache of the last ``CACHED`` fits."""
    X, y = np.ascontiguousarray(X, dtype=float), np.ascontiguousarray(y, dtype=float)
    key = hashlib.sha256(
        X.tobytes() + y.tobytes() + repr((X.shape, seed, noise_std, widen, min_runs)).encode()
    ).digest()
    if key in _FITTED:
        _FITTED.move_to_end(key)
        return _FITTED[key]
    emulator = _fit(X, y, seed, noise_std, widen, min_runs)
    _FITTED[key] = emulator
    if len(_FITTED) > CACHED:
        _FITTED.popitem(last=False)
    return emulator


#: how many fits ``fit_emulator`` keeps (a loop's surrogates and a posterior's emulators are a
#: few dozen)
CACHED = 256
_FITTED: OrderedDict[bytes, Emulator] = OrderedDict()


def _fit(
    X: np.ndarray,
    y: np.ndarray,
    seed: int,
    noise_std: float | None,
    widen: bool,
    min_runs: int | None,
) -> Emulator:
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct

    ok = np.isfinite(y)
    need = X.shape[1] + 2 if min_runs is None else min_runs
    if ok.sum() < need:
        raise CalibError(
            f"{int(ok.sum())} finished runs are too few to emulate {X.shape[1]} parameters "
            f"(at least {need})",
            field="history.csv",
        )
    centre, scale = float(np.mean(y[ok])), float(np.std(y[ok])) or 1.0

    def smooth():
        return ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(X.shape[1]), (0.05, 20.0))

    best = None
    for kernel in (
        smooth() + white_noise(noise_std, scale),
        smooth()
        + ConstantKernel(0.1, (1e-4, 1e2)) * DotProduct(1.0, "fixed")
        + white_noise(noise_std, scale),
    ):
        gp = GaussianProcessRegressor(
            kernel, normalize_y=False, n_restarts_optimizer=RESTARTS, random_state=seed
        )
        with warnings.catch_warnings():
            warnings.simplefilter(
                "ignore"
            )  # convergence warnings at a bound: the bounds are the model's
            gp.fit(X[ok], (y[ok] - centre) / scale)
        if best is None or gp.log_marginal_likelihood_value_ > best.log_marginal_likelihood_value_:
            best = gp
    return Emulator(best, centre, scale, loo_inflation(best) if widen else 1.0)


def white_noise(sigma: float | None, scale: float):
    """The white-noise term of a GP fitted to a response divided by ``scale``: fitted (``sigma``
    None), or fixed at the run-to-run scatter ``sigma`` (the response's units)."""
    from sklearn.gaussian_process.kernels import WhiteKernel

    if sigma is None:
        return WhiteKernel(0.1, (1e-6, 1.0))
    return WhiteKernel(max((sigma / scale) ** 2, 1e-10), "fixed")


def loo_inflation(gp) -> float:
    """The factor a >= 1 on a fitted GP's latent variance that makes its leave-one-out errors
    standard: mean(r_i^2 / (a s_i^2 + n^2)) = 1, with r_i and s_i^2 + n^2 the closed-form
    leave-one-out residual and predictive variance at fixed hyperparameters (Rasmussen & Williams,
    2006, section 5.4.2) and n^2 the white noise.  A GP fitted to two dozen runs in four to six
    dimensions predicts its left-out runs worse than its own variance says, and a posterior built
    on it then excludes the truth."""
    inv = cho_solve((gp.L_, True), np.eye(len(gp.L_)))
    d = np.diag(inv)
    r2 = (np.ravel(gp.alpha_) / d) ** 2
    noise = float(gp.kernel_.k2.noise_level)
    latent = np.clip(1.0 / d - noise, 0.0, None)

    def excess(a: float) -> float:
        return float(np.mean(r2 / (a * latent + noise))) - 1.0

    if len(d) < 3 or excess(1.0) <= 0.0 or not np.any(latent > 0):
        return 1.0
    top = 1e4
    return top if excess(top) > 0.0 else float(brentq(excess, 1.0, top, xtol=1e-3))


class Surrogate:
    """The loop's response surfaces: an ``Emulator`` per response (in its units), fitted to
    every finished run, each on the runs where it is finite (at least three).  ``noise`` fixes a
    response's white noise at its measured run-to-run scatter; ``widen`` (default) widens the
    latent variance by the leave-one-out factor."""

    def __init__(self, seed: int = 0, widen: bool = True, noise: Mapping[str, float] | None = None):
        self.seed = seed
        self.widen = widen
        self.noise = dict(noise or {})

    def fit(self, X: np.ndarray, Y: np.ndarray, names: Sequence[str]) -> Surrogate:
        self.names_ = list(names)
        self.models_: dict[str, Emulator] = {}
        for j, name in enumerate(names):
            sigma = self.noise.get(name)
            measured = sigma if sigma is not None and math.isfinite(sigma) and sigma > 0 else None
            try:
                self.models_[name] = fit_emulator(
                    X, Y[:, j], self.seed, measured, widen=self.widen, min_runs=3
                )
            except CalibError:
                continue  # too few runs of this response: it is not modelled
        return self

    @property
    def inflation_(self) -> dict[str, float]:
        return {name: em.inflation for name, em in self.models_.items()}

    def predict(self, X: np.ndarray, names: Sequence[str]) -> np.ndarray:
        return np.column_stack([self.models_[n].predict(X, with_std=False)[0] for n in names])

    def predict_std(self, X: np.ndarray, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of one new run's response at each point: the emulator's own
        uncertainty (widened) and its white noise (the run-to-run scatter) together."""
        out = [self.models_[n].predict_run(X) for n in names]
        return np.column_stack([m for m, _ in out]), np.column_stack([s for _, s in out])


def sobol_indices(
    emulator: Emulator, k: int, *, n: int = 1024, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, float]:
    """Global (Sobol') sensitivity indices of the emulator's mean over the coded box [-1, 1]^k:
    each parameter's first-order index (the share of the mean's variance it explains alone) and
    total index (alone and with the others), by SALib's Saltelli scheme on ``n`` base points
    (``n (k + 2)`` predictions); and the mean's standard deviation over the box, to weigh the
    indices against the runs' scatter: a mean that varies less than one run scatters is noise
    fitted, and its indices mean nothing.  A flat mean gives zeros."""
    from SALib.analyze import sobol as analyse  # imported when asked for
    from SALib.sample import sobol as sample

    problem = {"num_vars": k, "names": [f"x{j}" for j in range(k)], "bounds": [[-1.0, 1.0]] * k}
    points = sample.sample(problem, n, calc_second_order=False, seed=seed)
    mean, _ = emulator.predict(points, with_std=False)
    spread = float(np.std(mean))
    if not spread > 0:
        return np.zeros(k), np.zeros(k), 0.0
    result = analyse.analyze(
        problem, mean, calc_second_order=False, seed=seed, print_to_console=False
    )
    return np.clip(result["S1"], 0.0, 1.0), np.clip(result["ST"], 0.0, 1.0), spread
