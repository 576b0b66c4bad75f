"""``calib noise``: the run-to-run scatter of every observable at one parameter point.

Replicates are runs of the same physics that differ only in the particle insertion seed (the
experiment's seed, then the next ones).  Their scatter is the measurement noise of the simulation:
what no calibration can resolve, what the loop's tolerances should not go below, and (later) the
likelihood's noise of a posterior.  Written to the workspace:

``noise.csv``   per observable: replicates, mean, standard deviation, coefficient of variation
``noise.json``  the point (SI), where it came from, the seeds, the table, and the replicate-against-
                replicate errors measured as the loop measures a run against its target (median and
                90th percentile of every ordered pair), with the share of pairs meeting the
                tolerances; the replicates that failed, with their reasons, and the failure rate
                with its 90 % (Clopper-Pearson) interval

A failed replicate is a result, not a gap: a calibrated point whose runs sometimes fail is a point
the user's own runs will sometimes lose, and eight clean seeds bound that rate (below 31 % at 90 %
confidence) rather than show it to be zero.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import binomtest

from ..config.experiment import SEP, Experiment
from ..errors import CalibError
from ..material.particles import check_seed
from ..runner.backends.local import Backend
from ..runs.liggghts import build_id
from ..runs.spec import run_id
from ..runs.workspace import Workspace
from . import trial as trials
from .artefacts import write_noise
from .calibrated import CALIBRATED, load_parameters


@dataclass
class NoiseReport:
    where: str
    values: dict[str, float]
    seeds: list[int]
    table: pd.DataFrame  # one row per observable
    pair_errors: pd.DataFrame  # one row per error: median, p90, tolerance (fractions)
    pairs_meeting: float  # share of ordered pairs meeting every tolerance
    failed: list[tuple[int, str]] = field(default_factory=list)
    run_ids: list[str] = field(default_factory=list)

    @property
    def failure_rate(self) -> tuple[float, float, float]:
        """The share of replicates that failed and its 90 % interval (lower, upper)."""
        return failure_rate(len(self.failed), len(self.seeds))


def failure_rate(failed: int, runs: int, confidence: float = 0.9) -> tuple[float, float, float]:
    """``failed`` of ``runs`` as a rate, with its exact (Clopper-Pearson) two-sided interval at
    ``confidence``: no failure in 8 runs still allows a rate up to 31 %."""
    if runs < 1:
        return math.nan, math.nan, math.nan
    ci = binomtest(failed, runs).proportion_ci(confidence, method="exact")
    return failed / runs, float(ci.low), float(ci.high)


def point_at(
    experiment: Experiment, at: list[str], workspace: Path | None = None
) -> tuple[dict[str, float], str]:
    """The parameter point ``--at`` names: ``centre`` (default), ``truth`` (truth.toml beside the
    experiment), ``best`` (the workspace's calibrated.toml), or ``NAME=VALUE`` items (in the
    experiment's units; the others at the centre)."""
    words = [a for a in at if "=" not in a]
    sets = [a for a in at if "=" in a]
    if len(words) > 1 or (words and sets):
        raise CalibError("give one of centre, truth, best, or NAME=VALUE items", field="--at")
    word = words[0] if words else "centre"
    if sets:
        return experiment.values_at(
            experiment.parse_set(sets)
        ), "the given values (others at the centre)"
    if word == "centre":
        return experiment.values_at(), "the centre of the parameter space"
    if word in ("truth", "best"):
        path = (
            experiment.directory / "truth.toml"
            if word == "truth"
            else Path(workspace or ".") / CALIBRATED
        )
        if not path.is_file():
            raise CalibError(f"no {path.name} here (--at {word})", path=path)
        return load_parameters(path, experiment), str(path)
    raise CalibError(
        f"unknown point {word!r}; give centre, truth, best, or NAME=VALUE items", field="--at"
    )


def replicate_specs(
    experiment: Experiment,
    values: dict[str, float],
    seeds: list[int],
    build: str,
    preset: str | None = None,
) -> list[list[dict]]:
    """Per seed, the specs of one trial's runs at ``values`` (one per measurement)."""
    for s in seeds:
        check_seed(s, "--seeds")
    return [
        trials.specs(dataclasses.replace(experiment, seed=s), values, build=build, preset=preset)
        for s in seeds
    ]


def summarise(
    experiment: Experiment,
    results: list[list[dict | None]],
    seeds: list[int],
    tolerances: dict[str, float],
) -> tuple:
    """Scatter of every observable over the finished replicates (per seed, its trial's results),
    and the pairwise errors."""
    units = experiment.observable_units
    error_tolerances = experiment.error_tolerances
    rows = [trials.responses(experiment, r) for r in results]
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [(s, r["reason"]) for s, r in zip(seeds, rows, strict=True) if r["status"] != "ok"]
    table = []
    for name in experiment.response_names:
        v = np.array([r[name] for r in ok], dtype=float)
        v = v[np.isfinite(v)]
        mean = float(v.mean()) if len(v) else math.nan
        std = float(v.std(ddof=1)) if len(v) >= 2 else math.nan
        unit = units.get(name, "")
        table.append(
            {
                "observable": name,
                "unit": unit,
                "replicates": len(v),
                "mean": mean,
                "std": std,
                "cv_pct": 100 * std / abs(mean) if mean else math.nan,
            }
        )
    pairs = [trials.errors(experiment, a, b) for a, b in itertools.permutations(ok, 2)]
    err_rows, meets = [], math.nan
    if pairs:
        for key, (tol_key, label) in error_tolerances.items():
            e = np.array([p[key] for p in pairs], dtype=float)
            err_rows.append(
                {
                    "error": key,
                    "label": label,
                    "median": float(np.nanmedian(e)),
                    "p90": float(np.nanpercentile(e, 90)),
                    "tolerance": tolerances[tol_key],
                    "_values": e,
                }
            )
        meets = float(
            np.mean(
                [
                    all(p[k] <= tolerances[t] for k, (t, _) in error_tolerances.items())
                    for p in pairs
                ]
            )
        )
    _mark_repeats(
        table,
        "observable",
        [np.array([r[t["observable"]] for r in ok], dtype=float) for t in table],
    )
    _mark_repeats(err_rows, "error", [r.pop("_values") for r in err_rows])
    return pd.DataFrame(table), pd.DataFrame(err_rows), meets, failed


def _mark_repeats(rows: list[dict], key: str, values: list[np.ndarray]) -> None:
    """``repeat`` on each row that a measurement sharing its runs with an earlier one repeats: the
    same key after the measurement's name (``bed_b.bfe_mJ`` after ``bed_a.bfe_mJ``) and the same
    values.  Every row is kept (the posterior reads each measurement's noise by its own name); the
    printout shows a repeated one once."""
    seen: list[tuple[str, np.ndarray]] = []
    for row, v in zip(rows, values, strict=True):
        base = row[key].split(SEP, 1)[-1]
        row["repeat"] = any(
            b == base and a.shape == v.shape and np.array_equal(a, v, equal_nan=True)
            for b, a in seen
        )
        if not row["repeat"]:
            seen.append((base, v))


def noise_study(
    experiment: Experiment,
    workspace: Path,
    values: dict[str, float],
    where: str,
    *,
    seeds: int,
    binary: str,
    tolerances: dict[str, float],
    backend: Backend | None = None,
    preset: str | None = None,
    timeout_s: float | None = None,
    progress: bool = True,
) -> NoiseReport:
    """Run ``seeds`` replicates at ``values`` (SI) in ``workspace`` (resumed) and write the
    scatter."""
    if seeds < 2:
        raise CalibError(f"needs at least 2 replicates, got {seeds}", field="--seeds")
    seed_list = [experiment.seed + i for i in range(seeds)]
    specs = replicate_specs(experiment, values, seed_list, build_id(binary), preset)
    with Workspace(workspace) as ws:
        _, results = trials.run_trials(
            ws,
            specs,
            binary=binary,
            backend=backend,
            timeout_s=timeout_s or experiment.timeout_s,
            progress=progress,
            label="replicates",
        )
        table, pair_errors, meets, failed = summarise(experiment, results, seed_list, tolerances)
        out = NoiseReport(
            where,
            values,
            seed_list,
            table,
            pair_errors,
            meets,
            failed,
            [run_id(s) for t in specs for s in t],
        )
        write_noise(
            ws.root,
            {
                "where": where,
                "values_si": values,
                "seeds": seed_list,
                "run_ids": out.run_ids,
                "pair_errors": pair_errors.to_dict(orient="records"),
                "pairs_meeting_all_tolerances": meets,
                "failed": [{"seed": s, "reason": r} for s, r in failed],
                "failure_rate": dict(
                    zip(("rate", "low_90", "high_90"), out.failure_rate, strict=True)
                ),
            },
            table,
        )
    return out
