"""The stress set of the time-step rule: points that throw particles under a weaker rule (a damping
bound on the normal direction only, sphere masses, 0.7 for bi-spheres), at the rule's step and at
half of it.

    python benchmarks/eepa_stress.py [--scales 1 0.5] [--jobs 2] [--workspace DIR] [--only CASE ...]
                                     [--tangential-damping] [--csv FILE]

Cases (every one a real LIGGGHTS FT4 run, tiny preset unless named):

* ``failedN``: the five FT4 points that throw particles under the weaker rule (docs/decisions.md,
  the time-step rule), seed 1, their surface energy in SI and no pull-off force;
* ``pb1-rowK-sS`` / ``pb2-rowK-sS``: the 12 rows of each powder's Plackett-Burman design over its
  box (stress Bond numbers), insertion seeds 1 and 2.  Seed 1 is exactly what
  ``calib run plackett-burman`` runs (same run ids), so a workspace shared with it reuses them;
* ``gamma10``, ``f0-0.3mN``, ``f0-1mN``: powder 2 at its centre with 10 J/m2 of surface energy, or
  a pull-off force of -0.3 / -1 mN (and no other adhesion);
* ``hertz-quick``: the quickstart at friction 0.2, wall friction 0.1, rolling friction 0.02,
  cohesion 1 J/m3, quick preset (it fails at 22 tip speeds under the weaker rule).

Printed: per scale, runs, failures (and why), the fastest particle (m/s and tip speeds), wall time
per run; then the step's effect (scale 1 against the smallest scale, same point and seed) against
the seed's (seed 1 against seed 2 of one design row, same scale): median and 90th percentile of
the relative BFE and bulk-density differences.  The workspace keeps every run, so a second call
resumes; ``--csv`` writes one row per run.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from calib.config.experiment import Experiment, load_experiment
from calib.material.timestep import Numerics
from calib.runner.backends.local import LocalBackend
from calib.runner.batch import run_specs
from calib.runs.liggghts import build_id, find_liggghts
from calib.runs.workspace import Workspace
from calib.study.screening import pb_design
from calib.study.trial import first_spec

REPO = Path(__file__).resolve().parents[1]
EXP = REPO / "experiments"
ADHESION = ("surface_energy_bond", "pull_off_bond")
# the five points that fail under the weaker rule (surface energy in SI, J/m2)
FAILED = [
    (
        "powder1_free_flowing",
        dict(
            density=5813.53163,
            surface_energy=9.35397963e-3,
            plasticity_ratio=3.95992909,
            friction=0.238548019,
            friction_wall=0.6,
            rolling_friction=0.0520946582,
        ),
    ),
    (
        "powder2_cohesive",
        dict(
            density=8110.0,
            surface_energy=100.0e-3,
            plasticity_ratio=1.5,
            friction=0.8,
            friction_wall=0.6,
            rolling_friction=0.3,
        ),
    ),
    (
        "powder2_cohesive",
        dict(
            density=9155.05133,
            surface_energy=1.11913068e-3,
            plasticity_ratio=2.60233885,
            friction=0.749888856,
            friction_wall=0.512726471,
            rolling_friction=0.02,
        ),
    ),
    (
        "powder2_cohesive",
        dict(
            density=8907.11797,
            surface_energy=1.0e-3,
            plasticity_ratio=2.1516651,
            friction=0.37318956,
            friction_wall=0.598338832,
            rolling_friction=0.0208350625,
        ),
    ),
    (
        "powder2_cohesive",
        dict(
            density=8777.05773,
            surface_energy=1.04758917e-3,
            plasticity_ratio=2.14381372,
            friction=0.405177778,
            friction_wall=0.57529803,
            rolling_friction=0.023233823,
        ),
    ),
]


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    experiment: Experiment
    values: dict
    seed: int
    preset: str | None = None
    group: str | None = None  # cases of one point that differ only in the seed


def _without_adhesion_params(values: dict) -> dict:
    return {k: v for k, v in values.items() if k not in ADHESION}


def cases() -> list[Case]:
    out: list[Case] = []
    exps = {
        name: load_experiment(EXP / name) for name in ("powder1_free_flowing", "powder2_cohesive")
    }
    for k, (name, values) in enumerate(FAILED, 1):
        out.append(Case(f"failed{k}", exps[name], {**values, "pull_off_force": 0.0}, 1))
    for tag, name in (("pb1", "powder1_free_flowing"), ("pb2", "powder2_cohesive")):
        exp = exps[name]
        table = pb_design(exp)
        coded = table[[f"coded_{n}" for n in exp.space.names]].to_numpy()
        for row, physical in enumerate(exp.space.to_physical(coded), 1):
            for seed in (1, 2):
                out.append(
                    Case(
                        f"{tag}-row{row:02d}-s{seed}",
                        exp,
                        exp.space.as_dict(physical),
                        seed,
                        group=f"{tag}-row{row:02d}",
                    )
                )
    p2 = exps["powder2_cohesive"]
    centre = _without_adhesion_params(p2.values_at())
    out.append(Case("gamma10", p2, {**centre, "surface_energy": 10.0, "pull_off_force": 0.0}, 1))
    for mn in (0.3, 1.0):
        out.append(
            Case(
                f"f0-{mn:g}mN",
                p2,
                {**centre, "surface_energy": 0.0, "pull_off_force": -mn * 1e-3},
                1,
            )
        )
    quick = load_experiment(EXP / "quickstart")
    values = {
        **quick.values_at(),
        "friction": 0.2,
        "friction_wall": 0.1,
        "rolling_friction": 0.02,
        "cohesion_energy_density": 1.0,
    }
    out.append(Case("hertz-quick", quick, values, 1, preset="quick"))
    return out


def spec_of(case: Case, scale: float, build: str, tangential_damping: bool) -> dict:
    numerics = Numerics(timestep_scale=scale, tangential_damping=tangential_damping)
    exp = dataclasses.replace(case.experiment, seed=case.seed, numerics=numerics)
    return first_spec(exp, case.values, build=build, preset=case.preset)


def _print_differences(title: str, a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Median and 90th percentile of |a - b| / |b| per observable over the rows both index."""
    both = a.index.intersection(b.index)
    if not len(both):
        return
    print(title.format(n=len(both)))
    for col in ("bfe_mJ", "bulk_density_g_ml"):
        x, y = a.loc[both, col].to_numpy(float), b.loc[both, col].to_numpy(float)
        d = np.abs(x - y) / np.abs(y)
        print(
            f"  {col:<18} median {np.median(d) * 100:5.2f} %  "
            f"p90 {np.quantile(d, 0.9) * 100:5.2f} %"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.5])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--workspace", type=Path, default=REPO / "calib-runs" / "eepa_stress")
    ap.add_argument(
        "--only", nargs="*", help="case names or prefixes (failed, pb1, pb2, gamma10, f0, hertz)"
    )
    ap.add_argument(
        "--tangential-damping", action="store_true", help="the damping on (the rule then bounds it)"
    )
    ap.add_argument("--csv", type=Path, default=None)
    args = ap.parse_args(argv)
    binary = find_liggghts()
    build = build_id(binary)
    todo = [c for c in cases() if not args.only or any(c.name.startswith(p) for p in args.only)]
    rows = []
    with Workspace(args.workspace) as ws:
        for scale in args.scales:
            specs = [spec_of(c, scale, build, args.tangential_damping) for c in todo]
            print(f"scale {scale:g}: {len(specs)} runs", file=sys.stderr, flush=True)
            report = run_specs(
                ws, specs, binary=binary, backend=LocalBackend(args.jobs), progress=True
            )
            for case, spec, res in zip(todo, specs, report.results, strict=True):
                res = res or {}
                tip = spec["ft4"]["tip_speed"]
                rows.append(
                    {
                        "case": case.name,
                        "group": case.group,
                        "seed": case.seed,
                        "scale": scale,
                        "timestep_s": spec["plan"]["timestep_s"],
                        "limited_by": spec["plan"]["limited_by"],
                        "status": res.get("status", "missing"),
                        "reason": res.get("reason", ""),
                        "max_speed_m_s": res.get("max_speed_m_s"),
                        "max_speed_tip": (res.get("max_speed_m_s") or np.nan) / tip,
                        "bfe_mJ": res.get("bfe_mJ"),
                        "bulk_density_g_ml": res.get("bulk_density_g_ml"),
                        "wall_time_s": res.get("wall_time_s"),
                        "run_id": res.get("run_id"),
                    }
                )
    df = pd.DataFrame(rows)
    if args.csv:
        df.to_csv(args.csv, index=False)
    for scale, g in df.groupby("scale", sort=False):
        bad = g[g.status != "ok"]
        print(
            f"\nscale {scale:g} (step {g.timestep_s.min():.2g}-{g.timestep_s.max():.2g} s): "
            f"{len(g)} runs, {len(bad)} failed; fastest particle {g.max_speed_m_s.max():.2f} m/s "
            f"({g.max_speed_tip.max():.1f} tip speeds); wall time per run median "
            f"{g.wall_time_s.median():.0f} s, max {g.wall_time_s.max():.0f} s"
        )
        for r in bad.itertuples():
            print(f"  failed {r.case}: {r.reason}")
    ok = df[df.status == "ok"]
    if len(args.scales) > 1:
        ref = ok[ok.scale == min(args.scales)].set_index("case")
        top = ok[ok.scale == max(args.scales)].set_index("case")
        _print_differences(
            f"\nstep effect, scale {max(args.scales):g} against {min(args.scales):g} "
            f"({{n}} points):",
            top,
            ref,
        )
    for scale, g in ok[ok.group.notna()].groupby("scale", sort=False):
        _print_differences(
            f"seed scatter at scale {scale:g}, seed 1 against 2 ({{n}} design rows):",
            g[g.seed == 1].set_index("group"),
            g[g.seed == 2].set_index("group"),
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
