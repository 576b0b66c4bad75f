"""calib side by side with GrainLearning: the same twins, the same LIGGGHTS decks, the same budget.

    python benchmarks/grainlearning_side.py [--twins 3] [--seed 100] [--jobs 2] [--iterations 3]
        [--budget N] [--calib-from calib-runs/coverage]
        [--calib-table benchmarks/results/coverage_quickstart.csv]
        [--out calib-runs/grainlearning] [--table FILE]
        [--strategy paper|feasibility|space-filling]
        [--calib-posterior]

The twins are the coverage benchmark's (``benchmarks/coverage.py``: drawn uniformly in the
quickstart's space with the seed ``--seed + k``, one real tiny run each).  calib's side is that
benchmark's calibration of the twin (``calib optimise``, ``calib noise --seeds 4 --at best``,
``calib posterior``), read from its workspace under ``--calib-from`` and run there when missing;
``--strategy`` sets the calibration's ``[calibration] strategy`` (its rows are then named ``calib
STRATEGY``; give it a ``--calib-from`` and ``--out`` of its own).

GrainLearning's side is its iterative Bayesian filter (GrainLearning 2.0.5 from PyPI, in its own
virtual environment ``OUT/venv``, built here when missing: it needs numpy < 2, calib numpy >= 2).
``benchmarks/grainlearning_driver.py`` runs it there; each iteration's samples cross to calib as a
points table, and ``calib evaluate`` runs them as real simulations of the same decks.
GrainLearning is given what calib knows: the observables calib's posterior uses (for the FT4 twin
the BFE and the poured bulk density; the torque curve is in the verdict, not in the likelihood),
with the replicate scatter calib's likelihood uses as their relative noise (``inv_obs_weight`` =
CV², from the twin's ``noise.json``); each parameter in its own scale (log10 for the log ones); and
per twin as many simulations as calib spent on it (optimise and noise), in ``--iterations`` rounds
(Halton first, then its Gaussian-mixture resampling).  Its other settings are its defaults (target
effective sample size 0.3), with two mixture components.

With ``--calib-posterior`` every twin whose GrainLearning side is in the table also gets the rows
``grainlearning runs, calib posterior``: calib's posterior (``calib posterior``'s emulators and
emcee, the replicates of calib's own workspace of the twin) sampled on GrainLearning's simulations
instead of calib's.  No simulation is run.  It puts both sets of runs through one inference, which
separates what each method's runs hold from what its posterior makes of them.

Per twin, method and parameter: the simulations spent, the first that met every tolerance (the
loop's criterion, the same for both), the 90 % interval (calib: its emcee posterior; GrainLearning:
the weighted quantiles of its last iteration's ensemble, which is what it reports as its posterior)
in units of the parameter's range, whether the truth is inside, and the wall time.  Resumable:
GrainLearning's samples are seeded, calib reuses every finished run, and a twin whose rows are in
the table is not run again.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from worked import calibrate_and_sample, central_interval, coded_interval

from calib.calibrate.posterior import posterior
from calib.config.experiment import STRATEGIES, load_experiment
from calib.errors import CalibError
from calib.runs.liggghts import find_liggghts
from calib.runs.workspace import atomic_write_csv, atomic_write_json
from calib.study import trial as trials
from calib.study.twin import draw_values, make_twin

REPO = Path(__file__).resolve().parents[1]
GRAINLEARNING = "grainlearning==2.0.5"


def grainlearning_python(venv: Path) -> Path:
    """GrainLearning's own virtual environment, built when missing."""
    python = venv / "bin" / "python"
    if (
        python.is_file()
        and subprocess.run(
            [str(python), "-c", "import grainlearning"], capture_output=True
        ).returncode
        == 0
    ):
        return python
    print(
        f"building GrainLearning's virtual environment in {venv} ({GRAINLEARNING}) ...", flush=True
    )
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "-q", GRAINLEARNING], check=True)
    return python


def weighted_interval(
    x: np.ndarray, w: np.ndarray, lo: float = 0.05, hi: float = 0.95
) -> tuple[float, float]:
    """The weighted ensemble's quantiles (each sample's weight spread over its rank's
    half-steps)."""
    order = np.argsort(x)
    x, w = x[order], w[order] / w.sum()
    cdf = np.cumsum(w) - w / 2
    return float(np.interp(lo, cdf, x)), float(np.interp(hi, cdf, x))


def calib_side(
    twin,
    seed: int,
    ws: Path,
    binary: str,
    jobs: int,
    table: pd.DataFrame | None,
    strategy: str = "paper",
) -> dict:
    """calib's calibration of the twin (run when its workspace has no posterior): its simulations,
    its first match, its 90 % intervals in coded units and its wall time."""
    started = time.perf_counter()
    wall = None
    if not (ws / "posterior.csv").is_file():
        calibrate_and_sample(twin, ws, binary, jobs, strategy=strategy)
        wall = time.perf_counter() - started
    elif table is not None and (table["twin_seed"] == seed).any():
        wall = float(table.loc[table["twin_seed"] == seed, "wall_s"].iloc[0])
    history = pd.read_csv(ws / "history.csv")
    noise = json.loads((ws / "noise.json").read_text())
    sims = len(set(history["run_id"]) | set(noise["run_ids"]))
    met = history[history["meets_targets"]]
    coded = coded_interval(twin, ws, 0.9)
    cv = {o["observable"]: o["cv_pct"] / 100 for o in noise["observables"]}
    return {
        "sims": sims,
        "first_match": int(met["run"].iloc[0]) if len(met) else None,
        "coded90": coded,
        "wall_s": wall,
        "cv": cv,
    }


def grainlearning_side(
    twin,
    twin_dir: Path,
    seed: int,
    budget: int,
    iterations: int,
    cv: dict[str, float],
    out: Path,
    python: Path,
    binary: str,
    jobs: int,
) -> dict:
    """GrainLearning's iterative Bayesian filter on the twin with ``budget`` simulations; ``cv`` is
    each observable's replicate scatter (calib's noise.json), its relative noise."""
    work = out / f"gl_{seed}"
    targets = trials.targets(twin)
    # the observables calib's posterior uses (its emulated responses), with their replicate scatter
    obs_names = [
        n for n in twin.relative_tolerances if n in targets and math.isfinite(cv.get(n, math.nan))
    ]
    samples = math.ceil(budget / iterations)
    job = {
        "work": str(work),
        "seed": seed,
        "iterations": iterations,
        "samples": samples,
        "names": twin.space.names,
        "low": [p.low / p.display_factor for p in twin.space],
        "high": [p.high / p.display_factor for p in twin.space],
        "log": [p.scale == "log" for p in twin.space],
        "obs_names": obs_names,
        "obs": [float(targets[n]) for n in obs_names],
        "inv_obs_weight": [float(cv[n]) ** 2 for n in obs_names],
        "evaluate": [
            sys.executable,
            "-m",
            "calib.cli",
            "evaluate",
            str(twin_dir),
            "--workspace",
            str(out / f"ws_{seed}"),
            "--jobs",
            str(jobs),
            "--liggghts",
            binary,
            "--no-progress",
        ],
    }
    work.mkdir(parents=True, exist_ok=True)
    atomic_write_json(work / "job.json", job)
    started = time.perf_counter()
    subprocess.run(
        [str(python), str(REPO / "benchmarks" / "grainlearning_driver.py"), str(work / "job.json")],
        check=True,
    )
    wall = time.perf_counter() - started
    result = json.loads((work / "result.json").read_text())
    its = result["iterations"]
    weighted = [it for it in its if it.get("posterior")]
    if not weighted:
        raise SystemExit(f"GrainLearning gave no weights on twin {seed}: {result.get('failure')}")
    meets = [m for it in its for m in it["meets_targets"]]
    last = weighted[-1]
    x = np.asarray(last["samples"], dtype=float)
    w = np.asarray(last["posterior"], dtype=float)
    coded = {}
    for j, p in enumerate(twin.space):
        c = np.array([p.to_coded(v * p.display_factor) for v in x[:, j]])
        coded[p.name] = weighted_interval(c, w)
    return {
        "sims": len(meets),
        "first_match": meets.index(True) + 1 if True in meets else None,
        "coded90": coded,
        "wall_s": wall,
        "failed": sum(it["failed"] for it in its),
        "ess": last["ess"],
        "sigma": last["sigma"],
        "iterations": len(weighted),
        "failure": result.get("failure"),
    }


def calib_posterior_of_runs(twin, runs: list[Path], calib_ws: Path, side: dict) -> dict:
    """``side`` (GrainLearning's) with its 90 % intervals from calib's posterior on the runs of
    ``runs`` (GrainLearning's ``iterN_eval.csv`` tables, physical values in the experiment's units)
    and the replicates in ``calib_ws``."""
    evals = pd.concat([pd.read_csv(f) for f in runs], ignore_index=True)
    physical = np.column_stack(
        [evals[p.name].to_numpy(float) * p.display_factor for p in twin.space]
    )
    coded = twin.space.to_coded(physical)
    history = evals.assign(**{f"coded_{p.name}": coded[:, j] for j, p in enumerate(twin.space)})
    result = posterior(twin, calib_ws, history=history)
    return {
        **side,
        "coded90": central_interval(result.coded, result.names, 0.9),
        "wall_s": None,
        "failure": "",
    }


def rows_of(twin, seed: int, method: str, side: dict, truth: dict) -> list[dict]:
    rows = []
    for p in twin.space:
        lo, hi = side["coded90"][p.name]
        t = p.to_coded(truth[p.name] * p.display_factor)
        rows.append(
            {
                "twin_seed": seed,
                "method": method,
                "parameter": p.name,
                "truth": truth[p.name],
                "low90": p.to_physical(lo) / p.display_factor,
                "high90": p.to_physical(hi) / p.display_factor,
                "width90_of_range": (hi - lo) / 2.0,
                "inside90": bool(lo <= t <= hi),
                "sims": side["sims"],
                "first_match": side["first_match"],
                "wall_s": None if side["wall_s"] is None else round(side["wall_s"], 1),
                "note": side.get("failure") or "",
            }
        )
    return rows


def truth_of(twin, values: dict[str, float]) -> dict[str, float]:
    """The twin's drawn parameters (SI, ``draw_values``) in the experiment's units."""
    return {p.name: values[p.name] / p.display_factor for p in twin.space}


def intervals_text(rows: list[dict]) -> str:
    """A twin's rows of one method as the printed line's widths: 'friction 90 % 85%, ...'."""
    return ", ".join(
        f"{r['parameter']} 90 % {r['width90_of_range']:.0%}"
        f"{'' if r['inside90'] else ' (truth outside)'}"
        for r in rows
    )


POSTERIOR_OF_GL = "grainlearning runs, calib posterior"


def add_calib_posterior(
    table: pd.DataFrame, seeds: list[int], base, calib_from: Path, out: Path, table_path: Path
) -> pd.DataFrame:
    """The table with (fresh) ``POSTERIOR_OF_GL`` rows for every twin of ``seeds`` with
    GrainLearning rows."""
    for seed in seeds:
        gl = table[(table["twin_seed"] == seed) & (table["method"] == "grainlearning")]
        if not len(gl):
            continue
        twin = load_experiment(calib_from / f"twin_{seed}")
        truth = truth_of(twin, draw_values(base, {}, seed))
        first = gl.iloc[0]
        side = {
            "sims": int(first["sims"]),
            "first_match": None if pd.isna(first["first_match"]) else int(first["first_match"]),
        }
        try:
            side = calib_posterior_of_runs(
                twin,
                sorted((out / f"gl_{seed}").glob("iter*_eval.csv")),
                calib_from / f"ws_{seed}",
                side,
            )
        except (
            CalibError
        ) as exc:  # too few of GrainLearning's runs finished to emulate the parameters
            print(f"twin {seed} {POSTERIOR_OF_GL}: none ({exc.detail})", flush=True)
            continue
        rows = rows_of(twin, seed, POSTERIOR_OF_GL, side, truth)
        table = pd.concat(
            [
                table[~((table["twin_seed"] == seed) & (table["method"] == POSTERIOR_OF_GL))],
                pd.DataFrame(rows),
            ],
            ignore_index=True,
        )
        atomic_write_csv(table_path, table)
        print(f"twin {seed} {POSTERIOR_OF_GL}: " + intervals_text(rows), flush=True)
    return table


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--twins", type=int, default=3)
    ap.add_argument(
        "--seed",
        type=int,
        default=100,
        help="twin k is drawn with seed + k (the coverage benchmark's)",
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--iterations", type=int, default=3, help="GrainLearning's rounds (its budget split evenly)"
    )
    ap.add_argument(
        "--budget",
        type=int,
        default=None,
        help="GrainLearning's simulations per twin (default: as many as calib spent on it)",
    )
    ap.add_argument("--calib-from", type=Path, default=Path("calib-runs/coverage"))
    ap.add_argument(
        "--calib-table",
        type=Path,
        default=REPO / "benchmarks" / "results" / "coverage_quickstart.csv",
        help="the coverage table (calib's wall times)",
    )
    ap.add_argument("--out", type=Path, default=Path("calib-runs/grainlearning"))
    ap.add_argument(
        "--strategy",
        default="paper",
        choices=STRATEGIES,
        help="calib's [calibration] strategy (give it its own --calib-from and --out)",
    )
    ap.add_argument(
        "--table",
        type=Path,
        default=None,
        help="the results table (default OUT/grainlearning_side.csv)",
    )
    ap.add_argument(
        "--calib-posterior",
        action="store_true",
        help="add calib's posterior on GrainLearning's simulations (no run) "
        "for the twins in the table",
    )
    args = ap.parse_args()
    binary = find_liggghts()
    args.out.mkdir(parents=True, exist_ok=True)
    python = grainlearning_python(args.out / "venv")
    base = load_experiment(REPO / "experiments" / "quickstart")
    table_path = args.table or args.out / "grainlearning_side.csv"
    table = pd.read_csv(table_path) if table_path.is_file() else pd.DataFrame()
    cov = pd.read_csv(args.calib_table) if args.calib_table.is_file() else None
    seeds = [args.seed + k for k in range(args.twins)]
    mine = "calib" if args.strategy == "paper" else f"calib {args.strategy}"
    for seed in seeds:
        if len(table) and (table["twin_seed"] == seed).any():
            continue
        values = draw_values(base, {}, seed)
        twin_dir = args.calib_from / f"twin_{seed}"
        if not (twin_dir / "experiment.toml").is_file():
            make_twin(
                base,
                twin_dir,
                values,
                args.calib_from / "twin_runs",
                binary,
                insertion_seed=base.seed + 1,
            )
        twin = load_experiment(twin_dir)
        truth = truth_of(twin, values)
        ours = calib_side(
            twin, seed, args.calib_from / f"ws_{seed}", binary, args.jobs, cov, args.strategy
        )
        gl = grainlearning_side(
            twin,
            twin_dir,
            seed,
            args.budget or ours["sims"],
            args.iterations,
            ours["cv"],
            args.out,
            python,
            binary,
            args.jobs,
        )
        per_method = {
            mine: rows_of(twin, seed, mine, ours, truth),
            "grainlearning": rows_of(twin, seed, "grainlearning", gl, truth),
        }
        table = pd.concat(
            [table, pd.DataFrame([r for rows in per_method.values() for r in rows])],
            ignore_index=True,
        )
        atomic_write_csv(table_path, table)
        for name, side in ((mine, ours), ("grainlearning", gl)):
            print(
                f"twin {seed} {name:>13}: {side['sims']} simulations, first match "
                f"{side['first_match'] or 'none'}; "
                + intervals_text(per_method[name])
                + (f"; {side['wall_s']:.0f} s" if side["wall_s"] is not None else "")
                + (
                    f"; stopped after {side['iterations']} weighted iterations: {side['failure']}"
                    if side.get("failure")
                    else ""
                ),
                flush=True,
            )
    if args.calib_posterior and len(table):
        table = add_calib_posterior(table, seeds, base, args.calib_from, args.out, table_path)
    done = table[table["twin_seed"].isin(seeds)] if len(table) else table
    if len(done):
        print()
        for method, d in done.groupby("method", sort=False):
            per_twin = d.groupby("twin_seed").first()
            matched = per_twin["first_match"].dropna()
            print(
                f"{method:>13}: {len(per_twin)} twins, "
                f"median {per_twin['sims'].median():.0f} simulations; first match "
                f"median {matched.median() if len(matched) else float('nan'):.0f} "
                f"({len(matched)} of {len(per_twin)} twins matched); "
                f"truth inside {d['inside90'].mean():.0%} of the 90 % intervals; "
                + ", ".join(
                    f"{p} width {g['width90_of_range'].median():.0%}"
                    for p, g in d.groupby("parameter", sort=False)
                )
                + (
                    f"; wall median {per_twin['wall_s'].median():.0f} s"
                    if per_twin["wall_s"].notna().any()
                    else ""
                )
            )


if __name__ == "__main__":
    main()
