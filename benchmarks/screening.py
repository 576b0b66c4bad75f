"""Which test sees which parameter across the box: the screening t-values of every shipped twin
experiment, as a new user gets them from ``calib run plackett-burman``.

    python benchmarks/screening.py [--only quickstart quickstart_heap ...] [--jobs 2]
                                   [--workspace DIR] [--again]

Each experiment's 12-run Plackett-Burman design (the quickstart's box: friction, wall friction,
rolling friction, cohesion) runs through ``calib run plackett-burman EXPERIMENT --preset P`` in a
workspace of its own; the t-value of a parameter on an observable is its main effect over the
dummy columns' noise (the standard error of an effect), as ``effects.csv`` reports it.  Beside the
table: the runs that failed, with their reasons.

Every finished run is kept in ``benchmarks/results/screening_<experiment>_<preset>.tar.gz``
(``calib export``: spec, result and curves, a few kB a run).  A later call, on this machine or a
fresh clone, imports it first (``calib import``), so the study reuses every run it holds and runs
only what is missing; ``--again`` rebuilds the tables from the archives alone and refuses to start
LIGGGHTS for a missing run.  Written: ``benchmarks/results/screening.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from pathlib import Path

import pandas as pd

from calib.cli import main as calib

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
#: experiment, preset, and the observables of the table (response name, label)
CASES = {
    "quickstart": ("tiny", [("bfe_mJ", "FT4 BFE"), ("bulk_density_g_ml", "FT4 bulk density")]),
    "quickstart_heap": ("tiny", [("angle_of_repose_deg", "heap angle (tiny cone)")]),
    "quickstart_compressibility": (
        "tiny",
        [("compressibility_pct_at_15000Pa", "compressibility at 15 kPa")],
    ),
    "quickstart_shear_cell": (
        "tiny",
        [
            ("preshear_shear_stress_kPa", "shear cell, pre-shear stress"),
            ("shear_stress_kPa_at_1000Pa", "shear cell, shear point at 1 kPa"),
        ],
    ),
}
PARAMETERS = ("friction", "friction_wall", "rolling_friction", "cohesion_energy_density")


def archive(name: str, preset: str) -> Path:
    return RESULTS / f"screening_{name}_{preset}.tar.gz"


def screen(name: str, preset: str, ws: Path, jobs: int, again: bool) -> int:
    """Import the kept runs, run the study (reusing them), keep its runs; the study's exit code."""
    kept = archive(name, preset)
    if kept.is_file() and not (ws / "runs").is_dir():
        if calib(["import", str(kept), str(ws)]) != 0:
            raise SystemExit(f"cannot import {kept}")
    argv = ["run", "plackett-burman", str(REPO / "experiments" / name), "--preset", preset]
    argv += ["--workspace", str(ws), "--jobs", str(jobs), "--no-progress"]
    if again:  # every run of the design must be kept: the dry run names them
        calib([*argv, "--dry-run"])
        missing = [d.name for d in (ws / "runs").glob("*") if not (d / "result.json").is_file()]
        if missing:
            raise SystemExit(
                f"{name}: {len(missing)} run(s) of the design are not in {kept.name}: "
                "run it without --again"
            )
    code = calib(argv)
    if not again:
        # the archive keeps the design's runs only (a workspace seeded from a calibration's holds
        # more)
        design = set(pd.read_csv(ws / "design.csv")["run_id"])
        for d in (ws / "runs").glob("*"):
            if d.name not in design:
                shutil.rmtree(d)
        calib(["export", str(ws), str(kept)])
    return code


def table(workspaces: dict[str, Path]) -> tuple[list[str], list[str]]:
    """The t-value rows and the failed runs' lines."""
    rows, failures = [], []
    for name, (preset, observables) in CASES.items():
        ws = workspaces.get(name)
        if ws is None or not (ws / "effects.csv").is_file():
            continue
        effects = pd.read_csv(ws / "effects.csv")
        responses = pd.read_csv(ws / "responses.csv")
        for response, label in observables:
            e = effects[effects.response == response].set_index("parameter")
            cells = [
                f"{e.loc[p, 't_value']:+.1f}"
                if p in e.index and math.isfinite(e.loc[p, "t_value"])
                else "–"
                for p in PARAMETERS
            ]
            rows.append(
                f"| {label} | "
                + " | ".join(cells)
                + f" | {int(responses[response].notna().sum())} |"
            )
        for run_dir in sorted((ws / "runs").glob("*")):
            result = run_dir / "result.json"
            if not result.is_file():
                continue
            r = json.loads(result.read_text())
            if r.get("status") != "ok":
                failures.append(f"- {name} ({preset}), run {run_dir.name}: {r.get('reason')}")
    return rows, failures


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", choices=tuple(CASES), default=list(CASES))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--workspace", type=Path, default=REPO / "calib-runs" / "screening")
    ap.add_argument(
        "--again", action="store_true", help="rebuild from the kept runs only (no LIGGGHTS run)"
    )
    args = ap.parse_args()
    workspaces = {}
    for name, (preset, _) in CASES.items():
        # the others' rows come from their kept runs alone, so the page always shows them all
        again = args.again or name not in args.only
        ws = args.workspace / f"{name}_{preset}"
        if again and not archive(name, preset).is_file():
            print(f"{name}: no kept runs ({archive(name, preset).name}); run it without --again")
            continue
        print(f"== {name} ({preset}){' from its kept runs' if again else ''}", flush=True)
        screen(name, preset, ws, args.jobs, again)
        workspaces[name] = ws
    rows, failures = table(workspaces)
    command = "python benchmarks/screening.py " + " ".join(sys.argv[1:])
    text = "\n".join(
        [
            f"`{command}`",
            "",
            "The Plackett-Burman t-values (main effect over the dummy columns' noise) of the "
            "quickstart's box, each shipped twin experiment at its preset, 12 design rows "
            "(a failed run leaves its row out of the fit; `runs` counts the rows fitted).",
            "",
            "| observable | friction | wall friction | rolling friction | cohesion | runs |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            "Failed runs:" if failures else "No run failed.",
            *failures,
            "",
        ]
    )
    out = RESULTS / "screening.md"
    out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
