"""Evaluate a table of parameter points: one trial each (every measurement's run), its responses,
errors against the experiment's targets and the verdict, as the calibration loop records them.

This is the door for samplers calib does not drive itself (GrainLearning's iterative Bayesian
filter in ``benchmarks/grainlearning_side.py``, a user's own optimiser): they write points, ``calib
evaluate`` runs them in a workspace (each run once, resumed, failures recorded with their reason)
and writes one row per point.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from ..config.experiment import Experiment
from ..errors import CalibError
from ..material.catalogue import check_value
from ..runner.backends.local import Backend
from ..runs.liggghts import build_id
from ..runs.workspace import Workspace, atomic_write_csv
from . import trial as trials

#: how far outside its bounds a point's value may lie (relative to the range) and still be taken at
#: the bound: a sampler's float round-off, nothing more
EDGE = 1e-9


def read_points(experiment: Experiment, path: Path) -> list[dict[str, float]]:
    """The points of a CSV with one column per parameter (the experiment's units), as SI values.
    A parameter's column is its name or its label (name and unit, as posterior.csv and design.csv
    write it).  Other columns are kept by the caller's table and ignored here."""
    try:
        table = pd.read_csv(path)
    except FileNotFoundError:
        raise CalibError("no such file", path=path) from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise CalibError(f"not a CSV table: {str(exc).splitlines()[0]}", path=path) from None
    columns = {
        p.name: next((c for c in (p.name, p.label) if c in table.columns), None)
        for p in experiment.space
    }
    missing = [n for n, c in columns.items() if c is None]
    if missing:
        raise CalibError(
            f"no column for {', '.join(missing)} (one column per parameter, named as the "
            "parameter or with its unit as posterior.csv names it, in the experiment's units)",
            path=path,
            field=missing[0],
        )
    if not len(table):
        raise CalibError("no points (the table has a header and no rows)", path=path)
    points = []
    for i, (_, row) in enumerate(table.iterrows(), start=2):
        values = {}
        for p in experiment.space:
            where = f"{p.name} (line {i})"
            try:
                v = float(row[columns[p.name]])
            except (TypeError, ValueError):
                raise CalibError(
                    f"{row[columns[p.name]]!r} is not a number", path=path, field=where
                ) from None
            if not math.isfinite(v):
                raise CalibError(f"{v} is not a finite number", path=path, field=where)
            si = v * p.display_factor
            slack = EDGE * (p.high - p.low)
            if not p.low - slack <= si <= p.high + slack:
                unit = "" if (p.display_unit or p.unit) == "-" else f" {p.display_unit or p.unit}"
                raise CalibError(
                    f"{v:g} lies outside the parameter's range [{p.low / p.display_factor:g}, "
                    f"{p.high / p.display_factor:g}]{unit}",
                    path=path,
                    field=where,
                )
            values[p.name] = min(max(si, p.low), p.high)
            check_value(p.name, values[p.name], where=f"{path}: {where}")
        points.append(values)
    return points


def evaluate(
    experiment: Experiment,
    workspace: Path,
    points: list[dict[str, float]],
    *,
    binary: str,
    backend: Backend | None = None,
    timeout_s: float | None = None,
    progress: bool = True,
    out: Path | None = None,
) -> pd.DataFrame:
    """Run one trial per point (SI values) in ``workspace`` and return (and write to ``out``,
    default ``workspace/evaluations.csv``) one row per point: the point in the experiment's units,
    the trial's id, status and reason, its main responses, its errors, its score (the largest error
    over its tolerance) and whether it meets every target."""
    build = build_id(binary)
    specs = [trials.specs(experiment, values, build=build) for values in points]
    targets = trials.targets(experiment)
    tol = dict(experiment.tolerances)
    with Workspace(workspace) as ws:
        _, results = trials.run_trials(
            ws,
            specs,
            binary=binary,
            backend=backend,
            timeout_s=timeout_s or experiment.timeout_s,
            progress=progress,
            label="points",
        )
        rows = []
        for values, trial_specs, res in zip(points, specs, results, strict=True):
            r = trials.responses(experiment, res)
            errs, score = trials.judge(experiment, r, targets, tol)
            row = {p.name: values[p.name] / p.display_factor for p in experiment.space}
            row.update(
                {
                    "run_id": trials.trial_id(trial_specs),
                    "status": r["status"],
                    "reason": r["reason"],
                    **{k: r[k] for k in experiment.response_names},
                    **errs,
                    "score": score,
                    "meets_targets": bool(score <= 1.0),
                }
            )
            rows.append(row)
        table = pd.DataFrame(rows)
        atomic_write_csv(out or ws.root / "evaluations.csv", table)
    return table
