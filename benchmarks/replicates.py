"""Run-to-run scatter of the FT4 deck: replicates at one point, differing only in the insertion seed.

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
import itertools
import tempfile
from pathlib import Path

import numpy as np
import tomllib

from calib.calibrate import tolerances_of
from calib.decks import presets
from calib.experiment import load_experiment
from calib.fit.optimise import errors
from calib.runs.backends import LocalBackend
from calib.runs.liggghts import build_id, find_liggghts
from calib.runs.runner import run_specs
from calib.runs.workspace import Workspace
from calib.simulate import ft4_spec
from calib.study import responses_row

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("experiment", nargs="?", default=str(REPO / "experiments" / "quickstart"))
    ap.add_argument("--preset", default=None)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--ft4-blade", action="store_true", help="the FT4 blade instead of the preset's narrowed one")
    args = ap.parse_args()
    exp = load_experiment(args.experiment)
    preset = args.preset or exp.preset
    if args.ft4_blade:  # this process only: the spec names the preset, so use a throw-away workspace
        presets.PRESETS[preset] = dataclasses.replace(presets.PRESETS[preset], min_blade_gap=None)
    truth_file = exp.directory / "truth.toml"
    if truth_file.is_file():
        truth = tomllib.loads(truth_file.read_text())["parameters"]
        values = {p.name: truth[p.name] * p.display_factor for p in exp.space}
        where = "truth.toml"
    else:
        values = exp.values_at()
        where = "the centre of the parameter space"
    build = build_id(find_liggghts())
    specs = [ft4_spec(dataclasses.replace(exp, seed=s), values, build=build, preset=preset)
             for s in range(1, args.seeds + 1)]
    with tempfile.TemporaryDirectory() as tmp:
        with Workspace(Path(tmp)) as ws:
            report = run_specs(ws, specs, binary=find_liggghts(), backend=LocalBackend(args.jobs), progress=False)
        plan_blade = report.results[0].get("deck", {}).get("blade_diameter_mm") if report.results else None
    rows = [responses_row(r) for r in report.results]
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r["reason"] for r in rows if r["status"] != "ok"]
    tol = tolerances_of(exp)
    print(f"{exp.name} at {where}, preset {preset}, blade {plan_blade} mm, {args.seeds} insertion seeds: "
          f"{len(ok)} ok, {len(failed)} failed" + (f" ({'; '.join(failed)})" if failed else ""))
    if len(ok) < 2:
        return
    bfe = np.array([r["bfe_mJ"] for r in ok])
    rho = np.array([r["bulk_density_g_ml"] for r in ok])
    wall = np.array([r["wall_time_s"] for r in ok])
    print(f"BFE           mean {bfe.mean():.3g} mJ, CV {bfe.std(ddof=1) / bfe.mean() * 100:.0f} %")
    print(f"bulk density  mean {rho.mean():.4g} g/mL, CV {rho.std(ddof=1) / rho.mean() * 100:.2f} %")
    print(f"wall time     mean {wall.mean():.1f} s per run")
    pairs = [errors(a, b) for a, b in itertools.permutations(ok, 2)]
    print(f"replicate against replicate ({len(pairs)} ordered pairs):  median   p90   tolerance")
    for key, name, t in (("bfe_error", "BFE error", tol["bfe"]), ("bulk_density_error", "bulk density error", tol["bulk_density"]),
                         ("torque_nrmse", "torque NRMSE", tol["torque_nrmse"])):
        e = np.array([p[key] for p in pairs]) * 100
        print(f"  {name:<22} {np.median(e):6.1f} % {np.percentile(e, 90):5.1f} %  {t * 100:5.0f} %")
    meets = np.mean([p["bfe_error"] <= tol["bfe"] and p["bulk_density_error"] <= tol["bulk_density"]
                     and p["torque_nrmse"] <= tol["torque_nrmse"] for p in pairs])
    print(f"pairs meeting all three tolerances: {meets * 100:.0f} %")


if __name__ == "__main__":
    main()
