"""``calib twin``: a twin experiment, one simulation whose outputs stand in for measurements.

The parameters not given are drawn uniformly in the coded space with the seed.  The new experiment
directory is the original experiment with its ``[measured]`` section replaced by the run's
observables (the rig's ``twin_measurement``: for the FT4, the poured bulk density and the curve),
and the truth in ``truth.toml``: a calibration set-up can be checked
against a known answer before paying for experiments.

An experiment with several measurements (``[[measurements]]``) keeps its structure: the trial's
runs are simulated (a run the measurements share, once), and each measurement's measured table is
replaced by the twin's values of the keys it had (all its rig gives, where it had none), its
curve (if any) written as ``<name>_ft4.csv``.

The twin run inserts its particles with another random seed than the experiment's (the
experiment's seed + 1 unless given): a measured sample is another realisation of the powder than
any simulation of it, and a calibration that found the truth must not reproduce the target's
particle-for-particle noise.

With ``replicates`` K > 1 the target is what an instrument's average would be: K runs at the
truth, insertion seeds S, S + 1, ..., S + K - 1, their responses averaged (a curve point by point)
and each response's standard error (the replicates' standard deviation over the root of K)
written as ``[measured.uncertainty]``, so that the posterior counts that, not one run's scatter,
as the target's own.  A single run (K = 1) is the pessimistic case: one draw.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd
import tomlkit
from tomlkit.items import Comment, Table, Whitespace

from ..config.experiment import Experiment, load_experiment
from ..errors import CalibError, RunFailed
from ..material.particles import check_seed
from ..parameters import ParameterSpace
from ..runs.workspace import atomic_write_text
from .simulate import simulate


def draw_values(experiment: Experiment, given: dict[str, float], seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    coded = rng.uniform(-1.0, 1.0, size=len(experiment.space))
    values = experiment.space.as_dict(experiment.space.to_physical(coded[None, :])[0])
    values.update(given)
    return values


def twin_experiment_toml(
    text: str, name: str, measured: Mapping[str, object], comments: tuple[str, ...] = ()
) -> str:
    """``experiment.toml`` text with the top-level ``name`` and the ``[measured]`` table replaced.

    Edited with tomlkit, so everything else, the user's comments included, is kept as written.  The
    new ``[measured]`` takes the old one's place (else goes last); the comments that followed the
    old table's last key (they head the next table) are kept after the new keys.
    """
    doc = tomlkit.parse(text)
    doc["name"] = name
    table = tomlkit.table()
    for line in comments:
        table.add(tomlkit.comment(line))
    for key, value in measured.items():
        table.add(key, value)
    old = doc.get("measured")
    if isinstance(old, Table):
        body = old.value.body
        last_key = max((i for i, (key, _) in enumerate(body) if key is not None), default=-1)
        trailing = [
            item
            for key, item in body[last_key + 1 :]
            if key is None and isinstance(item, Comment | Whitespace)
        ]
        for item in trailing:
            table.add(item)
        doc["measured"] = table
        new_body = doc["measured"].value.body
        if (
            trailing
            and isinstance(trailing[-1], Comment)
            and isinstance(new_body[-1][1], Whitespace)
        ):
            # tomlkit's blank line after a replaced table would part the comment from its table
            new_body.pop()
    else:
        if old is not None:
            del doc["measured"]
        doc.add("measured", table)
    return tomlkit.dumps(doc)


def truth_toml(
    space: ParameterSpace,
    values: Mapping[str, float],
    result: Mapping[str, object],
    insertion_seed: int,
    seed: int,
    main_responses: tuple[str, ...],
) -> str:
    """``truth.toml``: the twin's parameters in the experiment's display units, its responses."""
    doc = tomlkit.document()
    doc.add(tomlkit.comment("the parameters of the twin simulation, in the experiment's units"))
    parameters = tomlkit.table()
    for p in space:
        parameters.add(
            p.name,
            tomlkit.item(float(values[p.name]) / p.display_factor).comment(
                p.display_unit or p.unit
            ),
        )
    responses = tomlkit.table()
    for name in main_responses:
        responses.add(name, float(result[name]))
    responses.add("run_id", str(result["run_id"]))
    responses.add(
        "insertion_seed",
        tomlkit.item(int(insertion_seed)).comment(f"the calibration's runs use seed = {seed}"),
    )
    doc.add("parameters", parameters)
    doc.add("responses", responses)
    return tomlkit.dumps(doc)


def measurements_toml(text: str, name: str, measured: list[Mapping[str, object]]) -> str:
    """``experiment.toml`` text with ``name`` and each ``[[measurements]]`` entry's ``measured``
    table replaced (in order), everything else kept as written."""
    doc = tomlkit.parse(text)
    doc["name"] = name
    for entry, table in zip(doc["measurements"], measured, strict=True):
        new = tomlkit.table()
        for key, value in table.items():
            new.add(key, value)
        entry["measured"] = new
    return tomlkit.dumps(doc)


def _mean(values: list):
    """The mean of the replicates' values of one key: numbers averaged over the finite ones,
    tables key by key, anything else the first's."""
    first = values[0]
    if isinstance(first, dict):
        return {k: _mean([v.get(k) for v in values if isinstance(v, dict)]) for k in first}
    if isinstance(first, (int, float)) and not isinstance(first, bool):
        finite = [float(v) for v in values if isinstance(v, (int, float)) and np.isfinite(v)]
        return float(np.mean(finite)) if finite else math.nan
    return first


def mean_run(
    rig, run_dirs: list[Path], results: list[dict], into: Path
) -> tuple[Path, dict, dict[str, float]]:
    """K replicate runs as one: a run directory ``into`` holding each of the rig's twin curves
    averaged row by row (the runs follow one prescribed motion or stress programme, so their
    rows match; a curve of another length is refused; a run's other CSV files, such as a
    velocity profile over a bed of its own height, are not the twin's and are left out), their
    results averaged (``_mean``), and each response's standard error over the replicates."""
    into.mkdir(parents=True, exist_ok=True)
    for name in rig.twin_curves:
        csv = Path(run_dirs[0]) / name
        frames = [pd.read_csv(Path(d) / name, comment="#") for d in run_dirs]
        if any(f.shape != frames[0].shape for f in frames):
            raise CalibError(
                "the replicates' curves differ in length; a mean curve needs the same rows",
                path=csv,
            )
        numeric = frames[0].select_dtypes("number").columns
        mean = frames[0].copy()
        mean[numeric] = np.mean([f[numeric].to_numpy(float) for f in frames], axis=0)
        mean.to_csv(into / csv.name, index=False, float_format="%.9g")
    result = {k: _mean([r.get(k) for r in results]) for k in results[0]}
    result["run_id"] = ", ".join(str(r["run_id"]) for r in results)
    responses = [rig.responses_of(r) for r in results]
    errors = {}
    for name in responses[0]:
        v = np.array([r.get(name, math.nan) for r in responses], dtype=float)
        v = v[np.isfinite(v)]
        if len(v) >= 2:
            errors[name] = float(np.std(v, ddof=1) / math.sqrt(len(v)))
    return into, result, errors


def uncertainty_table(errors: Mapping[str, float]):
    """``[measured.uncertainty]``: each response's standard error as ``{ std = ... }``."""
    table = tomlkit.table()
    for name, se in errors.items():
        item = tomlkit.inline_table()
        item.update({"std": float(f"{se:.6g}")})
        table.add(name, item)
    return table


def _replicated(
    sample: Experiment,
    values: dict[str, float],
    workspace: Path,
    binary: str,
    replicates: int,
    tmp: Path,
    *,
    measurement=None,
    timeout_s: float | None = None,
    progress: bool = False,
    on_start_of=None,
) -> tuple[Path, dict, dict[str, float], list[dict]]:
    """The twin's run of a measurement (``replicates`` of them, averaged: ``mean_run``); raises
    RunFailed naming the first that failed.  ``on_start_of(k)`` is the k-th replicate's
    ``on_start`` (k from 1)."""
    dirs, results = [], []
    for i in range(replicates):
        run_dir, result = simulate(
            dataclasses.replace(sample, seed=sample.seed + i),
            values,
            workspace,
            binary,
            measurement=measurement,
            timeout_s=timeout_s,
            progress=progress,
            on_start=None if on_start_of is None else on_start_of(i + 1),
        )
        if result.get("status") != "ok":
            which = f" at insertion seed {sample.seed + i}" if replicates > 1 else ""
            raise RunFailed(
                f"the twin simulation{which} failed ({result.get('reason')}); try another --seed",
                path=run_dir,
            )
        dirs.append(run_dir)
        results.append(result)
    if replicates == 1:
        return dirs[0], results[0], {}, results
    rig = (measurement or sample.measurements[0]).rig
    name = measurement.name if measurement is not None and measurement.name else "measured"
    mean_dir, mean, errors = mean_run(rig, dirs, results, tmp / f".mean_{name}")
    return mean_dir, mean, errors, results


def _source(experiment: Experiment, result: dict, replicates: int) -> str:
    if replicates == 1:
        return f"twin: calib twin of {experiment.name}, run {result['run_id']} (truth.toml)"
    return (
        f"twin: calib twin of {experiment.name}, the mean of {replicates} runs "
        f"({result['run_id']}) (truth.toml)"
    )


def _measurement_tables(
    experiment: Experiment,
    values: dict[str, float],
    sample: Experiment,
    workspace: Path,
    binary: str,
    timeout_s: float | None,
    tmp: Path,
    progress: bool = False,
    announce: Callable[[str], None] | None = None,
    replicates: int = 1,
) -> tuple[list[dict], dict]:
    """Each measurement's new measured table, and the trial's responses keyed like its columns."""

    tables, combined, run_ids, seen = [], {}, [], set()
    total = len(sample.measurements)
    for i, (m, entry) in enumerate(
        zip(sample.measurements, experiment.raw["measurements"], strict=True), start=1
    ):
        name = m.name
        try:
            run_dir, result, errors, _ = _replicated(
                sample,
                values,
                workspace,
                binary,
                replicates,
                tmp,
                measurement=m,
                timeout_s=timeout_s,
                progress=progress,
                on_start_of=lambda k, i=i, name=name: _starting(
                    announce, i, total, name, k, replicates
                ),
            )
        except RunFailed as exc:
            raise RunFailed(f"measurement {name}: {exc.detail}", path=exc.path) from None
        _done(announce, i, total, result)
        full = m.rig.twin_measurement(run_dir, result, tmp, name=name)
        had = [k for k in entry.get("measured", {}) if k != "source"]
        # one curve given in either form (a file, or its columns as lists) counts as the other form
        for key, columns in getattr(m.rig, "measured_forms", {}).items():
            if key in full and any(c in had for c in columns):
                had.append(key)
        kept = {k: v for k, v in full.items() if not had or k in had}
        if (
            had and not kept
        ):  # none of its keys is the twin's form (a curve given as lists): the twin's own
            kept = dict(full)
        for k, v in full.items():  # a file the measurement does not keep is not left behind
            if k not in kept and isinstance(v, str) and (tmp / v).is_file():
                (tmp / v).unlink()
        tables.append(
            {
                "source": _source(experiment, result, replicates),
                **kept,
                **({"uncertainty": uncertainty_table(errors)} if errors else {}),
            }
        )
        for k in m.rig.main_responses:  # each response once: measurements sharing a run repeat it
            if k in result and (k, result[k]) not in seen:
                seen.add((k, result[k]))
                combined[m.key(k)] = result[k]
        if result["run_id"] not in run_ids:
            run_ids.append(result["run_id"])
    combined["run_id"] = ", ".join(run_ids)
    return tables, combined


def _starting(
    announce: Callable[[str], None] | None,
    i: int,
    total: int,
    name: str | None,
    replicate: int = 1,
    replicates: int = 1,
):
    def on_start(run_dir: Path, reused: bool) -> None:
        if announce is not None:
            what = f" (measurement {name})" if name else ""
            which = f", replicate {replicate}/{replicates}" if replicates > 1 else ""
            how = "reused, finished earlier" if reused else "running"
            announce(f"twin run {i}/{total}{what}{which}: {run_dir} ({how})")

    return on_start


def _done(announce: Callable[[str], None] | None, i: int, total: int, result: dict) -> None:
    if announce is not None:
        announce(f"twin runs done {i}/{total} (the last one {result.get('status')})")


def make_twin(
    experiment: Experiment,
    out: Path,
    values: dict[str, float],
    workspace: Path,
    binary: str,
    *,
    timeout_s: float | None = None,
    insertion_seed: int | None = None,
    progress: bool = False,
    announce: Callable[[str], None] | None = None,
    replicates: int = 1,
) -> tuple[Path, dict]:
    """Write the twin experiment ``out``: one simulation per measurement at ``values`` (its run
    directories in ``workspace``), their outputs as its measured data.  ``progress``: each run's
    status line on stderr; ``announce`` is given a line as each run starts (its run directory, runs
    done / total) and ends."""
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise CalibError("the output directory exists and is not empty", path=out)
    insertion_seed = experiment.seed + 1 if insertion_seed is None else insertion_seed
    check_seed(insertion_seed, "insertion_seed")
    if replicates < 1:
        raise CalibError(f"must be at least 1, got {replicates}", field="--replicates")
    if insertion_seed <= experiment.seed < insertion_seed + replicates:
        raise CalibError(
            "the twin's insertion seeds must differ from the experiment's seed "
            f"({experiment.seed}); give another --insertion-seed",
            field="seed",
        )
    sample = dataclasses.replace(experiment, seed=insertion_seed)
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    if "measurements" in experiment.raw:  # [[measurements]]: each one's measured table
        tables, result = _measurement_tables(
            experiment,
            values,
            sample,
            workspace,
            binary,
            timeout_s,
            tmp,
            progress,
            announce,
            replicates,
        )
        text = measurements_toml(experiment.path.read_text(), out.name, tables)
        main = tuple(k for k in result if k != "run_id")
    else:
        try:
            run_dir, result, errors, _ = _replicated(
                sample,
                values,
                workspace,
                binary,
                replicates,
                tmp,
                timeout_s=timeout_s,
                progress=progress,
                on_start_of=lambda k: _starting(announce, 1, 1, None, k, replicates),
            )
        except RunFailed:
            shutil.rmtree(tmp)
            raise
        _done(announce, 1, 1, result)
        measured = {
            "source": _source(experiment, result, replicates),
            **experiment.measurements[0].rig.twin_measurement(run_dir, result, tmp),
            **({"uncertainty": uncertainty_table(errors)} if errors else {}),
        }
        note = ("TWIN TARGET written by calib twin: a simulation at the parameters in truth.toml",)
        text = twin_experiment_toml(experiment.path.read_text(), out.name, measured, note)
        main = experiment.measurements[0].rig.main_responses
    atomic_write_text(tmp / "experiment.toml", text)
    atomic_write_text(
        tmp / "truth.toml",
        truth_toml(experiment.space, values, result, insertion_seed, experiment.seed, main),
    )
    for mean_dir in tmp.glob(".mean_*"):  # the averaged runs' curves: their tables have them
        shutil.rmtree(mean_dir)
    # copy any other file the experiment refers to (nothing else is needed for the twin)
    load_experiment(tmp)  # the new experiment must load
    if out.exists():
        out.rmdir()
    tmp.rename(out)
    return out, result
