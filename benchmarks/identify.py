"""Runs that shrink the posterior: ``calib optimise --identify N`` against N runs drawn at random
from the posterior, on twins whose calibration is done.

    python benchmarks/identify.py [--twins 3] [--seed 100] [--runs 6] [--jobs 2]
                                  [--calib-from calib-runs/coverage] [--out calib-runs/identify]

The twins and their calibrations are the coverage benchmark's (``benchmarks/coverage.py``: each
converged, with ``calib noise --seeds 4 --at best`` and the posterior in its workspace).  Each is
copied twice (its runs linked, not run again):

- ``identify``: ``calib optimise --identify N`` places N more runs where they shrink the posterior
  most (among the posterior's samples, where the emulators' uncertainty is the largest share of the
  likelihood's variance);
- ``random``: N runs at samples drawn at random from the same posterior (a control: runs where the
  posterior is, placed without the criterion).

Then the posterior again (default steps), and per twin, variant and parameter: the 90 % interval's
width in units of the range before and after, and whether the truth is inside.  Resumable: each
variant's workspace is kept under ``--out`` and its runs are reused.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import tomllib

from calib.calibrate.loop import optimise
from calib.calibrate.posterior import posterior, write_posterior
from calib.config.experiment import load_experiment
from calib.runner.backends.local import LocalBackend
from calib.runs.liggghts import find_liggghts
from calib.runs.workspace import atomic_write_csv
from calib.study.evaluate import evaluate

FILES = (
    "history.csv",
    "proposals.json",
    "noise.json",
    "noise.csv",
    "design.csv",
    "calibrated.toml",
)


def copy_workspace(src: Path, dst: Path) -> None:
    """The calibration's state and its runs (linked) in a new workspace, once."""
    if (dst / "history.csv").is_file():
        return
    (dst / "runs").mkdir(parents=True, exist_ok=True)
    for f in FILES:
        if (src / f).is_file():
            shutil.copy2(src / f, dst / f)
    for d in (src / "runs").iterdir():
        if not (dst / "runs" / d.name).exists():
            (dst / "runs" / d.name).symlink_to(d.resolve())


def random_control(twin, ws: Path, n: int, binary: str, backend, seed: int) -> pd.DataFrame:
    """N runs at samples drawn at random from the calibration's posterior, appended to its
    history."""
    history = pd.read_csv(ws / "history.csv")
    samples = pd.read_csv(ws / "posterior.csv")
    rng = np.random.default_rng(seed)
    pick = samples.iloc[rng.choice(len(samples), size=n, replace=False)]
    points = [
        {p.name: float(row[p.label]) * p.display_factor for p in twin.space}
        for _, row in pick.iterrows()
    ]
    table = evaluate(
        twin, ws, points, binary=binary, backend=backend, progress=False, out=ws / "control.csv"
    )
    rows = []
    for values, (_, r) in zip(points, table.iterrows(), strict=True):
        coded = twin.space.to_coded(twin.space.from_dict(values)[None, :])[0]
        rows.append(
            {
                "run": len(history) + len(rows) + 1,
                "run_id": r["run_id"],
                "source": "control",
                **{f"coded_{p.name}": float(c) for p, c in zip(twin.space, coded, strict=True)},
                "status": r["status"],
                **{k: r[k] for k in twin.main_responses},
            }
        )
    return pd.concat([history, pd.DataFrame(rows)], ignore_index=True)


def widths(twin, result, truth: dict) -> dict[str, tuple[float, bool]]:
    """Per parameter: the 90 % interval's width (of the range) and whether the truth is inside."""
    out = {}
    for r in result.summary.itertuples():
        out[r.parameter] = (
            float(r.width_of_range),
            bool(r.low90 <= truth[r.parameter] <= r.high90),
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--twins", type=int, default=3)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--calib-from", type=Path, default=Path("calib-runs/coverage"))
    ap.add_argument("--out", type=Path, default=Path("calib-runs/identify"))
    args = ap.parse_args()
    binary = find_liggghts()
    rows = []
    backend = LocalBackend(args.jobs)
    try:
        for seed in range(args.seed, args.seed + args.twins):
            twin_dir = args.calib_from / f"twin_{seed}"
            src = args.calib_from / f"ws_{seed}"
            if not (src / "posterior.csv").is_file():
                print(
                    f"twin {seed}: no finished calibration in {src} "
                    "(run benchmarks/coverage.py first)"
                )
                continue
            twin = load_experiment(twin_dir)
            truth = tomllib.loads((twin_dir / "truth.toml").read_text())["parameters"]
            before = {
                r["parameter"]: (
                    float(r["width_of_range"]),
                    bool(r["low90"] <= truth[r["parameter"]] <= r["high90"]),
                )
                for r in json.loads((src / "posterior.json").read_text())["parameters"]
            }
            results = {}
            ws = args.out / f"ws_{seed}_identify"
            copy_workspace(src, ws)
            optimise(twin, ws, binary=binary, backend=backend, progress=False, identify=args.runs)
            res = posterior(twin, ws)
            write_posterior(twin, ws, res)
            results["identify"] = widths(twin, res, truth)
            ws = args.out / f"ws_{seed}_random"
            copy_workspace(src, ws)
            shutil.copy2(src / "posterior.csv", ws / "posterior.csv")
            history = random_control(twin, ws, args.runs, binary, backend, seed)
            results["random"] = widths(twin, posterior(twin, ws, history=history), truth)
            for p in twin.space:
                rows.append(
                    {
                        "twin_seed": seed,
                        "parameter": p.name,
                        "before": before[p.name][0],
                        **{f"{v}": results[v][p.name][0] for v in results},
                        **{f"inside_{v}": results[v][p.name][1] for v in results},
                        "inside_before": before[p.name][1],
                    }
                )
            t = pd.DataFrame([r for r in rows if r["twin_seed"] == seed])
            print(
                f"twin {seed}, 90 % widths before -> identify / random: "
                + ", ".join(
                    f"{r.parameter} {r.before:.0%} -> {r.identify:.0%} / {r.random:.0%}"
                    for r in t.itertuples()
                ),
                flush=True,
            )
    finally:
        backend.close()
    if rows:
        table = pd.DataFrame(rows)
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_csv(args.out / "identify.csv", table)
        print()
        for v in ("before", "identify", "random"):
            inside = table["inside_before" if v == "before" else f"inside_{v}"]
            print(
                f"{v:>8}: median width "
                + ", ".join(
                    f"{p} {g[v].median():.0%}" for p, g in table.groupby("parameter", sort=False)
                )
                + f"; mean {table[v].mean():.1%}; truth inside {inside.mean():.0%}"
            )


if __name__ == "__main__":
    main()
