"""One test against five: twins calibrated on the FT4 BFE test alone and on BFE + SE +
compressibility + shear cell + angle of repose, each with its posterior's 95 % bands.

    python benchmarks/identifiability.py [--twins 3] [--seed 400] [--jobs 2]
                                         [--out calib-runs/identifiability] [--table FILE] [--again]

The joint experiment is built from the shipped ones (``joint_experiment``): the FT4 cycle deck of
``experiments/quickstart_cycle`` (its BFE with the torque curve and the poured bulk density, and its
specific energy, from one run), the heap of ``experiments/quickstart_heap``, the compressibility of
``experiments/quickstart_compressibility`` and the shear cell of
``experiments/quickstart_shear_cell``, each with its own tolerances (their replicate scatter, in
their files).  Each twin is drawn uniformly in the quickstart's parameter space with the seed
``--seed + k`` and simulated once (``calib twin``, insertion seed 2); it is then calibrated twice,
as the quickstart tutorial does (``calib optimise``, ``calib noise --seeds 4 --at best``,
``calib posterior``):

- (a) ``bfe``: the FT4 BFE measurement alone (BFE, torque curve, poured bulk density);
- (b) ``joint``: all five measurements.

Both use the same FT4 deck, so they share one runs directory and (a) pays only for the FT4 runs (b)
did not ask for.  Per twin, calibration and parameter: the trials to converge (or the budget), the
best trial's distance from the truth and the posterior's 95 % band width, both in units of the
parameter's range (in its own scale: log parameters in log), and whether the truth is inside.

The issue asks for twins in the two paper powders' EEPA boxes; those decks cost several times the
quickstart's Hertz ones on every rig, so this script draws in the quickstart's Hertz space
(``--space`` names the experiment whose space and material it takes: only ``quickstart_cycle`` is
wired).  Resumable: every calibration's workspace is kept under ``--out`` (``calib optimise``
resumes), and a (twin, calibration) whose rows are in the table is not run again (``--again``
samples its posterior again from the kept workspace, without a run: a changed posterior on the same
calibration).  A seed whose twin
simulation fails (a lost particle, an unstable contact) is skipped, named, for the next seed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd
import tomlkit
from worked import calibrate_and_sample, coded_interval, sample_posterior

from calib.config.experiment import load_experiment
from calib.errors import CalibError
from calib.runs.liggghts import find_liggghts
from calib.runs.workspace import atomic_write_csv, atomic_write_text
from calib.study.twin import draw_values, make_twin

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = REPO / "experiments"
#: the rigs besides the FT4 (measurement name -> shipped experiment)
OTHERS = {
    "heap": "quickstart_heap",
    "cps": "quickstart_compressibility",
    "shear": "quickstart_shear_cell",
}


def joint_experiment(out: Path) -> Path:
    """The quickstart_cycle file with its BFE and SE measurements and one measurement per other
    rig (its settings table, measured keys and tolerances from that rig's shipped experiment)."""
    doc = tomlkit.parse((EXPERIMENTS / "quickstart_cycle" / "experiment.toml").read_text())
    doc["name"] = "identifiability"
    doc["measurements"] = [m for m in doc["measurements"] if m["name"] in ("bfe", "se")]
    del doc["targets"]["conditioned_bulk_density_tolerance"]
    out.mkdir(parents=True, exist_ok=True)
    (out / "bfe_ft4.csv").write_bytes(
        (EXPERIMENTS / "quickstart_cycle" / "bfe_ft4.csv").read_bytes()
    )
    for name, exp in OTHERS.items():
        other = tomlkit.parse((EXPERIMENTS / exp / "experiment.toml").read_text())
        rig = other["deck"]
        entry = tomlkit.table()
        entry.add("name", name)
        entry.add("rig", rig)
        settings = {
            k: v
            for k, v in other[rig].items()
            if k not in ("particle_shape", "aspect_ratio", "contact_model")
        }
        if settings:
            entry.add(rig, settings)
        measured = dict(other["measured"])
        if "curve" in measured:
            (out / measured["curve"]).write_bytes(
                (EXPERIMENTS / exp / measured["curve"]).read_bytes()
            )
        entry.add("measured", measured)
        entry.add("targets", dict(other["targets"]))
        doc["measurements"].append(entry)
    atomic_write_text(out / "experiment.toml", tomlkit.dumps(doc))
    return out


def bfe_only(twin_dir: Path, out: Path) -> Path:
    """The twin with only its FT4 BFE measurement: calibration (a)."""
    doc = tomlkit.parse((twin_dir / "experiment.toml").read_text())
    doc["measurements"] = [m for m in doc["measurements"] if m["name"] == "bfe"]
    del doc["targets"]["specific_energy_tolerance"]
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
        (ws / "runs").symlink_to(shared_runs.resolve())
    started = time.perf_counter()
    cal, _ = calibrate_and_sample(exp, ws, binary, jobs)
    band = coded_interval(exp, ws, 0.95)
    rows = []
    for p in exp.space:
        truth = p.to_coded(values[p.name])
        best = float(cal.best[f"coded_{p.name}"]) if cal.best is not None else float("nan")
        lo, hi = band[p.name]
        rows.append(
            {
                "twin_seed": seed,
                "calibration": which,
                "parameter": p.name,
                "truth": values[p.name] / p.display_factor,
                "calibrated": p.to_physical(best) / p.display_factor
                if cal.best is not None
                else float("nan"),
                "distance_of_range": abs(best - truth) / 2.0,
                "low95": p.to_physical(lo) / p.display_factor,
                "high95": p.to_physical(hi) / p.display_factor,
                "width95_of_range": (hi - lo) / 2.0,
                "inside95": bool(lo <= truth <= hi),
                "converged": cal.converged,
                "trials": len(cal.history),
                "wall_s": round(time.perf_counter() - started, 1),
            }
        )
    return rows


def resample(exp_dir: Path, ws: Path, before: pd.DataFrame, values: dict) -> list[dict]:
    """The rows of a finished calibration with a new posterior on its kept history and replicates
    (no run: a resumed calibration would re-run every run whose deck has changed since); the
    calibration's own columns are kept."""
    exp = load_experiment(exp_dir)
    sample_posterior(exp, ws)
    band = coded_interval(exp, ws, 0.95)
    rows = []
    for p in exp.space:
        row = before[before["parameter"] == p.name].iloc[0].to_dict()
        truth = p.to_coded(values[p.name])
        lo, hi = band[p.name]
        row.update(
            {
                "low95": p.to_physical(lo) / p.display_factor,
                "high95": p.to_physical(hi) / p.display_factor,
                "width95_of_range": (hi - lo) / 2.0,
                "inside95": bool(lo <= truth <= hi),
            }
        )
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--twins",
        type=int,
        default=3,
        help="twins to calibrate; a seed whose twin simulation fails is skipped for the next",
    )
    ap.add_argument("--seed", type=int, default=400, help="twin k is drawn with seed + k")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("calib-runs/identifiability"))
    ap.add_argument(
        "--table",
        type=Path,
        default=None,
        help="the results table (default OUT/identifiability.csv)",
    )
    ap.add_argument("--space", default="quickstart_cycle", choices=["quickstart_cycle"])
    ap.add_argument(
        "--again",
        action="store_true",
        help="sample the finished twins' posteriors again from their kept workspaces (no run; the "
        "calibration's columns are kept)",
    )
    args = ap.parse_args()
    binary = find_liggghts()
    args.out.mkdir(parents=True, exist_ok=True)
    base = load_experiment(joint_experiment(args.out / "joint_base"))
    table_path = args.table or args.out / "identifiability.csv"
    table = pd.read_csv(table_path) if table_path.is_file() else pd.DataFrame()
    seeds: list[int] = []  # the twins calibrated: the first --twins seeds whose twin simulation ran
    candidate = args.seed
    while len(seeds) < args.twins and candidate < args.seed + 3 * args.twins:
        seed, candidate = candidate, candidate + 1
        values = draw_values(base, {}, seed)
        twin_dir = args.out / f"twin_{seed}"
        if not (twin_dir / "experiment.toml").is_file():
            try:  # a failed twin run is kept in twin_runs: a resumed benchmark skips it at once
                make_twin(
                    base,
                    twin_dir,
                    values,
                    args.out / "twin_runs",
                    binary,
                    insertion_seed=base.seed + 1,
                )
            except CalibError as exc:
                print(f"twin {seed} skipped: {exc}", flush=True)
                continue
        seeds.append(seed)
        shared = args.out / f"runs_{seed}"
        for which, exp_dir in (
            ("joint", twin_dir),
            ("bfe", bfe_only(twin_dir, args.out / f"twin_{seed}_bfe")),
        ):
            ws = args.out / f"ws_{seed}_{which}"
            mine = (
                (table["twin_seed"] == seed) & (table["calibration"] == which)
                if len(table)
                else None
            )
            if mine is not None and mine.any():
                if not (args.again and (ws / "history.csv").is_file()):
                    continue
                rows = resample(exp_dir, ws, table[mine], values)
                table = table[~mine]
            else:
                rows = calibrate(exp_dir, ws, shared, binary, args.jobs, values, seed, which)
            table = pd.concat([table, pd.DataFrame(rows)], ignore_index=True)
            atomic_write_csv(table_path, table)
            t = pd.DataFrame(rows)
            print(
                f"twin {seed} {which:>5}: {t['trials'].iloc[0]} trials, "
                f"converged {t['converged'].iloc[0]}; "
                + ", ".join(
                    f"{r.parameter} off by {r.distance_of_range:.0%}, "
                    f"95 % band {r.width95_of_range:.0%}"
                    f"{'' if r.inside95 else ' (truth outside)'}"
                    for r in t.itertuples()
                )
                + f" ({t['wall_s'].iloc[0]:.0f} s)",
                flush=True,
            )
    done = table[table["twin_seed"].isin(seeds)] if len(table) else table
    if len(done):
        print()
        for which in ("bfe", "joint"):
            d = done[done["calibration"] == which]
            if not len(d):
                continue
            narrow = d.groupby("twin_seed")["width95_of_range"].apply(
                lambda w: int((w < 0.30).sum())
            )
            print(
                f"{which:>5}: median "
                f"{d.groupby('twin_seed')['trials'].first().median():.0f} trials; truth inside "
                f"{d['inside95'].mean():.0%} of the bands; bands under 30 % of the range per twin: "
                f"{', '.join(str(n) for n in narrow)}; "
                + ", ".join(
                    f"{p} width {g['width95_of_range'].median():.0%}"
                    for p, g in d.groupby("parameter", sort=False)
                )
            )


if __name__ == "__main__":
    main()
