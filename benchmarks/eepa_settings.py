"""Which EEPA settings move the FT4 responses beyond the seed scatter, and what each costs.

    python benchmarks/eepa_settings.py [--experiments powder1_free_flowing powder2_cohesive]
                                       [--seeds 3] [--variants base e0.9 tdamp] [--jobs 2]
                                       [--workspace DIR] [--csv FILE]

At the centre of each experiment's box, every variant runs the same insertion seeds (every run a
real tiny LIGGGHTS FT4 run):

* ``base``: the shipped setting (tangential damping off, the experiment's restitution);
* ``tdamp``: LIGGGHTS' tangential damping on, at the step the rule gives it (about 4x smaller);
* ``e0.7``, ``e0.9``: restitution (particle-particle and particle-wall) 0.7 or 0.9, tangential
  damping off; EEPA's damping bound grows as the restitution rises, so the step does too;
* ``half``: the base at half its step;
* ``E2``, ``E1``, ``E0.5``: Young's modulus (particle and wall) 2, 1 or 0.5 MPa instead of the
  shipped 5 MPa; every step bound scales as 1/sqrt(E), and the stress Bond numbers keep their
  meaning (the surface energy that gives the same adhesive force at the reference state);
* ``E1-half``: ``E1`` at half its step (its t is against ``E1``, not ``base``).

The ``overlap`` column is the overlap of two spheres loaded to the Bond numbers' reference force
(1 kPa x d^2, about the stress at the tiny bed's floor) over the sphere diameter: what "overlaps
stay small" means for a softer meso-particle.

Printed per experiment and variant: the step, BFE and bulk density (mean and standard deviation
over the seeds), the difference of the means from ``base`` in units of the standard error of that
difference (|t| above about 2.5 moves the response beyond the seed scatter at these few seeds),
and the wall time per run.  ``--hertz`` adds the Hertz quickstart (its variants too): the
wall-time yardstick, and the same questions for the other contact model.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from calib.config.experiment import load_experiment
from calib.material.adhesion import reference_overlap
from calib.material.timestep import Numerics
from calib.runner.backends.local import LocalBackend
from calib.runner.batch import run_specs
from calib.runs.liggghts import build_id, find_liggghts
from calib.runs.workspace import Workspace
from calib.study.trial import first_spec

REPO = Path(__file__).resolve().parents[1]
#: variant -> (numerics, material overrides (SI), the variant its t is taken against)
VARIANTS = {
    "base": (Numerics(), {}, "base"),
    "tdamp": (Numerics(tangential_damping=True), {}, "base"),
    "e0.7": (Numerics(), {"restitution": 0.7, "restitution_wall": 0.7}, "base"),
    "e0.9": (Numerics(), {"restitution": 0.9, "restitution_wall": 0.9}, "base"),
    "half": (Numerics(timestep_scale=0.5), {}, "base"),
    "E2": (Numerics(), {"youngs_modulus": 2e6}, "base"),
    "E1": (Numerics(), {"youngs_modulus": 1e6}, "base"),
    "E0.5": (Numerics(), {"youngs_modulus": 0.5e6}, "base"),
    "E1-half": (Numerics(timestep_scale=0.5), {"youngs_modulus": 1e6}, "E1"),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--experiments", nargs="+", default=["powder1_free_flowing", "powder2_cohesive"]
    )
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument(
        "--variants", nargs="+", default=["base", "e0.9", "tdamp"], choices=list(VARIANTS)
    )
    ap.add_argument(
        "--hertz", action="store_true", help="also the quickstart (Hertz), the wall-time yardstick"
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--workspace", type=Path, default=REPO / "calib-runs" / "eepa_settings")
    ap.add_argument("--csv", type=Path, default=None)
    args = ap.parse_args(argv)
    binary = find_liggghts()
    build = build_id(binary)
    variants = ["base"]
    for v in args.variants:  # each variant after the one its t is taken against
        for needed in (VARIANTS[v][2], v):
            if needed not in variants:
                variants.append(needed)
    todo = []
    for name in args.experiments + (["quickstart"] if args.hertz else []):
        exp = load_experiment(REPO / "experiments" / name)
        for variant in variants:
            numerics, overrides, _ = VARIANTS[variant]
            for seed in range(1, args.seeds + 1):
                e = dataclasses.replace(exp, seed=seed, numerics=numerics)
                todo.append(
                    (
                        name,
                        variant,
                        seed,
                        first_spec(e, {**exp.values_at(), **overrides}, build=build),
                    )
                )
    print(f"{len(todo)} runs", file=sys.stderr, flush=True)
    with Workspace(args.workspace) as ws:
        report = run_specs(
            ws, [t[3] for t in todo], binary=binary, backend=LocalBackend(args.jobs), progress=True
        )
    rows = []
    for (name, variant, seed, spec), res in zip(todo, report.results, strict=True):
        res = res or {}
        radius = spec["plan"]["sphere_radius_mm"] * 1e-3
        overlap = reference_overlap(spec["material"], spec["contact_model"], radius) / (2 * radius)
        rows.append(
            {
                "experiment": name,
                "variant": variant,
                "seed": seed,
                "timestep_s": spec["plan"]["timestep_s"],
                "overlap": overlap,
                "status": res.get("status", "missing"),
                "reason": res.get("reason"),
                "bfe_mJ": res.get("bfe_mJ"),
                "bulk_density_g_ml": res.get("bulk_density_g_ml"),
                "max_speed_m_s": res.get("max_speed_m_s"),
                "wall_time_s": res.get("wall_time_s"),
            }
        )
    df = pd.DataFrame(rows)
    if args.csv:
        df.to_csv(args.csv, index=False)
    ok = df[df.status == "ok"]
    for name, g in df.groupby("experiment", sort=False):
        print(f"\n{name} at the centre of its box, {args.seeds} seeds")
        print(
            f"  {'variant':<7} {'step':>8} {'overlap':>7} {'ok':>4} {'BFE mJ':>14} {'t':>6} "
            f"{'bulk g/mL':>16} {'t':>6} {'fastest m/s':>11} {'wall s':>7}"
        )
        for variant, v in g.groupby("variant", sort=False):
            good = v[v.status == "ok"]
            reference = VARIANTS[variant][2]
            base = ok[(ok.experiment == name) & (ok.variant == reference)]
            cells = []
            for col in ("bfe_mJ", "bulk_density_g_ml"):
                x, b = good[col].to_numpy(float), base[col].to_numpy(float)
                mean, sd = (x.mean(), x.std(ddof=1)) if len(x) > 1 else (np.nan, np.nan)
                se = (
                    np.sqrt(x.var(ddof=1) / len(x) + b.var(ddof=1) / len(b))
                    if len(x) > 1 and len(b) > 1
                    else np.nan
                )
                t = (x.mean() - b.mean()) / se if variant != reference and se > 0 else np.nan
                cells.append(f"{mean:8.4g} ±{sd:5.2g} {t:6.1f}")
            print(
                f"  {variant:<7} {v.timestep_s.iloc[0]:8.2g} {v.overlap.iloc[0]:7.2%} "
                f"{len(good):>2}/{len(v):<1} {cells[0]} {cells[1]:>23} "
                f"{good.max_speed_m_s.max():11.2f} {good.wall_time_s.median():7.0f}"
            )
            for r in v[v.status != "ok"].itertuples():
                print(f"    failed {variant} seed {r.seed}: {r.reason}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
