"""Parallel efficiency of the local runner and the driver's own overhead per run.

    python benchmarks/runner.py [--jobs 2]

12 tiny FT4 runs (the quickstart's Plackett-Burman design) one after another, then the same 12
with --jobs 2 in a fresh workspace.  Parallel efficiency = (sum of the runs' own LIGGGHTS wall
times in the serial pass) / (wall time of the parallel pass x jobs); it is split into the share of
the slots the runner kept busy and the slowdown of LIGGGHTS itself when runs share the machine.  The
driver's overhead per run is the time spent outside LIGGGHTS (rendering, meshes, launching, parsing,
result files), measured in the serial pass, against the tiny run's own time.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from calib.config.experiment import load_experiment
from calib.runner.backends.local import LocalBackend
from calib.runner.batch import run_specs
from calib.runs.liggghts import build_id, find_liggghts
from calib.runs.workspace import Workspace
from calib.study.screening import pb_design, specs_for

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    exp = load_experiment(REPO / "experiments" / "quickstart")
    specs = specs_for(exp, pb_design(exp), build_id(find_liggghts()))
    unique = specs  # 12 rows; a repeated design point is one run directory, run once
    binary = find_liggghts()
    times = {}
    for jobs in (1, args.jobs):
        with tempfile.TemporaryDirectory() as tmp, Workspace(Path(tmp)) as ws:
            t0 = time.monotonic()
            report = run_specs(
                ws, unique, binary=binary, backend=LocalBackend(jobs), progress=False
            )
            wall = time.monotonic() - t0
            once = {
                d: r for d, r in zip(report.run_dirs, report.results, strict=True)
            }  # a repeated point ran once
            sim = sum(r["wall_time_s"] for r in once.values())
            failed = sum(r["status"] != "ok" for r in once.values())
            times[jobs] = (wall, sim, len(once))
            print(
                f"jobs={jobs}: {len(unique)} design rows, "
                f"{len(once)} distinct runs in {wall:.1f} s "
                f"(their LIGGGHTS wall time {sim:.1f} s, {failed} failed)"
            )
    (serial_wall, serial_sim, n), (par_wall, par_sim, _) = times[1], times[args.jobs]
    overhead = (serial_wall - serial_sim) / n
    per_run = serial_sim / n
    print(
        f"parallel efficiency with {args.jobs} jobs: "
        f"{serial_sim / (par_wall * args.jobs) * 100:.1f} % of ideal "
        f"(speed-up {serial_wall / par_wall:.2f}x on {args.jobs} cores)"
    )
    print(
        f"  of which the runner's scheduling: {par_sim / (par_wall * args.jobs) * 100:.1f} % "
        f"of the {args.jobs} slots busy; "
        f"LIGGGHTS itself ran {(par_sim / serial_sim - 1) * 100:+.0f} % slower with {args.jobs} "
        "at once (shared caches and memory)"
    )
    print(
        f"driver overhead per run: {overhead * 1e3:.0f} ms = {overhead / per_run * 100:.2f} % "
        f"of a tiny run ({per_run:.1f} s)"
    )


if __name__ == "__main__":
    main()
