"""The pure parts of the calibration loop: a trust-region proposal from a weighted linear response
model, the surrogates' proposals (``calib.calibrate.surrogate``), identifiability and an
uncertainty band.

What is compared with what is the rig's (``calib.rigs.base.CalibratedRig``): its errors
against the measured targets, their tolerances (the experiment's ``[targets]``) and the residual
terms the proposals minimise.  A run meets the targets when every error is within its tolerance;
its *score* is the largest error / tolerance (<= 1 means converged), the one number every search
method is judged by.

Proposal: the response model is refitted to every finished run with Gaussian weights around the
best run so far (length ``radius * sqrt(k)`` in coded units), so it is good where the search is;
the next point minimises the model's residuals in units of tolerance inside the trust box
``|x - x_best| <= radius`` (and the design box [-1, 1]).  The radius shrinks when an iteration
brings no improvement and grows back when it does.

Feasibility (the ``feasibility`` strategy): the probability that one run at a point meets every
tolerance, under the surrogates' predictive distributions (their uncertainty where they have few
runs, and the run-to-run scatter their white noise has learnt), judged by the loop's own verdict.
It decides when the screening has told enough, and where the next runs go.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..doe.response import LinearResponseModel
from .surrogate import Surrogate


@dataclass(frozen=True)
class Residuals:
    """Model residuals in units of tolerance for the targets that the model knows."""

    names: list[str]
    target: np.ndarray
    scale: np.ndarray  # tolerance in response units

    @classmethod
    def build(
        cls, terms: Sequence[tuple[str, float, float]], model: LinearResponseModel
    ) -> Residuals:
        """From the rig's (response, target, scale) terms, those whose response the model knows."""
        known = set(model.response_names_)
        kept = [t for t in terms if t[0] in known]
        return cls(
            [n for n, _, _ in kept],
            np.array([v for _, v, _ in kept], dtype=float),
            np.array([s for _, _, s in kept], dtype=float),
        )

    @property
    def aims(self) -> dict[str, float]:
        """{response: target} of the residuals."""
        return dict(zip(self.names, self.target.tolist(), strict=True))

    @property
    def scales(self) -> dict[str, float]:
        """{response: tolerance in response units} of the residuals."""
        return dict(zip(self.names, self.scale.tolist(), strict=True))

    def matrix(self, model: LinearResponseModel) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) with residual(x) = A x + b, in tolerance units."""
        idx = [model.response_names_.index(n) for n in self.names]
        A = model.coef_[idx] / self.scale[:, None]
        b = (model.intercept_[idx] - self.target) / self.scale
        return A, b


def trust_weights(
    X: np.ndarray, centre: np.ndarray, radius: float, floor: float = 0.05
) -> np.ndarray:
    k = X.shape[1]
    length = max(radius, 0.3) * math.sqrt(k)
    d = np.linalg.norm(X - centre[None, :], axis=1)
    return np.maximum(np.exp(-0.5 * (d / length) ** 2), floor)


def propose(
    model: LinearResponseModel,
    residuals: Residuals,
    centre: np.ndarray,
    radius: float,
    n: int,
    existing: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """``n`` distinct coded points minimising the model residuals inside the trust box."""
    A, b = residuals.matrix(model)
    lo = np.maximum(-1.0, centre - radius)
    hi = np.minimum(1.0, centre + radius)
    lo, hi = np.minimum(lo, hi - 1e-9), np.maximum(hi, lo + 1e-9)
    starts = [np.clip(centre, lo, hi)] + [rng.uniform(lo, hi) for _ in range(8)]
    sols = []
    for x0 in starts:
        res = least_squares(
            lambda x: A @ x + b,
            x0,
            jac=lambda x: A,
            bounds=(lo, hi),
            method="trf",
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
        )
        sols.append((float(res.cost), res.x))
    sols.sort(key=lambda t: t[0])
    chosen: list[np.ndarray] = []
    taken = np.array(existing, dtype=float).reshape(-1, centre.size)
    min_sep = 0.05
    for _, x in sols:
        if len(chosen) == n:
            break
        pool = np.vstack([taken, *chosen]) if chosen else taken
        if pool.size == 0 or np.min(np.linalg.norm(pool - x, axis=1)) > min_sep:
            chosen.append(x)
    while len(chosen) < n:  # explore around the best point where the model cannot tell points apart
        x = np.clip(centre + rng.normal(0.0, 0.5 * radius, size=centre.size), lo, hi)
        pool = np.vstack([taken, *chosen]) if chosen else taken
        if pool.size == 0 or np.min(np.linalg.norm(pool - x, axis=1)) > min_sep:
            chosen.append(x)
    return np.array(chosen)


@dataclass(frozen=True)
class Identifiability:
    names: list[str]
    std_coded: np.ndarray  # 1-sigma of each parameter in coded units
    singular_values: np.ndarray
    poorly_determined: list[str]


def identifiability(
    model: LinearResponseModel,
    residuals: Residuals,
    parameter_names: Sequence[str],
    noise: np.ndarray,
) -> Identifiability:
    """How well the targets pin the parameters down, from the model's sensitivity matrix.

    ``noise`` is the run-to-run standard deviation of each residual's response (response units).
    Cov(x) = (J^T J)^-1 with J = d response / d coded parameter divided by that noise; a parameter
    whose 95 % band (1.96 sigma) covers more than half of its range (1 coded unit) is reported as
    not pinned down by these targets.
    """
    idx = [model.response_names_.index(n) for n in residuals.names]
    J = model.coef_[idx] / np.maximum(noise, 1e-30)[:, None]
    _, sv, vt = np.linalg.svd(J, full_matrices=True)
    k = J.shape[1]
    s_full = np.zeros(k)
    s_full[: sv.size] = sv
    null = s_full <= 1e-9 * max(float(s_full.max()), 1e-300)
    inv_s2 = np.where(null, 0.0, 1.0 / np.where(null, 1.0, s_full) ** 2)
    var = (vt.T**2) @ inv_s2
    # a direction the targets do not see at all: every parameter in it is undetermined
    unseen = (vt[null] ** 2).sum(axis=0) > 1e-12 if null.any() else np.zeros(k, bool)
    std = np.where(unseen, np.inf, np.sqrt(var))
    poor = [n for n, s in zip(parameter_names, std, strict=True) if 1.96 * s > 1.0]
    return Identifiability(list(parameter_names), std, s_full, poor)


def propose_surrogate(
    surrogate: Surrogate,
    targets: Mapping[str, float],
    scales: Mapping[str, float],
    n: int,
    existing: np.ndarray,
    rng: np.random.Generator,
    min_sep: float = 0.05,
) -> np.ndarray:
    """``n`` distinct coded points minimising the surrogate's squared residuals (tolerance units).

    A chosen point repels the next ones (a Gaussian bump of width 0.15), so a batch spreads over the
    promising region instead of repeating one point.
    """
    from scipy.optimize import minimize

    names = [r for r in targets if r in surrogate.models_]
    t = np.array([targets[r] for r in names])
    s = np.array([scales[r] for r in names])
    k = existing.shape[1]
    chosen: list[np.ndarray] = []

    def objective(x):
        r = (surrogate.predict(x[None, :], names)[0] - t) / s
        value = float(r @ r)
        for c in chosen:
            value += 10.0 * np.exp(-0.5 * np.sum((x - c) ** 2) / 0.15**2)
        return value

    for _ in range(n):
        starts = [
            existing[i]
            for i in rng.choice(len(existing), size=min(4, len(existing)), replace=False)
        ]
        starts += [rng.uniform(-1, 1, size=k) for _ in range(8)]
        best = None
        for x0 in starts:
            res = minimize(
                objective, np.clip(x0, -1, 1), method="L-BFGS-B", bounds=[(-1.0, 1.0)] * k
            )
            if best is None or res.fun < best.fun:
                best = res
        x = best.x
        pool = np.vstack([existing, *chosen]) if chosen else existing
        if np.min(np.linalg.norm(pool - x, axis=1)) <= min_sep:
            x = np.clip(x + rng.normal(0.0, 0.1, size=k), -1, 1)  # already run: look next to it
        chosen.append(x)
    return np.array(chosen)


def _own_seed(rng: np.random.Generator) -> int:
    """A seed for a scipy QMC engine drawn from ``rng``.  Handed the Generator itself, scipy spawns
    a child from its SeedSequence, whose spawn count is not in ``bit_generator.state``: a loop
    resumed from its saved state drew other candidates than the uninterrupted one."""
    return int(rng.integers(2**63))


def fill_points(
    n: int, existing: np.ndarray, rng: np.random.Generator, candidates: int = 256
) -> np.ndarray:
    """``n`` coded points in [-1, 1]^k far from the existing ones (greedy max-min distance over
    Latin-hypercube candidates): runs that replace failed ones where no model can be fitted yet."""
    from scipy.stats import qmc

    existing = np.atleast_2d(np.asarray(existing, dtype=float))
    k = existing.shape[1]
    pool = 2.0 * qmc.LatinHypercube(d=k, seed=_own_seed(rng)).random(candidates) - 1.0
    chosen: list[np.ndarray] = []
    for _ in range(n):
        ref = np.vstack([existing, *chosen]) if chosen else existing
        d = np.min(np.linalg.norm(pool[:, None, :] - ref[None, :, :], axis=2), axis=1)
        chosen.append(pool[int(np.argmax(d))])
    return np.array(chosen)


def meet_probability(
    surrogate: Surrogate,
    names: Sequence[str],
    verdict: Callable[[np.ndarray], np.ndarray],
    X: np.ndarray,
    draws: int = 48,
    seed: int = 0,
) -> np.ndarray:
    """P(one run at each coded point of ``X`` meets every tolerance), by Monte Carlo over the
    surrogate's predictive distributions (model uncertainty and run-to-run scatter, responses taken
    independent), each draw judged by ``verdict`` (rows of the responses ``names`` -> scores, <= 1
    meets) -- the loop's own criterion, curves' NRMSE included.  The same normal draws at every
    point, so that points are compared without Monte Carlo noise between them."""
    X = np.atleast_2d(X)
    mean, std = surrogate.predict_std(X, names)
    z = np.random.default_rng(seed).standard_normal((draws, 1, len(names)))
    Y = mean[None, :, :] + std[None, :, :] * z  # (draws, points, responses)
    scores = verdict(Y.reshape(-1, len(names))).reshape(draws, len(X))
    return (scores <= 1.0).mean(axis=0)


def candidates(
    existing: np.ndarray,
    best: np.ndarray,
    rng: np.random.Generator,
    spread: int = 512,
    local: int = 32,
    width: float = 0.15,
) -> np.ndarray:
    """Where to look for the likeliest match: a scrambled Sobol set over the box, and a Gaussian
    cloud (``width`` in coded units) around each of the best runs so far."""
    from scipy.stats import qmc

    k = existing.shape[1]
    pool = [2.0 * qmc.Sobol(d=k, seed=_own_seed(rng)).random(spread) - 1.0]
    for b in np.atleast_2d(best):
        pool.append(np.clip(b + rng.normal(0.0, width, size=(local, k)), -1.0, 1.0))
    return np.vstack(pool)


def propose_feasible(
    probability: Callable[[np.ndarray], np.ndarray],
    n: int,
    existing: np.ndarray,
    best: np.ndarray,
    rng: np.random.Generator,
    spacing: float = 0.25,
    min_sep: float = 0.05,
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` coded points where a run most likely meets every tolerance (``probability``:
    points -> P), each at least ``spacing`` from the batch's others and ``min_sep`` from every run;
    returns the points and their probabilities (fewer points where nothing is left with P > 0)."""
    pool = candidates(existing, best, rng)
    p = probability(pool)
    d_runs = np.min(np.linalg.norm(pool[:, None, :] - existing[None, :, :], axis=2), axis=1)
    p = np.where(d_runs > min_sep, p, 0.0)
    chosen, probs = [], []
    for _ in range(n):
        i = int(np.argmax(p))
        if p[i] <= 0.0:
            break
        chosen.append(pool[i])
        probs.append(float(p[i]))
        p = np.where(np.linalg.norm(pool - pool[i], axis=1) > spacing, p, 0.0)
    k = existing.shape[1]
    return (np.array(chosen) if chosen else np.empty((0, k))), np.array(probs)
