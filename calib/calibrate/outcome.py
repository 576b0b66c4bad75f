"""The end of a calibration: ``history.csv``, the best trial as ``calibrated.toml`` with a screening
estimate of each parameter's band, the notes, and the plots.

The band is a screening estimate: a linear response model of the finished trials, weighted around
the best one, gives each parameter's standard deviation in coded units from its sensitivities over
the run-to-run noise (``calib.calibrate.proposals.identifiability``); a parameter whose 95 %
band covers more than half its range is not identified by these targets.  ``calib posterior``
replaces it with the posterior's interval and verdict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..config.experiment import Experiment
from ..doe.designs import dummies_from_table
from ..doe.response import LinearResponseModel
from ..errors import CalibError
from ..report.calibration import plot_convergence
from ..runs.workspace import atomic_write_csv
from ..study import artefacts
from ..study import trial as trials
from ..study.calibrated import CALIBRATED, Band, write_calibrated
from .objective import residuals
from .proposals import identifiability, trust_weights

CONVERGED, BUDGET = 0, 3  # calib optimise's exit codes
SCREENING_LEVEL = 0.95
Z_95 = 1.96


@dataclass
class Calibration:
    workspace: Path
    history: pd.DataFrame
    converged: bool
    best: pd.Series | None
    tolerances: dict[str, float]
    notes: list[str] = field(default_factory=list)
    band: Band | None = None

    @property
    def exit_code(self) -> int:
        return CONVERGED if self.converged else BUDGET


def finish(loop) -> Calibration:
    """Write what a calibration ends with (``calib.calibrate.loop.Loop``) and return it."""
    experiment, root, notes = loop.experiment, loop.root, loop.notes
    shrinking = loop.state.count("identify")
    if shrinking:
        notes.append(
            f"{shrinking} run(s) after the match were placed where they shrink the posterior "
            "(--identify); calib posterior uses them"
        )
    done = [r for r in loop.results(loop.trials()) if r.done]
    history = artefacts.write_history(root, experiment, loop.history(done))
    ok = history[history["status"] == "ok"]
    best = ok.loc[ok["score"].idxmin()] if len(ok) else None
    cal = Calibration(root, history, bool((ok["score"] <= 1.0).any()), best, loop.tol, notes)
    if best is None:
        notes.append("no run finished: nothing to calibrate")
        return cal
    noise = screening_noise(
        experiment, loop.design, [r for r in done if r.trial.source == "screening"]
    )
    notes.extend(noise_floor_notes(experiment, noise, loop.targets, loop.tol))
    coded = np.array([r.trial.coded for r in done])
    finished = history["status"].to_numpy() == "ok"
    try:
        cal.band = screening_band(
            experiment,
            coded[finished],
            loop.responses(done)[finished].reset_index(drop=True),
            coded[int(best["run"]) - 1],
            loop.targets,
            loop.tol,
            noise,
            root,
        )
    except CalibError as exc:
        notes.append(f"no uncertainty band: {exc.detail}")
    best_trial = next(r for r in done if r.trial.id == best["run_id"])
    best_dirs = [root / "runs" / rid for rid in best_trial.trial.run_ids]
    write_calibrated(
        root / CALIBRATED,
        experiment,
        run_id=str(best["run_id"]),
        run_dirs=best_dirs,
        converged=cal.converged,
        errors=best,
        responses=best_trial.responses,
        tolerances=loop.tol,
        band=cal.band,
    )
    trials.plot_calibration(experiment, root, history, best_dirs, loop.targets, loop.tol)
    plot_convergence(
        history, experiment.error_tolerances, loop.tol, root / "calibration_convergence.png"
    )
    return cal


def screening_noise(
    experiment: Experiment, design: pd.DataFrame, screening: list
) -> dict[str, float]:
    """Run-to-run noise (response units) of each response, from the screening model's dummy columns:
    the standard error of an effect is 2 sigma / sqrt(n).  Empty without dummy columns."""
    D = dummies_from_table(design)
    if D.shape[1] == 0:
        return {}
    by_id = {r.trial.id: r.results for r in screening}
    Y = artefacts.responses_table(experiment, [by_id.get(rid) for rid in design["run_id"]])
    try:
        model = LinearResponseModel().fit(
            design[artefacts.coded_columns(experiment)].to_numpy(), Y, dummies=D
        )
    except CalibError:
        return {}
    return {
        n: float(s) * math.sqrt(int(k)) / 2
        for n, s, k in zip(model.response_names_, model.noise_, model.n_used_, strict=True)
    }


def noise_floor_notes(experiment: Experiment, noise: dict, targets: dict, tol: dict) -> list[str]:
    """A note for each tolerance below the run-to-run noise the screening cannot explain."""
    out = []
    for resp, (key, name) in experiment.relative_tolerances.items():
        if resp in noise and resp in targets and math.isfinite(noise[resp]):
            rel = noise[resp] / abs(targets[resp])
            if rel > tol[key]:
                out.append(
                    f"the scatter of the {name} that the screening model cannot explain "
                    f"(~{rel * 100:.0f} % of the target, from the design's dummy columns: "
                    "run-to-run noise plus curvature) is above its tolerance "
                    f"({tol[key] * 100:g} %): a match within it may be chance; "
                    "use a larger preset, or loosen [targets] if that is all the preset resolves"
                )
    return out


def screening_band(
    experiment: Experiment,
    X: np.ndarray,
    Y: pd.DataFrame,
    x_best: np.ndarray,
    targets: dict,
    tol: dict,
    noise: dict,
    root: Path,
) -> Band:
    """The screening estimate of each parameter's 95 % band (SI) and the parameters it leaves
    unidentified; ``identifiability.csv`` holds each one's coded standard deviation."""
    space = experiment.space
    model = LinearResponseModel().fit(X, Y, sample_weight=trust_weights(X, x_best, 0.5))
    res = residuals(experiment, model, targets, tol)
    sigma = np.array([noise.get(n, math.nan) for n in res.names])
    sigma = np.where(np.isfinite(sigma), sigma, res.scale)
    ident = identifiability(model, res, space.names, sigma)
    bounds = {
        p.name: (
            float(p.to_physical(max(-1.0, x - Z_95 * s))),
            float(p.to_physical(min(1.0, x + Z_95 * s))),
        )
        for p, x, s in zip(space, x_best, ident.std_coded, strict=True)
    }
    rows = [
        {
            "parameter": n,
            "std_coded": float(s),
            "band95_low": bounds[n][0] / space[n].display_factor,
            "band95_high": bounds[n][1] / space[n].display_factor,
            "pinned_down": n not in ident.poorly_determined,
        }
        for n, s in zip(space.names, ident.std_coded, strict=True)
    ]
    atomic_write_csv(root / "identifiability.csv", pd.DataFrame(rows))
    return Band("screening estimate", SCREENING_LEVEL, bounds, tuple(ident.poorly_determined))
