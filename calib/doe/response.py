"""Linear response model of the screening stage (paper, section 2.2).

Each response y_r (BFE, bulk density, torque at fixed fractions of the traverse) is modelled as
``y_r = b_r + sum_j c_rj x_j`` in coded parameters x_j (-1 .. +1).  The *effect* of a parameter is
the change of the response from its low to its high level, ``2 c_rj``.  Unused design columns
(dummy factors) are not in the model; their apparent effects are noise and estimate the standard
error of an effect, ``noise_r = sqrt(mean(dummy_effect^2))``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted

from ..errors import CalibError

CODED_PREFIX = "coded_"


def _names(obj: object, prefix: str, count: int) -> list[str]:
    cols = getattr(obj, "columns", None)
    if cols is not None:
        return [str(c) for c in cols]
    name = getattr(obj, "name", None)
    if name is not None and count == 1:
        return [str(name)]
    return [f"{prefix}{i}" for i in range(count)]


def _as_2d(values: object, what: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibError(f"{what} must be numeric: {exc}") from exc
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise CalibError(f"{what} must be a 2-d table, got shape {arr.shape}")
    return arr


class LinearResponseModel(RegressorMixin, BaseEstimator):
    """First-order model of several responses in coded parameters, fitted by (weighted) least
    squares.

    Learned attributes: ``coef_`` (m, k) per coded unit, ``intercept_`` (m), ``effects_`` (m, k)
    = 2 coef, ``r2_`` (m), ``noise_`` (m, standard error of an effect from the dummy columns, NaN
    without them), ``t_`` (m, k) = effects / noise, ``dummy_effects_`` (m, d), ``n_used_`` (m,
    finished runs used per response), ``feature_names_in_`` (k), ``response_names_`` (m).
    """

    def __init__(self, fit_intercept: bool = True):
        self.fit_intercept = fit_intercept

    def fit(
        self,
        X: np.ndarray | pd.DataFrame,
        Y: np.ndarray | pd.DataFrame | pd.Series,
        *,
        dummies: np.ndarray | pd.DataFrame | None = None,
        sample_weight: np.ndarray | Sequence[float] | None = None,
    ) -> LinearResponseModel:
        """Fit every response on its finished runs (rows where that response is not NaN).

        ``sample_weight`` (n) gives weighted least squares; rows of weight 0 do not count as used.
        """
        x = _as_2d(X, "X")
        y = _as_2d(Y, "Y")
        n, k = x.shape
        if y.shape[0] != n:
            raise CalibError(f"X has {n} rows but Y has {y.shape[0]}")
        if not np.all(np.isfinite(x)):
            raise CalibError("X (coded parameters) must be finite in every row")
        d = np.empty((n, 0)) if dummies is None else _as_2d(dummies, "dummies")
        if d.shape[0] != n:
            raise CalibError(f"X has {n} rows but dummies has {d.shape[0]}")
        if not np.all(np.isfinite(d)):
            raise CalibError("dummy columns must be finite in every row")
        if sample_weight is None:
            w = np.ones(n)
        else:
            w = np.asarray(sample_weight, dtype=float).reshape(-1)
            if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise CalibError(f"sample_weight must be {n} finite non-negative numbers")

        self.feature_names_in_ = np.array(_names(X, "x", k), dtype=object)
        self.response_names_ = _names(Y, "y", y.shape[1])
        self.n_features_in_ = k
        m = y.shape[1]
        p = k + int(bool(self.fit_intercept))
        design = np.hstack([x, np.ones((n, 1))]) if self.fit_intercept else x

        coef = np.full((m, k), np.nan)
        intercept = np.zeros(m)
        r2 = np.full(m, np.nan)
        dummy_effects = np.full((m, d.shape[1]), np.nan)
        n_used = np.zeros(m, dtype=int)
        for r in range(m):
            use = np.isfinite(y[:, r]) & (w > 0)
            n_used[r] = int(use.sum())
            name = self.response_names_[r]
            if n_used[r] < p:
                raise CalibError(
                    f"not enough finished runs to fit the model: response {name!r} has "
                    f"{n_used[r]} usable run(s), needs at least {p}"
                )
            sw = np.sqrt(w[use])
            a = design[use] * sw[:, None]
            b = y[use, r] * sw
            sol, _, rank, _ = np.linalg.lstsq(a, b, rcond=None)
            if rank < p:
                raise CalibError(
                    f"not enough finished runs to fit the model: the runs left for response "
                    f"{name!r} do not separate all {k} parameters (rank {rank} < {p})"
                )
            coef[r] = sol[:k]
            intercept[r] = sol[k] if self.fit_intercept else 0.0
            resid = y[use, r] - design[use] @ sol
            r2[r] = _r_squared(y[use, r], resid, w[use])
            dummy_effects[r] = _dummy_effects(d[use], resid, w[use])

        self.coef_ = coef
        self.intercept_ = intercept
        self.effects_ = 2.0 * coef
        self.r2_ = r2
        self.n_used_ = n_used
        self.dummy_effects_ = dummy_effects
        self.n_dummies_ = np.sum(np.isfinite(dummy_effects), axis=1)
        sq = np.where(np.isfinite(dummy_effects), dummy_effects**2, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            self.noise_ = np.where(self.n_dummies_ > 0, np.sqrt(sq / self.n_dummies_), np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.t_ = self.effects_ / self.noise_[:, None]
        return self

    def predict(self, X: np.ndarray | pd.DataFrame) -> np.ndarray:
        """(n, m) responses at coded points X (n, k); a 1-d X is one point."""
        check_is_fitted(self, "coef_")
        if isinstance(X, pd.DataFrame) and set(self.feature_names_in_) <= set(X.columns):
            X = X[list(self.feature_names_in_)]
        x = np.asarray(X, dtype=float)
        x = x.reshape(1, -1) if x.ndim == 1 else _as_2d(x, "X")
        if x.shape[1] != self.coef_.shape[1]:
            raise CalibError(f"X has {x.shape[1]} columns, the model has {self.coef_.shape[1]}")
        return x @ self.coef_.T + self.intercept_

    @property
    def parameter_names_(self) -> list[str]:
        """Feature names without the ``coded_`` prefix of design tables."""
        return [
            n[len(CODED_PREFIX) :] if n.startswith(CODED_PREFIX) else n
            for n in self.feature_names_in_
        ]


def _r_squared(y: np.ndarray, resid: np.ndarray, w: np.ndarray) -> float:
    mean = np.average(y, weights=w)
    ss_tot = float(np.sum(w * (y - mean) ** 2))
    ss_res = float(np.sum(w * resid**2))
    scale = max(ss_tot, float(np.sum(w * y**2)), np.finfo(float).tiny)
    if ss_tot <= 1e-28 * scale:
        return 1.0 if ss_res <= 1e-24 * scale else 0.0
    return 1.0 - ss_res / ss_tot


def _dummy_effects(d: np.ndarray, resid: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Low-to-high effect of each dummy column on the residuals of the fitted model.

    For an orthogonal design this is mean(y at +1) - mean(y at -1) of that column; when runs are
    missing it is the weighted regression of the residuals on the centred column.
    """
    out = np.full(d.shape[1], np.nan)
    for j in range(d.shape[1]):
        dc = d[:, j] - np.average(d[:, j], weights=w)
        ss = float(np.sum(w * dc**2))
        if ss > 0:
            out[j] = 2.0 * float(np.sum(w * dc * resid)) / ss
    return out


def t_critical(dof: int, alpha: float = 0.05) -> float:
    """Two-sided Student-t threshold for an effect whose noise comes from ``dof`` dummy effects."""
    return float(stats.t.ppf(1.0 - alpha / 2.0, dof)) if dof > 0 else float("nan")


ROUNDOFF = 1e-12

RANKING_COLUMNS = [
    "response",
    "rank",
    "parameter",
    "effect",
    "coefficient",
    "abs_effect",
    "t_value",
    "significant",
    "r2",
    "noise",
]


def ranking(model: LinearResponseModel, *, alpha: float = 0.05) -> pd.DataFrame:
    """Long table of effects per response, ranked by |effect| (1 = largest): ``effects.csv``.

    An effect is ``significant`` when |t| exceeds the two-sided Student-t quantile at ``alpha``
    with as many degrees of freedom as dummy columns (each dummy effect is one noise sample);
    without dummy columns nothing is marked significant.  The noise is floored at round-off
    (1e-12 of the response's magnitude) so that noiseless data do not make zero effects count.
    """
    check_is_fitted(model, "coef_")
    names = model.parameter_names_
    rows = []
    for r, response in enumerate(model.response_names_):
        eff = model.effects_[r]
        order = sorted(range(len(names)), key=lambda j: (-abs(eff[j]), j))
        threshold = t_critical(int(model.n_dummies_[r]), alpha)
        roundoff = ROUNDOFF * (abs(model.intercept_[r]) + float(np.sum(np.abs(eff))))
        for rank, j in enumerate(order, start=1):
            t = float(model.t_[r, j])
            rows.append(
                {
                    "response": response,
                    "rank": rank,
                    "parameter": names[j],
                    "effect": float(eff[j]),
                    "coefficient": float(model.coef_[r, j]),
                    "abs_effect": float(abs(eff[j])),
                    "t_value": t,
                    "significant": bool(
                        np.isfinite(threshold)
                        and abs(eff[j]) > threshold * max(float(model.noise_[r]), roundoff)
                    ),
                    "r2": float(model.r2_[r]),
                    "noise": float(model.noise_[r]),
                }
            )
    return pd.DataFrame(rows, columns=RANKING_COLUMNS)


def sensitivity_matrix(model: LinearResponseModel) -> np.ndarray:
    """(m, k) d prediction / d coded parameter; constant for the linear model."""
    check_is_fitted(model, "coef_")
    return np.array(model.coef_, dtype=float, copy=True)
