"""``calib twin``: a twin experiment, one simulation whose outputs stand in for measurements.

The parameters not given are drawn uniformly in the coded space with the seed.  The new experiment
directory is the original experiment with its ``[measured]`` section replaced by the run's poured
bulk density and FT4 curve, and the truth in ``truth.toml``: a calibration set-up can be checked
against a known answer before paying for experiments.

The twin run inserts its particles with another random seed than the experiment's (the
experiment's seed + 1 unless given): a measured sample is another realisation of the powder than
any simulation of it, and a calibration that found the truth must not reproduce the target's
particle-for-particle noise.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import CalibError
from .experiment import Experiment, load_experiment
from .runs.workspace import atomic_write_text
from .simulate import simulate


def draw_values(experiment: Experiment, given: dict[str, float], seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    coded = rng.uniform(-1.0, 1.0, size=len(experiment.space))
    values = experiment.space.as_dict(experiment.space.to_physical(coded[None, :])[0])
    values.update(given)
    return values


def make_twin(experiment: Experiment, out: Path, values: dict[str, float], workspace: Path, binary: str, *,
              timeout_s: float | None = None, insertion_seed: int | None = None) -> tuple[Path, dict]:
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise CalibError("the output directory exists and is not empty", path=out)
    insertion_seed = experiment.seed + 1 if insertion_seed is None else insertion_seed
    if insertion_seed == experiment.seed:
        raise CalibError("the twin's insertion seed must differ from the experiment's seed", field="seed")
    sample = dataclasses.replace(experiment, seed=insertion_seed)
    run_dir, result = simulate(sample, values, workspace, binary, timeout_s=timeout_s)
    if result.get("status") != "ok":
        raise CalibError(f"the twin simulation failed ({result.get('reason')}); try another --seed", path=run_dir)
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    text = experiment.path.read_text()
    text = re.sub(r"(?ms)^\[measured\].*?(?=^\[|\Z)", "", text).rstrip() + "\n"
    text = re.sub(r'(?m)^name\s*=.*$', f'name = "{out.name}"', text)
    curve = pd.read_csv(run_dir / "ft4.csv")
    with open(tmp / "measured_ft4.csv", "w") as fh:
        fh.write(f"# TWIN TARGET, not an instrument measurement: calib run {result['run_id']} at the parameters in truth.toml\n")
        curve[["height_mm", "torque_mNm", "force_N"]].to_csv(fh, index=False, float_format="%.9g")
    text += ("\n[measured]\n"
             f'source = "twin: calib twin of {experiment.name}, run {result["run_id"]} (truth.toml)"\n'
             f"bulk_density_g_ml = {result['bulk_density_g_ml']!r}\n"
             'curve = "measured_ft4.csv"\n')
    (tmp / "experiment.toml").write_text(text)
    truth = ["# the parameters of the twin simulation, in the experiment's units", "[parameters]"]
    for p in experiment.space:
        truth.append(f"{p.name} = {values[p.name] / p.display_factor!r}  # {p.display_unit or p.unit}")
    truth += ["", "[responses]", f"bfe_mJ = {result['bfe_mJ']!r}", f"bulk_density_g_ml = {result['bulk_density_g_ml']!r}",
              f'run_id = "{result["run_id"]}"',
              f"insertion_seed = {insertion_seed}  # the calibration's runs use seed = {experiment.seed}"]
    atomic_write_text(tmp / "truth.toml", "\n".join(truth) + "\n")
    # copy any other file the experiment refers to (nothing else is needed for the twin)
    load_experiment(tmp)  # the new experiment must load
    if out.exists():
        out.rmdir()
    tmp.rename(out)
    return out, result
