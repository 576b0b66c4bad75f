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
"""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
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
) -> tuple[list[dict], dict]:
    """Each measurement's new measured table, and the trial's responses keyed like its columns."""

    tables, combined, run_ids, seen = [], {}, [], set()
    total = len(sample.measurements)
    for i, (m, entry) in enumerate(
        zip(sample.measurements, experiment.raw["measurements"], strict=True), start=1
    ):
        name = m.name
        run_dir, result = simulate(
            sample,
            values,
            workspace,
            binary,
            measurement=m,
            timeout_s=timeout_s,
            progress=progress,
            on_start=_starting(announce, i, total, name),
        )
        _done(announce, i, total, result)
        if result.get("status") != "ok":
            raise RunFailed(
                f"the twin simulation of measurement {name} failed ({result.get('reason')}); try "
                "another --seed",
                path=run_dir,
            )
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
                "source": (
                    f"twin: calib twin of {experiment.name}, run {result['run_id']} (truth.toml)"
                ),
                **kept,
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


def _starting(announce: Callable[[str], None] | None, i: int, total: int, name: str | None):
    def on_start(run_dir: Path, reused: bool) -> None:
        if announce is not None:
            what = f" (measurement {name})" if name else ""
            how = "reused, finished earlier" if reused else "running"
            announce(f"twin run {i}/{total}{what}: {run_dir} ({how})")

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
    if insertion_seed == experiment.seed:
        raise CalibError(
            "the twin's insertion seed must differ from the experiment's seed", field="seed"
        )
    sample = dataclasses.replace(experiment, seed=insertion_seed)
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    if "measurements" in experiment.raw:  # [[measurements]]: each one's measured table
        tables, result = _measurement_tables(
            experiment, values, sample, workspace, binary, timeout_s, tmp, progress, announce
        )
        text = measurements_toml(experiment.path.read_text(), out.name, tables)
        main = tuple(k for k in result if k != "run_id")
    else:
        run_dir, result = simulate(
            sample,
            values,
            workspace,
            binary,
            timeout_s=timeout_s,
            progress=progress,
            on_start=_starting(announce, 1, 1, None),
        )
        _done(announce, 1, 1, result)
        if result.get("status") != "ok":
            shutil.rmtree(tmp)
            raise RunFailed(
                f"the twin simulation failed ({result.get('reason')}); try another --seed",
                path=run_dir,
            )
        measured = {
            "source": f"twin: calib twin of {experiment.name}, run {result['run_id']} (truth.toml)",
            **experiment.measurements[0].rig.twin_measurement(run_dir, result, tmp),
        }
        note = ("TWIN TARGET written by calib twin: a simulation at the parameters in truth.toml",)
        text = twin_experiment_toml(experiment.path.read_text(), out.name, measured, note)
        main = experiment.measurements[0].rig.main_responses
    atomic_write_text(tmp / "experiment.toml", text)
    atomic_write_text(
        tmp / "truth.toml",
        truth_toml(experiment.space, values, result, insertion_seed, experiment.seed, main),
    )
    # copy any other file the experiment refers to (nothing else is needed for the twin)
    load_experiment(tmp)  # the new experiment must load
    if out.exists():
        out.rmdir()
    tmp.rename(out)
    return out, result
