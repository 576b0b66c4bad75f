"""The files a study leaves in its workspace, each written and read here and nowhere else
(``calibrated.toml`` has its own module, ``calib.study.calibrated``):

``design.csv``    the first runs: one row per trial, its id, coded and physical values
``history.csv``   every trial of a calibration in order: where it came from, its coded and physical
                  values, status and reason, main responses, errors, score
``noise.json``    ``calib noise``'s replicates: the point, the seeds, their run ids, each
                  observable's mean and standard deviation (``noise.csv`` the same table)

Every CSV column carries its unit; the coded columns are ``coded_<parameter>``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from ..config.experiment import Experiment
from ..doe.designs import coded_column
from ..errors import CalibError
from ..runs.workspace import atomic_write_csv, atomic_write_json, read_result
from . import trial as trials

DESIGN, HISTORY, NOISE_JSON, NOISE_CSV = "design.csv", "history.csv", "noise.json", "noise.csv"


def write_design(root: Path, table: pd.DataFrame) -> Path:
    path = Path(root) / DESIGN
    atomic_write_csv(path, table)
    return path


def coded_columns(experiment: Experiment) -> list[str]:
    return [coded_column(n) for n in experiment.space.names]


def write_history(root: Path, experiment: Experiment, history: pd.DataFrame) -> pd.DataFrame:
    """``history.csv``: the loop's table with each parameter's physical value (the experiment's
    unit) after the coded ones; returns the table written."""
    space = experiment.space
    history = history.copy()
    physical = space.to_physical(history[coded_columns(experiment)].to_numpy())
    for j, p in enumerate(space):
        history.insert(4 + len(space) + j, p.label, physical[:, j] / p.display_factor)
    atomic_write_csv(Path(root) / HISTORY, history)
    return history


def read_history(root: Path, experiment: Experiment) -> pd.DataFrame:
    """``history.csv`` of a finished calibration of this experiment."""
    path = Path(root) / HISTORY
    if not path.is_file():
        raise CalibError("no history.csv: run calib optimise on this experiment first", path=path)
    history = pd.read_csv(path)
    missing = [c for c in [*coded_columns(experiment), "status"] if c not in history.columns]
    if missing:
        raise CalibError(
            f"not this experiment's calibration (no column {missing[0]})",
            path=path,
            field=missing[0],
        )
    return history


def write_noise(root: Path, record: dict, table: pd.DataFrame) -> list[Path]:
    """``noise.json`` (``record`` holds the point, seeds, run ids and pair errors; the observables'
    table is added) and ``noise.csv``."""
    root = Path(root)
    atomic_write_csv(root / NOISE_CSV, table)
    atomic_write_json(root / NOISE_JSON, {**record, "observables": table.to_dict(orient="records")})
    return [root / NOISE_CSV, root / NOISE_JSON]


def replicate_scatter_table(root: Path) -> dict[str, tuple[float, float]]:
    """Each observable's (mean, standard deviation) over ``calib noise``'s replicates in the
    workspace ({} without them; an observable without a finite, non-zero mean and a finite standard
    deviation is left out)."""
    path = Path(root) / NOISE_JSON
    if not path.is_file():
        return {}
    out = {}
    for r in json.loads(path.read_text()).get("observables", []):
        if r.get("observable") is None or r.get("std") is None or not r.get("mean"):
            continue
        mean, std = float(r["mean"]), float(r["std"])
        if math.isfinite(std / abs(mean)):
            out[r["observable"]] = (mean, std)
    return out


def replicate_cv(root: Path, names) -> dict[str, float]:
    """Coefficients of variation (std / mean) of the observables ``names`` over the replicates."""
    return {
        n: std / abs(mean) for n, (mean, std) in replicate_scatter_table(root).items() if n in names
    }


def replicate_scatter(
    experiment: Experiment, root: Path, targets: dict | None = None
) -> dict[str, float]:
    """Each response's run-to-run standard deviation (its units) from the replicates: their
    coefficient of variation times the target's value (times their mean where there is no
    target).  The CV, not the standard deviation, goes from the replicates' point to the
    target's: a response's scatter grows with its value over the box."""
    names = set(experiment.response_names)
    out = {}
    for n, (mean, sd) in replicate_scatter_table(root).items():
        at = abs(float((targets or {}).get(n, mean)))
        if n in names and sd > 0 and math.isfinite(at) and at > 0:
            out[n] = sd / abs(mean) * at
    return out


def replicate_responses(experiment: Experiment, root: Path) -> pd.DataFrame | None:
    """The responses of each finished replicate in the workspace, one row a seed, read back from
    its runs (None without two finished replicates)."""
    path = Path(root) / NOISE_JSON
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    seeds, ids = data.get("seeds") or [], data.get("run_ids") or []
    if not seeds or len(ids) % len(seeds):
        return None
    per = len(ids) // len(seeds)
    rows = [
        trials.responses(
            experiment, [read_result(Path(root) / "runs" / r) for r in ids[i * per : (i + 1) * per]]
        )
        for i in range(len(seeds))
    ]
    ok = [r for r in rows if r["status"] == "ok"]
    return pd.DataFrame(ok) if len(ok) >= 2 else None


def responses_table(
    experiment: Experiment, results: list[list[dict | None] | None]
) -> pd.DataFrame:
    """The modelled responses of these trials, one row each (NaN where a run failed or is
    missing)."""
    rows = [
        trials.responses(experiment, r or [None] * len(experiment.measurements)) for r in results
    ]
    return (
        pd.DataFrame(rows)[experiment.response_names].astype(float)
        if rows
        else pd.DataFrame(columns=experiment.response_names, dtype=float)
    )
