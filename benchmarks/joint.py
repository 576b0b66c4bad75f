"""One FT4 test against the FT4's cycle: twins calibrated on BFE alone and on BFE + SE + conditioned
bulk density, on the same deck.

    python benchmarks/joint.py [--twins 2] [--seed 300] [--shipped] [--jobs 2]
                               [--out calib-runs/joint] [--table FILE]

Each twin is drawn uniformly in ``experiments/quickstart_cycle``'s parameter space with the seed
``--seed + k`` and simulated once (``calib twin`` of that deck with a single ``[measured]``,
insertion seed 2): its BFE curve, poured bulk density, conditioned bulk density and specific
energy become the measured data.  It is then calibrated twice, as the quickstart tutorial does
(``calib optimise``, ``calib noise --seeds 4 --at best``, ``calib posterior``):

- (a) ``bfe``: scored on the BFE, the torque curve and the poured bulk density (the paper's
  targets);
- (b) ``joint``: the same plus the specific energy and the conditioned bulk density.

``--shipped`` adds the shipped twin (``experiments/quickstart_cycle``, its three measurements
as one ``[measured]``, truth.toml's values) as twin ``-1``, its runs shared with
``calib-runs/quickstart_cycle/runs`` (the shipped calibration's, when it was run there).

Both use the same deck (conditioning, compacting descent, upward traverse), so their runs are the
same physics: the two calibrations share one runs directory, and (a) pays only for the trials
(b) did not ask for.  Per twin, calibration and parameter: runs to converge, the calibrated value's
distance from the truth in units of the parameter's range (in its own scale: log parameters in
log), the posterior's 90 % interval width in units of the range, and whether the truth is inside.

Resumable: every twin's workspaces are kept under ``--out``, and a (twin, calibration) whose rows
are in the table (``--table``, default ``OUT/joint.csv``) is not run again.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import pandas as pd
import tomlkit
from worked import calibrate_and_sample

from calib.config.experiment import load_experiment
from calib.runs.liggghts import find_liggghts
from calib.runs.workspace import atomic_write_csv, atomic_write_text
from calib.study.twin import draw_values, make_twin

REPO = Path(__file__).resolve().parents[1]
CYCLE = REPO / "experiments" / "quickstart_cycle"
#: the cycle's targets that (a) leaves out
EXTRA = ("conditioned_bulk_density_g_ml", "specific_energy_mJ_g")


def single_measurement(exp_dir: Path, out: Path) -> Path:
    """``experiments/quickstart_cycle`` with one empty ``[measured]`` instead of its three
    ``[[measurements]]``: the experiment ``calib twin`` makes a twin of."""
    doc = tomlkit.parse((exp_dir / "experiment.toml").read_text())
    del doc["measurements"]
    doc.add("measured", tomlkit.table())
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "experiment.toml", tomlkit.dumps(doc))
    return out


def shipped_twin(out: Path) -> tuple[Path, dict]:
    """``experiments/quickstart_cycle`` as a single-measurement twin, and its truth (SI)."""
    exp = load_experiment(CYCLE)
    doc = tomlkit.parse((CYCLE / "experiment.toml").read_text())
    measured = tomlkit.table()
    for m in doc["measurements"]:
        for k, v in m["measured"].items():
            if k != "source":
                measured.add(k, v)
    measured.add("source", "twin: experiments/quickstart_cycle's three measurements (truth.toml)")
    del doc["measurements"]
    doc.add("measured", measured)
    doc["name"] = "quickstart_cycle_joint"
    out.mkdir(parents=True, exist_ok=True)
    (out / "bfe_ft4.csv").write_bytes((CYCLE / "bfe_ft4.csv").read_bytes())
    atomic_write_text(out / "experiment.toml", tomlkit.dumps(doc))
    truth = tomlkit.parse((CYCLE / "truth.toml").read_text())["parameters"]
    return out, {p.name: float(truth[p.name]) * p.display_factor for p in exp.space}


def bfe_only(twin_dir: Path, out: Path) -> Path:
    """The twin with the cycle's extra targets removed: calibration (a)."""
    doc = tomlkit.parse((twin_dir / "experiment.toml").read_text())
    for key in EXTRA:
        del doc["measured"][key]
    doc["name"] = f"{doc['name']}_bfe"
    out.mkdir(parents=True, exist_ok=True)
    for f in twin_dir.iterdir():
        if f.suffix == ".csv":
            (out / f.name).write_bytes(f.read_bytes())
    atomic_write_text(out / "experiment.toml", tomlkit.dumps(doc))
    return out


def calibrate(
    exp_dir: Path,
    ws: Path,
    shared_runs: Path,
    binary: str,
    jobs: int,
    values: dict,
    seed: int,
    which: str,
) -> list[dict]:
    exp = load_experiment(exp_dir)
    ws.mkdir(parents=True, exist_ok=True)
    shared_runs.mkdir(parents=True, exist_ok=True)
    if not (ws / "runs").exists():
        os.symlink(shared_runs.resolve(), ws / "runs")
    started = time.perf_counter()
    cal, result = calibrate_and_sample(exp, ws, binary, jobs)
    rows = []
    for r in result.summary.itertuples():
        p = exp.space[r.parameter]
        truth = values[r.parameter]
        coded_best = (
            float(cal.best[f"coded_{r.parameter}"]) if cal.best is not None else float("nan")
        )
        value = p.to_physical(coded_best) if cal.best is not None else float("nan")
        distance = abs(coded_best - p.to_coded(truth)) / 2.0
        rows.append(
            {
                "twin_seed": seed,
                "calibration": which,
                "parameter": r.parameter,
                "truth": truth / p.display_factor,
                "calibrated": value / p.display_factor,
                "distance_of_range": distance,
                "median": r.median,
                "low90": r.low90,
                "high90": r.high90,
                "inside": bool(r.low90 <= truth / p.display_factor <= r.high90),
                "width_of_range": r.width_of_range,
                "converged": cal.converged,
                "runs": int(cal.history["run_id"].nunique()),
                "trials": len(cal.history),
                "wall_s": round(time.perf_counter() - started, 1),
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--twins", type=int, default=2)
    ap.add_argument("--seed", type=int, default=300, help="twin k is drawn with seed + k")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("calib-runs/joint"))
    ap.add_argument(
        "--table", type=Path, default=None, help="the results table (default OUT/joint.csv)"
    )
    ap.add_argument(
        "--shipped",
        action="store_true",
        help="also the shipped twin (experiments/quickstart_cycle)",
    )
    args = ap.parse_args()
    binary = find_liggghts()
    args.out.mkdir(parents=True, exist_ok=True)
    base = load_experiment(single_measurement(CYCLE, args.out / "cycle_single"))
    table_path = args.table or args.out / "joint.csv"
    table = pd.read_csv(table_path) if table_path.is_file() else pd.DataFrame()
    seeds = ([-1] if args.shipped else []) + [args.seed + k for k in range(args.twins)]
    for seed in seeds:
        if seed == -1:
            twin_dir, values = shipped_twin(args.out / "twin_shipped")
            shared = REPO / "calib-runs" / "quickstart_cycle" / "runs"
        else:
            values = draw_values(base, {}, seed)
            twin_dir = args.out / f"twin_{seed}"
            if not (twin_dir / "experiment.toml").is_file():
                make_twin(
                    base,
                    twin_dir,
                    values,
                    args.out / "twin_runs",
                    binary,
                    insertion_seed=base.seed + 1,
                )
            shared = args.out / f"runs_{seed}"
        cases = (("joint", twin_dir), ("bfe", bfe_only(twin_dir, args.out / f"twin_{seed}_bfe")))
        for which, exp_dir in cases:
            if (
                len(table)
                and ((table["twin_seed"] == seed) & (table["calibration"] == which)).any()
            ):
                continue
            rows = calibrate(
                exp_dir,
                args.out / f"ws_{seed}_{which}",
                shared,
                binary,
                args.jobs,
                values,
                seed,
                which,
            )
            table = pd.concat([table, pd.DataFrame(rows)], ignore_index=True)
            atomic_write_csv(table_path, table)
            t = pd.DataFrame(rows)
            print(
                f"twin {seed} {which:>5}: {t['trials'].iloc[0]} trials, "
                f"converged {t['converged'].iloc[0]}; "
                + ", ".join(
                    f"{r.parameter} off by {r.distance_of_range:.0%}, width {r.width_of_range:.0%}"
                    f"{'' if r.inside else ' (truth outside)'}"
                    for r in t.itertuples()
                )
                + f" ({t['wall_s'].iloc[0]:.0f} s)",
                flush=True,
            )
    done = table[table["twin_seed"].isin(seeds)]
    if len(done):
        print()
        summary = done.groupby(["calibration", "parameter"], sort=False).agg(
            distance=("distance_of_range", "median"),
            width=("width_of_range", "median"),
            inside=("inside", "mean"),
        )
        trials = done.groupby("calibration")["trials"].median()
        for which in ("bfe", "joint"):
            if which not in trials:
                continue
            print(
                f"{which:>5}: median {trials[which]:.0f} trials; "
                + ", ".join(
                    f"{p} off {r.distance:.0%} / width {r.width:.0%} / inside {r.inside:.0%}"
                    for (w, p), r in summary.iterrows()
                    if w == which
                )
            )


if __name__ == "__main__":
    main()
