"""A trial: one parameter point, one run per measurement of the experiment.

An experiment measures the powder with one or more rigs (``calib.config.experiment.
Measurement``).  A trial's runs are ordinary runs (each its own hashed run directory: two trials,
or two experiments, that ask for the same physics share it); its responses, targets, errors and
tolerances are those of its measurements, each keyed as the experiment names it (``slow.bfe_mJ``;
the unnamed measurement of a single ``[measured]`` table without a prefix).

The trial's score is the largest error / tolerance over every measurement: the one number every
search method, the loop's verdict and ``calib evaluate`` judge a trial by.  A trial is ``ok`` when
every one of its runs is.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config.experiment import Experiment, Measurement
from ..material.particles import MAX_SEED
from ..rigs.presets import sphere_radius
from ..runner.batch import RunReport, run_specs
from ..runs.spec import run_id


@dataclass(frozen=True)
class Trial:
    """One parameter point of a study: its coded coordinates, SI values and one run spec per
    measurement; ``source`` says where it came from (``screening``, ``iteration 3``)."""

    coded: np.ndarray
    values: dict[str, float]
    specs: tuple[dict, ...]
    source: str = "screening"
    iteration: int = 0
    #: the id a proposal was stored with (another id now: the deck or the build changed since)
    stored_id: str | None = None

    @property
    def id(self) -> str:
        return trial_id(self.specs)

    @property
    def run_ids(self) -> list[str]:
        return [run_id(s) for s in self.specs]


@dataclass
class TrialResult:
    """A trial and its runs' results (None while one of them has none)."""

    trial: Trial
    results: list[dict] | None = None
    responses: dict = field(default_factory=dict)

    @property
    def done(self) -> bool:
        return self.results is not None


def trial_of(
    experiment: Experiment,
    coded: np.ndarray,
    *,
    build: str,
    preset: str | None = None,
    template_dir: Path | None = None,
    **where,
) -> Trial:
    """The trial at coded coordinates ``coded``."""
    coded = np.asarray(coded, dtype=float)
    values = experiment.space.as_dict(experiment.space.to_physical(coded[None, :])[0])
    return Trial(
        coded,
        values,
        tuple(specs(experiment, values, build=build, preset=preset, template_dir=template_dir)),
        **where,
    )


def specs(
    experiment: Experiment,
    values: dict[str, float],
    *,
    build: str,
    preset: str | None = None,
    template_dir: Path | None = None,
) -> list[dict]:
    """The specs of one trial's runs at ``values`` (SI), one per measurement."""
    return [
        spec(experiment, m, values, build=build, preset=preset, template_dir=template_dir)
        for m in experiment.measurements
    ]


def spec(
    experiment: Experiment,
    measurement: Measurement,
    values: dict[str, float],
    *,
    build: str,
    preset: str | None = None,
    template_dir: Path | None = None,
) -> dict:
    """The spec of one measurement's run at ``values`` (SI): the experiment's material at the
    preset's particle size, seed and numerics, the measurement's rig and settings."""
    preset = preset or experiment.preset
    material = experiment.material(values).at_size(
        sphere_radius(preset), where=f"{experiment.path}: material"
    )
    return measurement.rig.spec(
        measurement.settings,
        material,
        preset=preset,
        seed=insertion_seed(experiment, values),
        numerics=experiment.numerics,
        build=build,
        template_dir=template_dir,
    )


#: a per-trial seed lies in [PER_TRIAL_BASE, MAX_SEED]: apart from the small seeds a user gives
#: (the experiment's, a twin's, the replicates' next ones)
PER_TRIAL_BASE = 1000


def insertion_seed(experiment: Experiment, values: Mapping[str, float]) -> int:
    """The particle insertion seed of a trial at ``values`` (SI): the experiment's seed
    (``[calibration] seeds = "common"``), or one derived from it and the trial's parameter values
    ("per-trial"): the same point and seed give the same seed on every resume, another point
    another realisation of the bed, and the replicates of ``calib noise`` (seeds S, S + 1, ...)
    at one point differ."""
    if experiment.seeds == "common":
        return experiment.seed
    names = experiment.space.names
    key = repr((experiment.seed, [(n, float(values[n]).hex()) for n in names]))
    digest = hashlib.sha256(key.encode()).digest()
    return PER_TRIAL_BASE + int.from_bytes(digest[:8], "big") % (MAX_SEED + 1 - PER_TRIAL_BASE)


def trial_id(trial_specs: Sequence[dict]) -> str:
    """A trial's identity: its run's id (one measurement), else a hash of its runs' ids."""
    ids = [run_id(s) for s in trial_specs]
    if len(ids) == 1:
        return ids[0]
    return hashlib.sha256(" ".join(ids).encode()).hexdigest()[:16]


def responses(experiment: Experiment, results: Sequence[dict | None]) -> dict:
    """status, reason, wall time (the sum over its distinct runs) and every response of one trial
    (NaN where a run failed or is missing); ok only when every run is, the reason the first failed
    run's (named)."""
    row: dict = {"status": "ok", "reason": "", "wall_time_s": 0.0}
    timed: set = set()  # a run two measurements share is timed once
    for m, result in zip(experiment.measurements, results, strict=True):
        r = m.rig.responses(result)
        row.update(
            m.named({k: v for k, v in r.items() if k not in ("status", "reason", "wall_time_s")})
        )
        rid = (result or {}).get("run_id", id(result))
        if r["status"] != "missing" and rid not in timed:
            timed.add(rid)
            row["wall_time_s"] += r.get("wall_time_s", math.nan)
        if r["status"] != "ok" and row["status"] == "ok":
            row["status"] = r["status"]
            row["reason"] = f"{m.name}: {r['reason']}" if m.name else r["reason"]
    return row


def targets(experiment: Experiment, preset: str | None = None) -> dict[str, float]:
    """The measured numbers the trials are compared with, keyed like their responses."""
    return {
        k: v
        for m in experiment.measurements
        for k, v in m.named(
            m.rig.targets(m.measured, m.settings, preset or experiment.preset)
        ).items()
    }


def target_uncertainty(experiment: Experiment, preset: str | None = None) -> dict[str, float]:
    """Each target's standard uncertainty as a coefficient of variation (about the standard
    deviation of its logarithm), keyed like the targets: ``[measured.uncertainty]``'s (a standard
    deviation over the target's value), else the rig's default for a real instrument's value
    (``default_uncertainty``); a target with neither has none here."""
    all_targets = targets(experiment, preset)
    out: dict[str, float] = {}
    for m in experiment.measurements:
        own = m.own(all_targets)
        u = {k: v for k, v in m.rig.default_uncertainty(m.measured).items() if k in own}
        for name, (kind, value) in m.uncertainty.items():
            if kind == "cv":
                u[name] = value
            elif own.get(name):
                u[name] = value / abs(own[name])
        out.update(m.named(u))
    return out


def errors(experiment: Experiment, row: Mapping, trial_targets: Mapping) -> dict[str, float]:
    """Each error of a trial's responses against the targets (NaN where one cannot be computed)."""
    return {
        k: v
        for m in experiment.measurements
        for k, v in m.named(m.rig.errors(m.own(row), m.own(trial_targets))).items()
    }


def score(
    experiment: Experiment, errs: Mapping[str, float], tolerances: Mapping[str, float]
) -> float:
    """The largest error / tolerance over the errors that have a target (inf when none has): <= 1
    means the trial meets every target."""
    present = [
        errs[e] / tolerances[key]
        for e, (key, _) in experiment.error_tolerances.items()
        if e in errs and not math.isnan(errs[e])
    ]
    return max(present) if present else math.inf


def verdicts(
    experiment: Experiment,
    responses: Mapping[str, np.ndarray],
    trial_targets: Mapping,
    tolerances: Mapping[str, float],
    rows: int,
) -> np.ndarray:
    """The score of each of ``rows`` rows of responses (``{response: array}``), inf where an error
    that has a target cannot be computed (a response no model predicts never counts as met); an
    error without a target (a measurement of the specific energy alone has no BFE) does not count,
    as in ``score``."""
    errs, targeted = {}, []
    for m in experiment.measurements:
        own = m.own(trial_targets)
        errs.update(m.named(m.rig.errors_table(m.own(responses), own, rows)))
        at_targets = m.rig.errors_table({k: np.array([v]) for k, v in own.items()}, own, 1)
        targeted += [m.key(e) for e, v in at_targets.items() if np.isfinite(v[0])]
    ratios = [
        errs[e] / tolerances[key]
        for e, (key, _) in experiment.error_tolerances.items()
        if e in targeted
    ]
    if not ratios:
        return np.full(rows, math.inf)
    ratios = np.array(ratios)
    return np.where(np.isnan(ratios).any(axis=0), math.inf, ratios.max(axis=0))


def judge(
    experiment: Experiment, row: Mapping, trial_targets: Mapping, tolerances: Mapping[str, float]
) -> tuple[dict[str, float], float]:
    """A trial's errors and score against the targets (NaN errors and an infinite score unless its
    status is ok)."""
    if row["status"] != "ok":
        return dict.fromkeys(experiment.error_tolerances, np.nan), math.inf
    errs = errors(experiment, row, trial_targets)
    return errs, score(experiment, errs, tolerances)


def residual_terms(
    experiment: Experiment, trial_targets: Mapping, tolerances: Mapping, known
) -> list[tuple[str, float, float]]:
    """(response, target, scale) of every residual a model of the responses ``known`` can give."""
    known = dict.fromkeys(known)
    return [
        (m.key(r), target, scale)
        for m in experiment.measurements
        for r, target, scale in m.rig.residual_terms(
            m.own(trial_targets), m.own(tolerances), set(m.own(known))
        )
    ]


def simulated_targets(experiment: Experiment) -> set[str]:
    """The targets that are themselves one simulation (they carry the run-to-run scatter)."""
    return {m.key(t) for m in experiment.measurements for t in m.rig.simulated_targets(m.measured)}


def fingerprint(experiment: Experiment) -> dict:
    """Every measurement's rig settings, for the calibration's fingerprint (the unnamed one: its
    rig's settings table)."""
    ms = experiment.measurements
    if len(ms) == 1 and not ms[0].name:
        return {ms[0].rig.settings_table: ms[0].rig.fingerprint(ms[0].settings)}
    return {
        "measurements": {m.name: {"rig": m.rig.name, **m.rig.fingerprint(m.settings)} for m in ms}
    }


def plot_calibration(
    experiment: Experiment,
    root: Path,
    history,
    best_dirs: Sequence[Path],
    trial_targets: Mapping,
    tolerances: Mapping,
) -> None:
    """Each measurement's rig's plots of the calibration (a named measurement's in its folder)."""
    for m, best_dir in zip(experiment.measurements, best_dirs, strict=True):
        head = f"{m.name}."
        own = history.rename(
            columns={c: c[len(head) :] for c in history.columns if m.name and c.startswith(head)}
        )
        out = Path(root) / m.name if m.name else Path(root)
        out.mkdir(parents=True, exist_ok=True)
        m.rig.plot_calibration(
            out, own, best_dir, m.measured, m.own(trial_targets), m.own(tolerances)
        )


def run_trials(
    workspace, trial_specs: Sequence[Sequence[dict]], **runner
) -> tuple[RunReport, list[list]]:
    """Run every trial's runs (each run once, whichever trials share it) on the runner; returns the
    runner's report and, per trial, its runs' results in measurement order."""
    report = run_specs(workspace, [s for specs in trial_specs for s in specs], **runner)
    grouped, i = [], 0
    for t in trial_specs:
        grouped.append(list(report.results[i : i + len(t)]))
        i += len(t)
    return report, grouped


def first_spec(
    experiment: Experiment,
    values: dict[str, float],
    *,
    build: str,
    preset: str | None = None,
    template_dir: Path | None = None,
) -> dict:
    """The spec of the experiment's first measurement's run at ``values`` (SI)."""
    return spec(
        experiment,
        experiment.measurements[0],
        values,
        build=build,
        preset=preset,
        template_dir=template_dir,
    )
