"""A trial: one parameter point, one run per measurement of the experiment.

An experiment measures the powder with one or more rigs (``[[measurements]]``; a file with a
single ``[measured]`` table is one measurement).  Each measurement is seen through its *part*: the
experiment with that measurement's rig, settings, data and tolerances, so that a rig only ever
sees a single-measurement experiment.  A trial's runs are ordinary runs (each its own hashed run
directory: two trials, or two experiments, that ask for the same physics share it); its responses,
targets, errors and tolerances are those of its parts, each key prefixed with the measurement's
name (``slow.bfe_mJ``).  A single measurement has the empty name: no prefix, so its history, its
calibrated.toml and its plots read exactly as before.

The trial's score is the largest error / tolerance over every measurement.  A trial is ``ok``
when every one of its runs is.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..config.experiment import SEP, Experiment
from ..config.experiment import measurement_key as key
from ..rigs.base import worst_ratio
from ..runner.batch import run_specs
from ..runs.spec import run_id


def parts(experiment: Experiment) -> list[tuple[str, Experiment]]:
    """(name, single-measurement experiment) per measurement, in the file's order."""
    return experiment.parts()


def _slice(name: str, d: Mapping) -> dict:
    """A part's own entries of a trial's dict, without their prefix."""
    if not name:
        return dict(d)
    head = f"{name}{SEP}"
    return {k[len(head):]: v for k, v in d.items() if k.startswith(head)}


def specs(experiment: Experiment, values: dict[str, float], *, build: str, preset: str | None = None,
          template_dir: Path | None = None) -> list[dict]:
    """The specs of one trial's runs, one per measurement."""
    return [part.rig.spec(part, values, build=build, preset=preset, template_dir=template_dir)
            for _, part in parts(experiment)]


def trial_id(trial_specs: Sequence[dict]) -> str:
    """A trial's identity: its run's id (one measurement), else a hash of its runs' ids."""
    ids = [run_id(s) for s in trial_specs]
    if len(ids) == 1:
        return ids[0]
    return hashlib.sha256(" ".join(ids).encode()).hexdigest()[:16]


def response_names(experiment: Experiment) -> list[str]:
    return [key(n, r) for n, part in parts(experiment) for r in part.rig.response_names()]


def main_responses(experiment: Experiment) -> list[str]:
    return [key(n, r) for n, part in parts(experiment) for r in part.rig.main_responses]


def plotted_responses(experiment: Experiment) -> list[str]:
    return [key(n, r) for n, part in parts(experiment) for r in part.rig.plotted_responses]


def observable_units(experiment: Experiment) -> dict[str, str]:
    return {key(n, r): u for n, part in parts(experiment) for r, u in part.rig.observables.items()}


def responses(experiment: Experiment, results: Sequence[dict | None]) -> dict:
    """status, reason, wall time (the sum over its distinct runs) and every response of one trial (NaN where a run failed
    or is missing); ok only when every run is, the reason the first failed run's (named)."""
    row: dict = {"status": "ok", "reason": "", "wall_time_s": 0.0}
    timed: set = set()  # a run two measurements share is timed once
    for (name, part), result in zip(parts(experiment), results, strict=True):
        r = part.rig.responses(result)
        row.update({key(name, k): v for k, v in r.items() if k not in ("status", "reason", "wall_time_s")})
        rid = (result or {}).get("run_id", id(result))
        if r["status"] != "missing" and rid not in timed:
            timed.add(rid)
            row["wall_time_s"] += r.get("wall_time_s", math.nan)
        if r["status"] != "ok" and row["status"] == "ok":
            row["status"] = r["status"]
            row["reason"] = f"{name}: {r['reason']}" if name else r["reason"]
    return row


def targets(experiment: Experiment, preset: str | None = None) -> dict[str, float]:
    return {key(n, k): v for n, part in parts(experiment) for k, v in part.rig.targets(part, preset).items()}


def _named(experiment: Experiment, attribute: str) -> dict[str, tuple[str, str]]:
    """A rig's ``{name: (tolerance key, label)}`` table over every measurement, keys and labels named."""
    return {key(n, k): (key(n, t), f"{n} {label}" if n else label)
            for n, part in parts(experiment) for k, (t, label) in getattr(part.rig, attribute).items()}


def error_tolerances(experiment: Experiment) -> dict[str, tuple[str, str]]:
    """{error: (tolerance key, label)} over every measurement."""
    return _named(experiment, "error_tolerances")


def relative_tolerances(experiment: Experiment) -> dict[str, tuple[str, str]]:
    """{response: (tolerance key, label)} of the responses with a relative error."""
    return _named(experiment, "relative_tolerances")


def errors(experiment: Experiment, row: Mapping, trial_targets: Mapping) -> dict[str, float]:
    out: dict[str, float] = {}
    for n, part in parts(experiment):
        out.update({key(n, e): v for e, v in part.rig.errors(_slice(n, row), _slice(n, trial_targets)).items()})
    return out


def nan_errors(experiment: Experiment) -> dict[str, float]:
    return dict.fromkeys(error_tolerances(experiment), np.nan)


def score(experiment: Experiment, errs: Mapping[str, float], tolerances: Mapping[str, float]) -> float:
    """The largest error / tolerance over every measurement's errors that have a target (inf when
    none has): <= 1 means the trial meets every target."""
    return worst_ratio(errs, error_tolerances(experiment), tolerances)


def judge(experiment: Experiment, row: Mapping, trial_targets: Mapping,
          tolerances: Mapping[str, float]) -> tuple[dict[str, float], float]:
    """A trial's errors and score against the targets (NaN errors and an infinite score unless its
    status is ok): what the loop's history, ``calib evaluate`` and the twin benchmarks judge by."""
    if row["status"] != "ok":
        return nan_errors(experiment), math.inf
    errs = errors(experiment, row, trial_targets)
    return errs, score(experiment, errs, tolerances)


def residual_terms(experiment: Experiment, trial_targets: Mapping, tolerances: Mapping,
                   known) -> list[tuple[str, float, float]]:
    known = list(known)
    out = []
    for n, part in parts(experiment):
        own = set(_slice(n, dict.fromkeys(known)))  # the responses of this part the model knows
        for r, target, scale in part.rig.residual_terms(_slice(n, trial_targets), _slice(n, tolerances), own):
            out.append((key(n, r), target, scale))
    return out


def simulated_targets(experiment: Experiment) -> set[str]:
    return {key(n, t) for n, part in parts(experiment) for t in part.rig.simulated_targets(part)}


def fingerprint(experiment: Experiment) -> dict:
    """Every measurement's rig settings, for the calibration's fingerprint (one measurement: its
    rig's settings table, as before)."""
    ps = parts(experiment)
    if len(ps) == 1 and not ps[0][0]:
        part = ps[0][1]
        return {part.rig.settings_table: part.rig.fingerprint(part)}
    return {"measurements": {n: {"rig": part.rig.name, **part.rig.fingerprint(part)} for n, part in ps}}


def plot_calibration(experiment: Experiment, root: Path, history, best_dirs: Sequence[Path],
                     trial_targets: Mapping, tolerances: Mapping) -> None:
    """Each measurement's rig's plots of the calibration (a measurement's files named after it)."""
    for (n, part), best_dir in zip(parts(experiment), best_dirs, strict=True):
        own = history.rename(columns={c: c[len(n) + 1:] for c in history.columns if n and c.startswith(n + SEP)})
        out = Path(root) if not n else Path(root) / n
        out.mkdir(parents=True, exist_ok=True)
        part.rig.plot_calibration(out, own, best_dir, part, _slice(n, trial_targets), _slice(n, tolerances))


def flat(trial_specs) -> list[dict]:
    """Every run spec of these trials, in order."""
    return [s for specs in trial_specs for s in specs]


def run_trials(workspace, trial_specs: Sequence[Sequence[dict]], **runner) -> tuple:
    """Run every trial's runs (each run once, whichever trials share it) on the runner; returns the
    runner's report and, per trial, its runs' results in measurement order."""

    report = run_specs(workspace, flat(trial_specs), **runner)
    grouped, i = [], 0
    for t in trial_specs:
        grouped.append(list(report.results[i:i + len(t)]))
        i += len(t)
    return report, grouped
