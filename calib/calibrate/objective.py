"""What the loop minimises and how it judges a prediction: the residuals of a response model in
units of tolerance, and the verdict (the trial's score, ``calib.study.trial.score``) on
predicted responses, from which P(a run meets every target) follows."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd

from ..config.experiment import Experiment
from ..doe.response import LinearResponseModel
from ..study import trial as trials
from .proposals import Residuals, meet_probability
from .surrogate import Surrogate


def residuals(
    experiment: Experiment, model: LinearResponseModel, targets: Mapping, tol: Mapping
) -> Residuals:
    """The residuals of a linear model of the responses, in units of tolerance, for the targets it
    knows."""
    return Residuals.build(
        trials.residual_terms(experiment, targets, tol, model.response_names_), model
    )


def verdict(experiment: Experiment, names: list[str], targets: Mapping, tol: Mapping) -> Callable:
    """Rows of predicted responses (columns ``names``) -> the trial's score of each (inf where an
    error cannot be computed: a response no model predicts never counts as met)."""

    def score(Y: np.ndarray) -> np.ndarray:
        Y = np.atleast_2d(Y)
        columns = {n: Y[:, j] for j, n in enumerate(names)}
        return trials.verdicts(experiment, columns, targets, tol, len(Y))

    return score


def meet_chance(
    experiment: Experiment,
    X: np.ndarray,
    Y: pd.DataFrame,
    targets: Mapping,
    tol: Mapping,
    seed: int,
    noise: Mapping[str, float] | None = None,
) -> tuple[Surrogate, Callable | None]:
    """The surrogates of the finished runs (white noise ``noise`` where measured), and P(meet) over
    coded points (None: no response modelled)."""
    surrogate = Surrogate(seed, noise=noise).fit(X, Y.to_numpy(), list(Y.columns))
    names = [n for n in Y.columns if n in surrogate.models_]
    if not names:
        return surrogate, None
    judge = verdict(experiment, names, targets, tol)
    return surrogate, lambda P: meet_probability(surrogate, names, judge, P, seed=seed)
