"""GrainLearning's iterative Bayesian filter on one calib experiment: the half of
``benchmarks/grainlearning_side.py`` that runs in GrainLearning's own virtual environment
(numpy < 2).

    OUT/venv/bin/python benchmarks/grainlearning_driver.py JOB.json

It imports GrainLearning and nothing of calib.  Each iteration's samples go to calib as a points
table; ``calib evaluate`` (the command in the job, run by calib's own Python) runs them as real
LIGGGHTS simulations and writes their responses, which become GrainLearning's simulation data.  The
job (written by the benchmark) gives the parameters' names, bounds and scales, the observables with
their measured values and relative noise, the samples per iteration, the iterations and the seed.
GrainLearning works in each parameter's own scale (log10 for a log parameter), as calib does.

Written: ``WORK/iter<k>_points.csv``, ``WORK/iter<k>_eval.csv`` (calib's), and ``WORK/result.json``:
per iteration its samples (the experiment's units), GrainLearning's posterior weights over them,
its sigma and its effective sample size.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from grainlearning import BayesianCalibration
from grainlearning.dynamic_systems import DynamicSystem

#: a failed simulation's observables, as a multiple of the measured ones: far from the data, so its
#: likelihood is nil (GrainLearning has no notion of a failed sample; NaN would poison its weights)
FAILED_FACTOR = 1e3


def to_values(job: dict, x: np.ndarray) -> list[float]:
    """GrainLearning's coordinates (log10 for log parameters) -> the experiment's units."""
    return [float(10**v) if log else float(v) for v, log in zip(x, job["log"], strict=True)]


def main() -> None:
    job = json.loads(Path(sys.argv[1]).read_text())
    work = Path(job["work"])
    work.mkdir(parents=True, exist_ok=True)
    names, obs_names = job["names"], job["obs_names"]
    lo = [np.log10(v) if log else v for v, log in zip(job["low"], job["log"], strict=True)]
    hi = [np.log10(v) if log else v for v, log in zip(job["high"], job["log"], strict=True)]
    history: list[dict] = []

    def run_sims(calibration: BayesianCalibration) -> None:
        system = calibration.system
        k = calibration.curr_iter
        points = work / f"iter{k}_points.csv"
        evals = work / f"iter{k}_eval.csv"
        with points.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for x in system.param_data:
                w.writerow([repr(v) for v in to_values(job, x)])
        subprocess.run([*job["evaluate"], str(points), "--out", str(evals)], check=False)
        if not evals.is_file():
            raise SystemExit(f"calib evaluate wrote no {evals}: see its message above")
        with evals.open() as fh:
            rows = list(csv.DictReader(fh))
        sim = np.empty((len(rows), len(obs_names), 1))
        failed = 0
        for i, row in enumerate(rows):
            if row["status"] != "ok":
                failed += 1
                sim[i, :, 0] = np.asarray(job["obs"]) * FAILED_FACTOR
                continue
            sim[i, :, 0] = [float(row[n]) for n in obs_names]
        system.set_sim_data(sim)
        history.append(
            {
                "iteration": k,
                "samples": [to_values(job, x) for x in system.param_data],
                "meets_targets": [row["meets_targets"] == "True" for row in rows],
                "failed": failed,
            }
        )

    calibration = BayesianCalibration.from_dict(
        {
            "num_iter": job["iterations"],
            "callback": run_sims,
            "system": {
                "system_type": DynamicSystem,
                "param_names": names,
                "param_min": lo,
                "param_max": hi,
                "num_samples": job["samples"],
                "obs_data": [[v] for v in job["obs"]],
                "obs_names": obs_names,
                "ctrl_data": [0.0],
                "ctrl_name": "point",
                "inv_obs_weight": job["inv_obs_weight"],
                "sim_name": "calib",
            },
            "inference": {
                "Bayes_filter": {"ess_target": job.get("ess_target", 0.3)},
                "sampling": {
                    "max_num_components": job.get("components", 2),
                    "random_state": job["seed"],
                },
            },
            "save_fig": -1,
        }
    )
    stopped, failure = False, None
    for _ in range(job["iterations"]):
        try:
            stopped = (
                calibration.run_one_iteration()
            )  # its own stopping rule: sigma below its tolerance
        except Exception as exc:  # noqa: BLE001 - GrainLearning's own failure is a result here
            # the resampling after the last weights can fail (an ensemble whose weight sits on one
            # sample gives its mixture model nothing to fit): the weights of this iteration stand
            failure = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
        inference = calibration.inference
        if inference.posterior is None or len(inference.posterior) != len(history[-1]["samples"]):
            history[-1]["posterior"] = None  # run, but no weights for its samples
        else:
            history[-1]["posterior"] = [float(w) for w in inference.posterior]
            history[-1]["sigma"] = float(np.ravel(calibration.system.sigma_max)[0])
            history[-1]["ess"] = float(inference.Bayes_filter.ess[-1][0])
        (work / "result.json").write_text(
            json.dumps(
                {"iterations": history, "stopped_early": bool(stopped), "failure": failure},
                indent=1,
            )
        )
        if stopped or failure:
            break


if __name__ == "__main__":
    main()
