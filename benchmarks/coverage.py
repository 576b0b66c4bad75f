"""Coverage of calib's posterior, measured: how often the truth lies inside the 90 % interval.

    python benchmarks/coverage.py [--twins 10] [--seed 100] [--jobs 2]
                                  [--out calib-runs/coverage] [--table FILE] [--again]
                                  [--strategy paper|feasibility|space-filling]
                                  [--experiment experiments/quickstart]

Each twin is drawn uniformly in the experiment's parameter space (``--experiment``, default the
quickstart's; ``experiments/powder1_free_flowing`` for an EEPA powder's) with the seed
``--seed + k`` (``calib twin``: one real tiny simulation at the drawn parameters, insertion seed 2,
becomes the measured data), then calibrated as the quickstart tutorial
(docs/tutorial/quickstart.md) does:
``calib optimise`` (jobs at once), ``calib noise --seeds 4 --at best`` (the replicate scatter the
likelihood uses) and ``calib posterior`` (default steps), with the ``--strategy`` it is given
(``[calibration] strategy``).  Per twin and parameter: the truth, the posterior's median and 90 %
interval, whether the truth is inside, and the interval's width in units of the range.

Resumable: every twin's workspace is kept under ``--out``, and a twin whose rows are in the table
(``--table``, default ``OUT/coverage.csv``) is not run again; run the same command again to go on
(``--again`` samples the measured twins' posteriors again from their workspaces: a changed
posterior on the same calibrations, no run).
``benchmarks/results/coverage_quickstart.csv`` holds the quickstart's twins measured so far and
``benchmarks/results/coverage_powder1.csv`` powder 1's (EEPA): pass one as ``--table`` to add the
missing ones.  The output is one line per
twin, then the coverage over every (twin, parameter) pair and per parameter.  A well calibrated
90 % interval covers about 90 % of the pairs; the target is 75-98 %.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd
from worked import calibrate_and_sample, sample_posterior

from calib.config.experiment import STRATEGIES, load_experiment
from calib.runs.liggghts import find_liggghts
from calib.runs.workspace import atomic_write_csv
from calib.study.twin import draw_values, make_twin

REPO = Path(__file__).resolve().parents[1]


def one_twin(
    exp,
    seed: int,
    out: Path,
    binary: str,
    jobs: int,
    before: pd.DataFrame | None = None,
    strategy: str = "paper",
) -> list[dict]:
    """The twin's rows; with ``before`` (its earlier rows) only the posterior is new: it is sampled
    again from the workspace's history and replicates, and the calibration's columns are kept (a
    resumed calibration would re-run every run whose deck has changed since)."""
    values = draw_values(exp, {}, seed)
    twin_dir = out / f"twin_{seed}"
    ws = out / f"ws_{seed}"
    if not (twin_dir / "experiment.toml").is_file():
        make_twin(exp, twin_dir, values, out / "twin_runs", binary, insertion_seed=exp.seed + 1)
    twin = load_experiment(twin_dir)
    started = time.perf_counter()
    if before is not None and len(before):
        result = sample_posterior(twin, ws)
        kept = before.iloc[0]
        converged, runs, wall = bool(kept["converged"]), int(kept["runs"]), float(kept["wall_s"])
    else:
        cal, result = calibrate_and_sample(twin, ws, binary, jobs, strategy=strategy)
        converged, runs = cal.converged, int(cal.history["run_id"].nunique())
        wall = round(time.perf_counter() - started, 1)
    rows = []
    for r in result.summary.itertuples():
        p = twin.space[r.parameter]
        truth = values[r.parameter] / p.display_factor
        rows.append(
            {
                "twin_seed": seed,
                "parameter": r.parameter,
                "truth": truth,
                "median": r.median,
                "low90": r.low90,
                "high90": r.high90,
                "inside": bool(r.low90 <= truth <= r.high90),
                "width_of_range": r.width_of_range,
                "converged": converged,
                "runs": runs,
                "wall_s": wall,
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--twins", type=int, default=10)
    ap.add_argument("--seed", type=int, default=100, help="twin k is drawn with seed + k")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("calib-runs/coverage"))
    ap.add_argument(
        "--table", type=Path, default=None, help="the results table (default OUT/coverage.csv)"
    )
    ap.add_argument(
        "--again",
        action="store_true",
        help="sample the measured twins' posteriors again from their kept workspaces "
        "(the same runs; the calibration's columns are kept)",
    )
    ap.add_argument(
        "--strategy",
        default="paper",
        choices=STRATEGIES,
        help="the calibration's [calibration] strategy (give it its own --out)",
    )
    ap.add_argument(
        "--experiment",
        type=Path,
        default=REPO / "experiments" / "quickstart",
        help="the experiment whose parameter space, deck and tolerances the twins take",
    )
    args = ap.parse_args()
    exp = load_experiment(args.experiment)
    binary = find_liggghts()
    args.out.mkdir(parents=True, exist_ok=True)
    table_path = args.table or args.out / "coverage.csv"
    table = pd.read_csv(table_path) if table_path.is_file() else pd.DataFrame()
    for k in range(args.twins):
        seed = args.seed + k
        before = table[table["twin_seed"] == seed] if len(table) else table
        if len(before) and not args.again:
            continue
        kept = len(before) and (args.out / f"ws_{seed}" / "history.csv").is_file()
        rows = one_twin(
            exp, seed, args.out, binary, args.jobs, before if kept else None, args.strategy
        )
        if len(before):
            table = table[table["twin_seed"] != seed]
        table = pd.concat([table, pd.DataFrame(rows)], ignore_index=True)
        atomic_write_csv(table_path, table)
        t = pd.DataFrame(rows)
        print(
            f"twin {seed}: {t['runs'].iloc[0]} runs, converged {t['converged'].iloc[0]}, "
            f"inside {int(t['inside'].sum())}/{len(t)}, widths "
            + ", ".join(f"{r.parameter} {r.width_of_range:.0%}" for r in t.itertuples())
            + f" ({t['wall_s'].iloc[0]:.0f} s)",
            flush=True,
        )
    done = table[table["twin_seed"].between(args.seed, args.seed + args.twins - 1)]
    if len(done):
        print(
            f"\n{done['twin_seed'].nunique()} twins, {len(done)} (twin, parameter) pairs: "
            f"truth inside the 90 % interval in {done['inside'].mean():.0%} (target 75-98 %)"
        )
        for name, g in done.groupby("parameter", sort=False):
            print(
                f"  {name:<26} inside {int(g['inside'].sum())}/{len(g)}, "
                f"median width {g['width_of_range'].median():.0%}"
            )


if __name__ == "__main__":
    main()
