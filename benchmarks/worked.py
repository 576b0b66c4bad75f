"""The quickstart tutorial's calibration (docs/tutorial/quickstart.md) as one call, for the
benchmarks that repeat it on many twins:
``calib optimise`` (jobs at once), ``calib noise --seeds 4 --at best`` (the replicate scatter the
likelihood uses) and ``calib posterior`` (default steps), in one workspace."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import tomlkit

from calib.calibrate.loop import Calibration, optimise
from calib.calibrate.posterior import posterior, write_posterior
from calib.config.experiment import load_experiment
from calib.runner.backends.local import LocalBackend
from calib.study.noise import noise_study, point_at


def with_strategy(experiment_dir: Path, strategy: str) -> Path:
    """The experiment with ``[calibration] strategy`` set: itself for the paper strategy, else a
    copy beside it (``NAME-STRATEGY``) whose experiment.toml says so."""
    experiment_dir = Path(experiment_dir)
    if strategy == "paper":
        return experiment_dir
    doc = tomlkit.parse((experiment_dir / "experiment.toml").read_text())
    doc.setdefault("calibration", tomlkit.table())["strategy"] = strategy
    out = experiment_dir.parent / f"{experiment_dir.name}-{strategy}"
    shutil.copytree(experiment_dir, out, dirs_exist_ok=True)
    (out / "experiment.toml").write_text(tomlkit.dumps(doc))
    return out


def calibrate_and_sample(
    exp, ws: Path, binary: str, jobs: int, replicates: int = 4, strategy: str = "paper"
) -> tuple[Calibration, object]:
    """The calibration (``[calibration] strategy`` set to ``strategy``) and its posterior
    (``posterior.csv`` and the rest written to ``ws``)."""
    exp = load_experiment(with_strategy(exp.directory, strategy))
    backend = LocalBackend(jobs)
    try:
        cal = optimise(exp, ws, binary=binary, backend=backend, progress=False)
        at, where = point_at(exp, ["best"], ws)
        noise_study(
            exp,
            ws,
            at,
            where,
            seeds=replicates,
            binary=binary,
            tolerances=dict(exp.tolerances),
            backend=backend,
            progress=False,
        )
    finally:
        backend.close()
    return cal, sample_posterior(exp, ws)


def sample_posterior(exp, ws: Path):
    """``calib posterior`` on the workspace's history and replicates, its files written."""
    result = posterior(exp, ws)
    write_posterior(exp, ws, result)
    return result


def coded_interval(exp, ws: Path, mass: float) -> dict[str, tuple[float, float]]:
    """Each parameter's central interval holding ``mass`` (0.9, 0.95) of the samples in
    ``posterior.csv``, in coded units ([-1, 1] over the range, log parameters in log)."""
    samples = pd.read_csv(Path(ws) / "posterior.csv")
    coded = np.column_stack(
        [
            [p.to_coded(v * p.display_factor) for v in samples[column].to_numpy()]
            for p, column in zip(exp.space, samples.columns, strict=True)
        ]
    )
    return central_interval(coded, exp.space.names, mass)


def central_interval(
    coded: np.ndarray, names: list[str], mass: float
) -> dict[str, tuple[float, float]]:
    """Each column's central interval holding ``mass`` of the (samples, parameters) array
    ``coded``."""
    tail = 50.0 * (1.0 - mass)
    lo, hi = np.percentile(coded, [tail, 100.0 - tail], axis=0)
    return {n: (float(a), float(b)) for n, a, b in zip(names, lo, hi, strict=True)}
