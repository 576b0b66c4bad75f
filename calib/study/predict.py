"""``calib predict``: what a calibration says about another process.

The calibrated experiment's posterior (``posterior.csv`` in its workspace) is a set of parameter
points that all match its measurements.  A *target* experiment (another rig, or the same one) is
run at N of them, drawn with a seed: each point's material is the calibrated experiment's (its
``[material]`` and ``[numerics]``, the point's parameters), run on the target's rig and settings.
The spread of the target's observables over the points is the posterior predictive; K replicates
(insertion seeds) at the posterior median measure the runs' own scatter inside it.  The same over
N points drawn uniformly from the calibration's box (``prior=True``) is the prior predictive: the
ratio of the two 90 % widths says how much the calibration narrowed the prediction.

The target's own ``[parameters]`` that the posterior does not cover are held at the centre of the
target's box (named in the output); the target's ``[material]`` must agree with the calibrated
material wherever it gives a value, and a target parameter that the calibration fixes takes the
calibrated value (refused when that lies outside the target's box).

Written to ``WORKSPACE/predict/<target name>/`` (or ``out``): ``predictive.csv`` (one row per
point: its parameters, in the calibrated experiment's units, and the target's observables),
``replicates.csv``, ``predictive.json`` and ``predictive.png``; with ``prior=True`` the same files
with a ``prior_`` prefix.  The runs are ordinary runs in the workspace: each once, resumed after an
interruption, a failure recorded.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..config.experiment import PARTICLE_KEYS, Experiment
from ..errors import CalibError
from ..material.catalogue import CATALOGUE
from ..report.predict import plot_predict
from ..runner.backends.local import Backend
from ..runs.liggghts import build_id
from ..runs.spec import normalise
from ..runs.workspace import Workspace, atomic_write_csv, atomic_write_json
from . import trial as trials
from .evaluate import read_points
from .noise import replicate_specs

POSTERIOR = "posterior.csv"
PROPOSALS = "proposals.json"
#: the quantiles of the 90 % interval
LOW, HIGH = 5.0, 95.0
#: a normal 90 % interval is this many standard deviations either side
Z90 = 1.6448536269514722


@dataclass
class Plan:
    """What a prediction runs: the points (SI), where they came from, the median point, the
    experiment the runs are made of, and what the target's parameters were set to."""

    source: Experiment
    target: Experiment
    merged: Experiment  # the target's rig and measurements with the calibrated material
    prior: bool
    points: list[dict[str, float]]
    rows: list[int]  # each point's row in posterior.csv (its draw number for the prior)
    median: dict[str, float]
    preset: str
    held: dict[str, float] = field(default_factory=dict)  # target parameters at the box centre
    from_calibration: dict[str, float] = field(default_factory=dict)  # fixed by the calibration
    notes: list[str] = field(default_factory=list)


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-300)


def check_workspace(source: Experiment, workspace: Path) -> None:
    """Refuse a workspace whose calibration was of another experiment (its ``proposals.json``
    records the parameters' box and the fixed material)."""
    path = Path(workspace) / PROPOSALS
    if not path.is_file():
        return
    try:
        recorded = json.loads(path.read_text()).get("experiment", {})
    except (json.JSONDecodeError, AttributeError):
        return
    now = normalise(
        {
            "parameters": {
                p.name: {"low": p.low, "high": p.high, "scale": p.scale} for p in source.space
            },
            "material": {"model": source.material_model, **source.fixed},
        }
    )
    for key in ("parameters", "material"):
        if key in recorded and recorded[key] != now[key]:
            raise CalibError(
                f"this workspace calibrated another {key} table than {source.path}'s; give the "
                "experiment it calibrated (or its --workspace)",
                path=path,
                field=key,
            )


def merge(source: Experiment, target: Experiment) -> tuple[Experiment, dict, dict, list[str]]:
    """The target's rig and measurements with the calibrated material: the experiment whose
    trials a prediction runs (its parameters the source's), the target parameters held at their
    centre and those the calibration fixes (SI), and notes.  A conflict is a CalibError."""
    t_path = target.path
    if target.material_model != source.material_model:
        raise CalibError(
            f"the target's rig takes contact model {target.material_model!r}, the calibrated "
            f"material is {source.material_model!r}",
            path=t_path,
            field="contact_model",
        )
    first, mine = source.measurements[0].settings, target.measurements[0].settings
    for key in PARTICLE_KEYS[1:]:
        a, b = getattr(first, key, None), getattr(mine, key, None)
        if a != b:
            raise CalibError(
                f"the target's particles have {key} {b!r}, the calibrated material's {a!r}",
                path=t_path,
                field=f"{target.measurements[0].rig.settings_table}.{key}",
            )
    calibrated = set(source.space.names)

    def related(name: str) -> str | None:
        """The calibration's parameter that sets the same property as ``name`` (or is it)."""
        for other in calibrated:
            if other == name or CATALOGUE[other].sets == name or CATALOGUE[name].sets == other:
                return other
        return None

    # the calibrated material away from its parameters (they vary from point to point)
    base = source.material(source.values_at()).values
    for name, value in target.fixed.items():
        other = related(name)
        if other is not None:
            raise CalibError(
                f"fixes {name}, which the calibration's posterior gives ({other}); remove it",
                path=t_path,
                field=f"material.{name}",
            )
        follows = []
        for p in source.space:
            lo = source.material(source.values_at({p.name: p.low})).values.get(name)
            hi = source.material(source.values_at({p.name: p.high})).values.get(name)
            if lo is not None and hi is not None and not _same(lo, hi):
                follows.append(p.name)
        if follows:
            raise CalibError(
                f"fixes {name}, which follows the calibrated {follows[0]}; remove it",
                path=t_path,
                field=f"material.{name}",
            )
        if name in base and not _same(base[name], value):
            raise CalibError(
                f"{value:g} differs from the calibrated material's {base[name]:g} (SI); the "
                "prediction runs the calibrated powder",
                path=t_path,
                field=f"material.{name}",
            )
    held, fixed_by_calibration, notes = {}, {}, []
    for p in target.space:
        if related(p.name) is not None:
            continue  # the posterior gives it
        if p.name in source.fixed:
            v = source.fixed[p.name]
            if not p.contains(v):
                unit = "" if (p.display_unit or p.unit) == "-" else f" {p.display_unit or p.unit}"
                raise CalibError(
                    f"the calibrated material fixes {p.name} = {v / p.display_factor:g}{unit}, "
                    "outside this range",
                    path=t_path,
                    field=f"parameters.{p.name}",
                )
            fixed_by_calibration[p.name] = v
            continue
        held[p.name] = target.space.center()[p.name]
    for name, v in held.items():
        p = target.space[name]
        unit = "" if (p.display_unit or p.unit) == "-" else f" {p.display_unit or p.unit}"
        notes.append(
            f"{name} is not calibrated: held at the centre of {target.name}'s box, "
            f"{v / p.display_factor:.4g}{unit}"
        )
    if target.numerics != source.numerics:
        notes.append(f"the runs use the calibration's [numerics], not {target.name}'s")
    fixed = {**target.fixed, **source.fixed, **held, **fixed_by_calibration}
    merged = dataclasses.replace(
        target,
        material_model=source.material_model,
        fixed=fixed,
        space=source.space,
        numerics=source.numerics,
    )
    return merged, held, fixed_by_calibration, notes


def draw(
    source: Experiment,
    workspace: Path,
    samples: int,
    seed: int,
    prior: bool,
) -> tuple[list[dict[str, float]], list[int], dict[str, float]]:
    """The points (SI), their rows and the median point: ``samples`` rows of the workspace's
    posterior.csv drawn without replacement with ``seed`` (all of them when it has fewer; the
    rows of a smaller ``samples`` are among a larger one's), or
    (``prior``) as many points uniform in the coded box; the median is the posterior's (over
    every row) or the box's centre."""
    rng = np.random.default_rng(seed)
    if prior:
        coded = rng.uniform(-1.0, 1.0, size=(samples, len(source.space)))
        phys = source.space.to_physical(coded)
        return [source.space.as_dict(r) for r in phys], list(range(samples)), source.values_at()
    path = Path(workspace) / POSTERIOR
    if not path.is_file():
        raise CalibError(
            "no posterior in this workspace: run calib posterior first (or predict with --prior)",
            path=path,
        )
    every = read_points(source, path)
    n = min(samples, len(every))
    # the first n of one permutation: a larger --samples adds rows to a smaller one's (and
    # reuses its runs)
    rows = sorted(int(i) for i in rng.permutation(len(every))[:n])
    table = np.array([[pt[p] for p in source.space.names] for pt in every])
    median = source.space.as_dict(np.median(table, axis=0))
    return [every[i] for i in rows], rows, median


def plan(
    source: Experiment,
    target: Experiment,
    workspace: Path,
    *,
    samples: int,
    seed: int,
    prior: bool = False,
    preset: str | None = None,
) -> Plan:
    """Everything a prediction runs, checked (a CalibError on bad input, before anything is
    written)."""
    if samples < 2:
        raise CalibError(f"needs at least 2 samples, got {samples}", field="--samples")
    if seed < 0:
        raise CalibError(f"must be a non-negative integer, got {seed}", field="--seed")
    preset = preset or target.preset
    for m in target.measurements:
        if m.rig.presets and preset not in m.rig.presets:
            raise CalibError(
                f"the {m.rig_name} rig has no {preset!r} preset; it has {', '.join(m.rig.presets)}",
                field="--preset",
            )
    check_workspace(source, workspace)
    merged, held, by_cal, notes = merge(source, target)
    points, rows, median = draw(source, workspace, samples, seed, prior)
    if not prior and len(points) < samples:
        notes.append(f"posterior.csv has {len(points)} rows: every one is a sample")
    return Plan(source, target, merged, prior, points, rows, median, preset, held, by_cal, notes)


@dataclass
class Prediction:
    plan: Plan
    table: pd.DataFrame  # one row per point
    replicates: pd.DataFrame  # one row per replicate
    summary: dict  # observable -> its numbers
    record: dict  # what predictive.json holds
    written: list[Path]
    failed: int
    #: per observable, the posterior predictive's 90 % width over the prior's (when both exist)
    ratio: dict = field(default_factory=dict)


def spread(values: np.ndarray) -> dict:
    """The finite values' count, median, 90 % interval (``LOW``-``HIGH`` percentiles), its width
    and standard deviation (NaN for fewer than two)."""
    v = values[np.isfinite(values)]
    if not len(v):
        return {"n": 0}
    out = {
        "n": int(len(v)),
        "median": float(np.median(v)),
        "low90": float(np.percentile(v, LOW)),
        "high90": float(np.percentile(v, HIGH)),
        "std": float(v.std(ddof=1)) if len(v) >= 2 else math.nan,
    }
    out["width90"] = out["high90"] - out["low90"]
    return out


def summarise(
    experiment: Experiment, table: pd.DataFrame, replicates: pd.DataFrame, targets: dict
) -> dict:
    """``summarise_columns`` over the experiment's observables."""
    return summarise_columns(
        experiment.response_names, experiment.observable_units, table, replicates, targets
    )


def summarise_columns(
    columns: list[str],
    units: dict[str, str],
    table: pd.DataFrame,
    replicates: pd.DataFrame,
    targets: dict,
) -> dict:
    """Per observable (a column of the tables): the predictive median and 90 % interval over the
    points, the runs' scatter (standard deviation of the replicates, and the normal 90 % width it
    gives), and the shares of the predictive's variance: the runs' (their variance over the
    points', at most 1) and the parameters' (the rest), with the parameters' part of the 90 %
    width (the predictive's width times the square root of their share)."""
    ok = table[table["status"] == "ok"] if len(table) else table
    rep_ok = replicates[replicates["status"] == "ok"] if len(replicates) else replicates
    out = {}
    for name in columns:
        s = spread(ok[name].to_numpy(dtype=float)) if name in ok else {"n": 0}
        entry = {"unit": units.get(name, ""), "predictive": s}
        r = spread(rep_ok[name].to_numpy(dtype=float)) if name in rep_ok else {"n": 0}
        run_std = r.get("std", math.nan)
        entry["runs"] = {
            "replicates": r["n"],
            "median": r.get("median", math.nan),
            "std": run_std,
            "width90": 2 * Z90 * run_std,
        }
        var = s.get("std", math.nan) ** 2
        if math.isfinite(var) and var > 0 and math.isfinite(run_std):
            runs_share = min(run_std**2 / var, 1.0)
            entry["runs_share"] = runs_share
            entry["parameters_share"] = 1.0 - runs_share
            entry["parameters_width90"] = s["width90"] * math.sqrt(1.0 - runs_share)
        else:
            entry["runs_share"] = entry["parameters_share"] = math.nan
            entry["parameters_width90"] = math.nan
        if name in targets and math.isfinite(targets[name]):
            entry["measured"] = float(targets[name])
        out[name] = entry
    return out


def names(prior: bool) -> dict[str, str]:
    """The files of a prediction (``prior_`` before each for the prior predictive; one plot)."""
    head = "prior_" if prior else ""
    return {
        "predictive": f"{head}predictive.csv",
        "replicates": f"{head}replicates.csv",
        "predictive_json": f"{head}predictive.json",
        "plot": "predictive.png",
    }


def _json_name(prior: bool) -> str:
    return "prior_predictive.json" if prior else "predictive.json"


def ratios(posterior: dict, prior: dict) -> dict[str, float]:
    """Per observable, the posterior predictive's 90 % width over the prior predictive's."""
    out = {}
    for name, e in posterior.get("observables", {}).items():
        a = e.get("predictive", {}).get("width90", math.nan)
        b = prior.get("observables", {}).get(name, {}).get("predictive", {}).get("width90")
        if b is not None and math.isfinite(a) and math.isfinite(b) and b > 0:
            out[name] = a / b
    return out


def predict(
    p: Plan,
    workspace: Path,
    *,
    replicates: int,
    binary: str,
    out: Path | None = None,
    backend: Backend | None = None,
    timeout_s: float | None = None,
    progress: bool = True,
) -> Prediction:
    """Run the plan's points and ``replicates`` insertion seeds at its median (the target's seed
    and the next ones), then write the files (see the module docstring)."""
    if replicates < 0 or replicates == 1:
        raise CalibError(
            f"needs 0 (no split) or at least 2 replicates, got {replicates}", field="--replicates"
        )
    exp = p.merged
    build = build_id(binary)
    specs = [trials.specs(exp, v, build=build, preset=p.preset) for v in p.points]
    seeds = [exp.seed + i for i in range(replicates)]
    rep_specs = replicate_specs(exp, p.median, seeds, build, p.preset) if replicates else []
    directory = Path(out) if out is not None else Path(workspace) / "predict" / p.target.name
    files = names(p.prior)
    with Workspace(workspace) as ws:
        _, results = trials.run_trials(
            ws,
            [*specs, *rep_specs],
            binary=binary,
            backend=backend,
            timeout_s=timeout_s or exp.timeout_s,
            progress=progress,
            label="prior samples" if p.prior else "samples",
        )
        rows = []
        for row, values, s, res in zip(p.rows, p.points, specs, results[: len(specs)], strict=True):
            r = trials.responses(exp, res)
            rows.append(
                {
                    "sample": len(rows) + 1,
                    ("draw" if p.prior else "posterior_row"): row,
                    **{q.label: values[q.name] / q.display_factor for q in exp.space},
                    "run_id": trials.trial_id(s),
                    "status": r["status"],
                    "reason": r["reason"],
                    **{k: r[k] for k in exp.response_names},
                }
            )
        table = pd.DataFrame(rows)
        reps = []
        for seed, s, res in zip(seeds, rep_specs, results[len(specs) :], strict=True):
            r = trials.responses(exp, res)
            reps.append(
                {
                    "insertion_seed": seed,
                    "run_id": trials.trial_id(s),
                    "status": r["status"],
                    "reason": r["reason"],
                    **{k: r[k] for k in exp.response_names},
                }
            )
        rep_table = pd.DataFrame(
            reps, columns=["insertion_seed", "run_id", "status", "reason", *exp.response_names]
        )
        measured = trials.targets(p.target, p.preset)
        summary = summarise(exp, table, rep_table, measured)
        record = {
            "source": str(p.source.path),
            "target": str(p.target.path),
            "kind": "prior predictive" if p.prior else "posterior predictive",
            "preset": p.preset,
            "samples": len(p.points),
            "failed": int((table["status"] != "ok").sum()),
            "median_point": {q.label: p.median[q.name] / q.display_factor for q in p.source.space},
            "replicate_seeds": seeds,
            "held_at_centre": {n: v / p.target.space[n].display_factor for n, v in p.held.items()},
            "fixed_by_calibration": {
                n: v / p.target.space[n].display_factor for n, v in p.from_calibration.items()
            },
            "notes": p.notes,
            "observables": summary,
        }
        written, ratio, other = write_tables(directory, p.prior, table, rep_table, record)
        plot_path = directory / files["plot"]
        post_rec = record if not p.prior else other
        prior_rec = record if p.prior else other
        plot_predict(
            finished(directory, prior=False) if post_rec else None,
            finished(directory, prior=True) if prior_rec else None,
            [n for n in exp.plotted_responses],
            exp.observable_units,
            measured,
            plot_path,
            title=f"{p.target.name} predicted from {p.source.name}",
        )
        written.append(plot_path)
    return Prediction(
        p, table, rep_table, summary, record, list(dict.fromkeys(written)), record["failed"], ratio
    )


def write_tables(
    directory: Path, prior: bool, table: pd.DataFrame, replicates: pd.DataFrame, record: dict
) -> tuple[list[Path], dict, dict | None]:
    """Write a prediction's predictive.csv, replicates.csv and predictive.json (``prior_`` before
    each for the prior predictive) to ``directory``.  When the other kind's predictive.json is
    there, of the same preset, each observable's width ratio goes into the posterior's record
    (this one, or the other file).  The files written, the ratios and the other kind's record."""
    files = names(prior)
    directory.mkdir(parents=True, exist_ok=True)
    other_path = directory / _json_name(not prior)
    other = json.loads(other_path.read_text()) if other_path.is_file() else None
    if other is not None and other.get("preset") != record.get("preset"):
        other = None  # another preset's prediction: not comparable, and left as it is
    written = [directory / files["predictive"], directory / files["replicates"]]
    atomic_write_csv(written[0], table)
    atomic_write_csv(written[1], replicates)
    ratio = {}
    if other is not None:
        post, pri = (other, record) if prior else (record, other)
        ratio = ratios(post, pri)
        if prior:  # the posterior's file gains the ratio
            other = {**other, "width_ratio_to_prior": ratio}
            atomic_write_json(other_path, other)
            written.append(other_path)
        else:
            record["width_ratio_to_prior"] = ratio
    atomic_write_json(directory / files["predictive_json"], record)
    written.insert(2, directory / files["predictive_json"])
    return written, ratio, other


def finished(directory: Path, *, prior: bool) -> pd.DataFrame | None:
    """The finished points of the prediction in ``directory`` (None: there is none)."""
    path = directory / names(prior)["predictive"]
    if not path.is_file():
        return None
    table = pd.read_csv(path)
    return table[table["status"] == "ok"]
