"""Run-to-run scatter of the FT4 deck: replicates at one point, differing only in the insertion
seed.

    python benchmarks/replicates.py [EXPERIMENT_DIR] [--preset tiny] [--seeds 8] [--jobs 2]
                                    [--ft4-blade]

The point is the experiment's truth.toml when it has one, else the centre of its parameter space.
Every run is a real LIGGGHTS run.  Printed: the coefficient of variation of the BFE and the poured
bulk density, and the errors of every ordered pair of replicates measured the way calib optimise
measures a run against a target (BFE error, bulk density error, torque NRMSE): their median and
90th percentile, and the share of pairs that meet the experiment's tolerances.  That share is how
often a simulation at the exact truth would pass the convergence test: the ceiling of any
calibration method at that preset.  ``--ft4-blade`` runs the FT4 blade (23.5 mm in the 25 mm vessel)
instead of the preset's narrowed one, to show what the blade-to-wall gap does.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from calib.config.experiment import load_experiment
from calib.rigs.ft4 import presets
from calib.runner.backends.local import LocalBackend
from calib.runs.liggghts import build_id, find_liggghts
from calib.runs.workspace import Workspace
from calib.study.noise import point_at, replicate_specs, summarise
from calib.study.trial import run_trials

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("experiment", nargs="?", default=str(REPO / "experiments" / "quickstart"))
    ap.add_argument("--preset", default=None)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--ft4-blade",
        action="store_true",
        help="the FT4 blade instead of the preset's narrowed one",
    )
    args = ap.parse_args()
    exp = load_experiment(args.experiment)
    preset = args.preset or exp.preset
    if (
        args.ft4_blade
    ):  # this process only: the spec names the preset, so use a throw-away workspace
        presets.PRESETS[preset] = dataclasses.replace(presets.PRESETS[preset], min_blade_gap=None)
    has_truth = (exp.directory / "truth.toml").is_file()
    values, where = point_at(exp, ["truth" if has_truth else "centre"])
    where = "truth.toml" if has_truth else where
    seeds = list(range(1, args.seeds + 1))
    binary = find_liggghts()
    specs = replicate_specs(exp, values, seeds, build_id(binary), preset)
    with tempfile.TemporaryDirectory() as tmp:
        with Workspace(Path(tmp)) as ws:
            report, results = run_trials(
                ws, specs, binary=binary, backend=LocalBackend(args.jobs), progress=False
            )
    plan_blade = (
        report.results[0].get("deck", {}).get("blade_diameter_mm") if report.results else None
    )
    tol = dict(exp.tolerances)
    table, pair_errors, meets, failed = summarise(exp, results, seeds, tol)
    n_ok = len(seeds) - len(failed)
    print(
        f"{exp.name} at {where}, preset {preset}, blade {plan_blade} mm, "
        f"{args.seeds} insertion seeds: {n_ok} ok, {len(failed)} failed"
        + (f" ({'; '.join(r for _, r in failed)})" if failed else "")
    )
    if n_ok < 2:
        return
    t = table.set_index("observable")
    wall = np.array(
        [r.get("wall_time_s", np.nan) for r in report.results if r and r.get("status") == "ok"]
    )
    print(
        f"BFE           mean {t.loc['bfe_mJ', 'mean']:.3g} mJ, CV {t.loc['bfe_mJ', 'cv_pct']:.0f} %"
    )
    print(
        f"bulk density  mean {t.loc['bulk_density_g_ml', 'mean']:.4g} g/mL, "
        f"CV {t.loc['bulk_density_g_ml', 'cv_pct']:.2f} %"
    )
    print(f"wall time     mean {np.nanmean(wall):.1f} s per run")
    print(
        f"replicate against replicate ({n_ok * (n_ok - 1)} ordered pairs):  "
        "median   p90   tolerance"
    )
    for row in pair_errors.itertuples():
        print(
            f"  {row.label:<22} {row.median * 100:6.1f} % {row.p90 * 100:5.1f} %  "
            f"{row.tolerance * 100:5.0f} %"
        )
    print(f"pairs meeting all three tolerances: {meets * 100:.0f} %")


if __name__ == "__main__":
    main()
