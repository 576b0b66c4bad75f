"""How a calibration starts and where its next trials go (``[calibration] strategy``).

Each strategy has one interface: its first runs (``design``), how it runs them (``screen``) and
where the next ``n`` trials go once a model can be fitted (``propose``).  The loop itself (what is
run, resumed, matched, identified) is the same for every strategy (``calib.calibrate.loop``).

``paper``          the 12-run Plackett-Burman screening, then the paper's first estimate (bounded
                   least squares on the screening's linear model), then the surrogates' least
                   residual to the targets in units of tolerance
``feasibility``    the same screening in batches, stopped once a run where the surrogates expect
                   a match is likelier to meet every target than the design's trials left; then
                   where P(a run meets every tolerance) is highest
``space-filling``  a Latin hypercube of k + 2 runs inside the box (no screening design, no linear
                   first estimate), then as the feasibility strategy
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..doe.designs import design_table, space_filling
from ..doe.response import LinearResponseModel
from ..study.screening import pb_design
from ..study.trial import Trial
from .objective import meet_chance, residuals
from .proposals import propose, propose_feasible, propose_surrogate
from .surrogate import Surrogate


class Strategy:
    name = ""

    def design(self, experiment) -> pd.DataFrame:
        """The first runs' design table (the experiment's alone, never the --jobs: a resumed
        calibration finds its runs)."""
        return pb_design(experiment)

    def screen(self, loop, first: list[Trial]) -> list[Trial]:
        """Run the first trials (resumed where done) on the loop
        (``calib.calibrate.loop.Loop``); returns those the calibration keeps."""
        loop.run(first, "screening", retry_failed=loop.retry_failed)
        return first

    def propose(
        self, loop, n: int, X: np.ndarray, Y: pd.DataFrame, scores: np.ndarray, existing: np.ndarray
    ) -> tuple[np.ndarray, str, np.ndarray]:
        """``n`` coded points, their kind and (feasibility) their P(meet)."""
        raise NotImplementedError


class Paper(Strategy):
    name = "paper"

    def propose(self, loop, n, X, Y, scores, existing):
        linear = LinearResponseModel().fit(X, Y)
        res = residuals(loop.experiment, linear, loop.targets, loop.tol)
        points = np.empty((0, X.shape[1]))
        if not loop.state.count(
            "model"
        ):  # the paper's step: the screening's linear model's first estimate ...
            points = propose(linear, res, np.zeros(X.shape[1]), 1.0, 1, existing, loop.state.rng)
        if len(points) < n:  # ... then (or with more jobs, as well) the surrogates' best guesses
            surrogate = Surrogate(loop.seed, noise=loop.scatter).fit(
                X, Y.to_numpy(), list(Y.columns)
            )
            more = propose_surrogate(
                surrogate,
                res.aims,
                res.scales,
                n - len(points),
                np.vstack([existing, points]),
                loop.state.rng,
            )
            points = np.vstack([points, more])
        return points, "model", np.empty(0)


class Feasibility(Strategy):
    name = "feasibility"

    def propose(self, loop, n, X, Y, scores, existing):
        """Where a run most likely meets every target; where no candidate has a chance, the
        surrogates' least-residual points instead."""
        surrogate, chance = meet_chance(
            loop.experiment, X, Y, loop.targets, loop.tol, loop.seed, loop.scatter
        )
        best = X[np.argsort(scores)[:4]]
        points, probs = (
            propose_feasible(chance, n, existing, best, loop.state.rng)
            if chance is not None
            else (np.empty((0, X.shape[1])), np.empty(0))
        )
        if len(points) < n:
            res = residuals(
                loop.experiment, LinearResponseModel().fit(X, Y), loop.targets, loop.tol
            )
            more = propose_surrogate(
                surrogate,
                res.aims,
                res.scales,
                n - len(points),
                np.vstack([existing, points]),
                loop.state.rng,
            )
            points = np.vstack([points, more])
        return points, "feasibility", probs

    def screen(self, loop, first):
        """The design's trials in order, ``jobs`` at a time after a first k + 2, until one meets
        every target, the design is done, or a run where the surrogates of the runs so far put
        their likeliest match is likelier to meet every target than any trial the design has left
        (the design's trials sit at the box's corners, where the target seldom is)."""
        state, total, jobs = loop.state, len(first), loop.runner.backend.jobs
        k = len(loop.experiment.space)
        rows = state.screening_rows or min(total, jobs * math.ceil((k + 2) / jobs))
        while True:
            loop.run(first[:rows], "screening", retry_failed=loop.retry_failed)
            if state.screening_rows != rows:
                state.screening_rows = rows
                state.save()
            if state.screening_stopped:
                loop.notes.append(
                    f"the screening stopped after {rows} of its {total} trials: a run where the "
                    "model expects a match was likelier to meet the targets than the "
                    "design's trials left"
                )
                return first[:rows]
            if rows >= total:
                return first
            done = loop.results(first[:rows])
            history = loop.history(done)
            ok = history["status"].to_numpy() == "ok"
            if (history["score"][ok] <= 1.0).any():
                return first[:rows]
            if ok.sum() >= k + 2:
                X = np.array([r.trial.coded for r in done])[ok]
                Y = loop.responses(done)[ok].reset_index(drop=True)
                _, chance = meet_chance(
                    loop.experiment, X, Y, loop.targets, loop.tol, loop.seed, loop.scatter
                )
                if chance is not None:
                    existing = np.array([r.trial.coded for r in done])
                    _, p = propose_feasible(
                        chance,
                        1,
                        existing,
                        X[np.argsort(history["score"][ok].to_numpy())[:4]],
                        state.rng,
                    )
                    design = float(np.max(chance(np.array([t.coded for t in first[rows:]]))))
                    if len(p) and p[0] > design:
                        state.screening_stopped = True
                        state.save()
                        loop.notes.append(
                            f"the screening stopped after {rows} of its {total} trials: "
                            f"the model's likeliest point meets every target with P = {p[0]:.2f}, "
                            f"the likeliest of the {total - rows} trials left with P = {design:.2f}"
                        )
                        return first[:rows]
            rows = min(total, rows + jobs)


class SpaceFilling(Feasibility):
    name = "space-filling"
    screen = Strategy.screen

    def design(self, experiment):
        """Inside the box, not on its corners."""
        k = len(experiment.space)
        return design_table(experiment.space, space_filling(k, k + 2, experiment.seed))


STRATEGIES: dict[str, Strategy] = {s.name: s for s in (Paper(), Feasibility(), SpaceFilling())}
