"""Simulations needed to calibrate, on twin targets: calib optimise against CMA-ES and random
search.

    python benchmarks/calibration.py [--targets 5] [--first-target 0] [--budget 24] [--jobs 2]
                                     [--seed 0] [--keep DIR] [--noise-seeds N]
                                     [--reuse-runs DIR ...]

Twin targets are drawn uniformly in the quickstart's parameter space (tiny preset, real LIGGGHTS
runs).  Each method gets the same budget of simulations and is judged by the same rule: the first
run whose BFE, bulk density and torque curve are all within the experiment's tolerances (its
score, the largest error / tolerance, is <= 1).  calib optimise counts its first runs (the
Plackett-Burman screening, or the space-filling strategy's Latin hypercube).  CMA-ES (the ``cma``
package) searches the coded box [-1, 1]^k from its centre with sigma0 = 0.5 and a population of
``--jobs`` x 2; random search draws uniformly.  Runs are shared through one workspace (a point that
two methods both ask for is simulated once, but counted by both).  The output is one line per target
and method, then the median and worst per method.  The workspaces are temporary unless
``--keep DIR`` names a directory for them (each method's ``proposals.json`` and ``history.csv`` can
then be read).  ``--reuse-runs DIR`` links the finished run directories under DIR (an earlier
``--keep``) into this benchmark's runs: a point simulated there is not simulated again, and it
counts for every method that asks for it as before.

``--noise-seeds N`` first runs ``calib noise`` once, N insertion seeds at the box's centre, and
puts those replicates in every calib method's workspace: the loop's surrogates then take their
measured run-to-run scatter as their white noise.  The N runs measure the deck, not a twin; they
are printed once and not counted in any twin's simulations.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
from pathlib import Path

import numpy as np
import tomlkit
from worked import with_strategy

from calib.calibrate.loop import optimise
from calib.config.experiment import load_experiment
from calib.runner.backends.local import LocalBackend
from calib.runner.batch import run_specs
from calib.runs.liggghts import build_id, find_liggghts
from calib.runs.workspace import RESULT, Workspace
from calib.study import trial as trials
from calib.study.noise import noise_study
from calib.study.trial import first_spec
from calib.study.twin import draw_values, make_twin

REPO = Path(__file__).resolve().parents[1]


def evaluate(ws: Workspace, exp, points: np.ndarray, binary: str, backend) -> list[dict]:
    build = build_id(binary)
    specs = [
        first_spec(exp, exp.space.as_dict(exp.space.to_physical(x[None, :])[0]), build=build)
        for x in points
    ]
    with ws:
        report = run_specs(ws, specs, binary=binary, backend=backend, progress=False)
    return report.results


def run_score(exp, result: dict, targets: dict, tol: dict) -> float:
    """The loop's own verdict on one run (inf unless it finished)."""
    return trials.judge(exp, trials.responses(exp, [result]), targets, tol)[1]


def random_search(ws, exp, targets, tol, budget, binary, backend, rng) -> int | None:
    k = len(exp.space)
    used = 0
    while used < budget:
        batch = rng.uniform(-1, 1, size=(min(backend.jobs, budget - used), k))
        for result in evaluate(ws, exp, batch, binary, backend):
            used += 1
            if run_score(exp, result, targets, tol) <= 1.0:
                return used
    return None


def cma_search(ws, exp, targets, tol, budget, binary, backend, seed) -> int | None:
    import cma

    k = len(exp.space)
    es = cma.CMAEvolutionStrategy(
        np.zeros(k),
        0.5,
        {"bounds": [-1, 1], "popsize": 2 * backend.jobs, "seed": seed + 1, "verbose": -9},
    )
    used = 0
    while used < budget:
        xs = es.ask()[: budget - used]
        results = evaluate(ws, exp, np.array(xs), binary, backend)
        scores = []
        for result in results:
            used += 1
            s = run_score(exp, result, targets, tol)
            if s <= 1.0:
                return used
            scores.append(min(s, 1e6))
        if len(xs) == es.popsize:
            es.tell(xs, scores)
    return None


def ours(
    twin_dir: Path,
    ws_root: Path,
    budget: int,
    binary: str,
    backend,
    strategy: str = "paper",
    noise: Path | None = None,
) -> int | None:
    twin_dir = with_strategy(twin_dir, strategy)
    if noise is not None:  # calib noise's replicates, in this workspace too
        link_runs(noise / "runs", ws_root / "runs")
        shutil.copy(noise / "noise.json", ws_root / "noise.json")
    exp = load_experiment(twin_dir)
    cal = optimise(exp, ws_root, binary=binary, max_runs=budget, backend=backend, progress=False)
    h = cal.history
    hits = h.index[h["meets_targets"]]
    return int(h.loc[hits[0], "run"]) if len(hits) else None


def link_runs(src: Path, dst: Path, finished_only: bool = False) -> None:
    """Every run directory under ``src`` linked into ``dst`` (a method's own workspace shares the
    runs); with ``finished_only``, only those with a result."""
    dst.mkdir(parents=True, exist_ok=True)
    for d in src.iterdir():
        if finished_only and not (d / RESULT).is_file():
            continue
        if not (dst / d.name).exists():
            (dst / d.name).symlink_to(d.resolve())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--targets", type=int, default=5)
    ap.add_argument(
        "--first-target", type=int, default=0, help="number of the first target (to extend a run)"
    )
    ap.add_argument("--budget", type=int, default=24)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--smallest-design",
        action="store_true",
        help="calib optimise screens with the smallest Plackett-Burman design "
        "(8 runs for 4 parameters)",
    )
    ap.add_argument(
        "--methods",
        nargs="+",
        default=["calib optimise", "CMA-ES", "random search"],
        help="of: calib optimise (the paper strategy), calib feasibility ([calibration] strategy = "
        '"feasibility"), calib space-filling (strategy = "space-filling"), CMA-ES, random search',
    )
    ap.add_argument(
        "--keep",
        type=Path,
        default=None,
        help="keep the workspaces in this (new) directory instead of a temporary one",
    )
    ap.add_argument(
        "--reuse-runs",
        type=Path,
        nargs="+",
        default=[],
        help="earlier --keep directories whose finished runs are linked in, not run again",
    )
    ap.add_argument(
        "--noise-seeds",
        type=int,
        default=0,
        help="first measure the deck's run-to-run scatter with this many replicates at the centre "
        "(calib noise), given to every calib method",
    )
    args = ap.parse_args()
    if args.keep is not None and args.keep.exists():
        ap.error(f"--keep {args.keep}: exists; name a new directory")
    binary = find_liggghts()
    base = load_experiment(REPO / "experiments" / "quickstart")
    tol = dict(base.tolerances)
    print(
        f"quickstart space ({', '.join(base.space.names)}), preset {base.preset}, "
        f"budget {args.budget}, first runs: the "
        f"{'smallest' if args.smallest_design else '12-run'} Plackett-Burman design (paper, "
        f"feasibility) or {len(base.space) + 2} Latin-hypercube runs (space-filling), "
        f"tolerances BFE {tol['bfe'] * 100:g} %, bulk density {tol['bulk_density'] * 100:g} %, "
        f"torque NRMSE {tol['torque_nrmse'] * 100:g} %"
    )
    counts: dict[str, list[int | None]] = {m: [] for m in args.methods}
    backend = LocalBackend(args.jobs)
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(scratch) if args.keep is None else args.keep
        tmp.mkdir(parents=True, exist_ok=True)
        shared = tmp / "runs-shared"
        for earlier in args.reuse_runs:
            for runs in earlier.glob("*/runs"):
                link_runs(runs, shared / "runs", finished_only=True)
        noise = None
        if args.noise_seeds:
            noise = tmp / "noise"
            report = noise_study(
                base,
                noise,
                base.values_at(),
                "the centre of the parameter space",
                seeds=args.noise_seeds,
                binary=binary,
                tolerances=tol,
                backend=backend,
                progress=False,
            )
            sd = ", ".join(
                f"{r['observable']} CV {r['cv_pct']:.2g} %"
                for r in report.table.to_dict(orient="records")
                if r["observable"] in ("bfe_mJ", "bulk_density_g_ml")
            )
            print(
                f"calib noise: {args.noise_seeds} replicates at the centre "
                f"({len(report.failed)} failed): {sd}; "
                "not counted per twin",
                flush=True,
            )
        for t in range(args.first_target, args.first_target + args.targets):
            twin_dir = tmp / f"twin{t}"
            for attempt in range(3):  # a twin whose run failed is drawn again (another point)
                values = draw_values(base, {}, seed=1000 + args.seed * 100 + t + 10_000 * attempt)
                try:
                    make_twin(base, twin_dir, values, shared, binary)
                    break
                except Exception as exc:
                    print(f"target {t}: twin run failed ({exc}); drawn again", flush=True)
                    shutil.rmtree(twin_dir, ignore_errors=True)
            else:
                continue
            if args.smallest_design:
                path = twin_dir / "experiment.toml"
                doc = tomlkit.parse(path.read_text())
                doc.setdefault("calibration", tomlkit.table())["smallest_design"] = True
                path.write_text(tomlkit.dumps(doc))
            exp = load_experiment(twin_dir)
            targets = trials.targets(exp)
            ws = Workspace(shared)
            # calib optimise keeps its proposals in its workspace: give each target its own,
            # sharing runs
            own = tmp / f"opt{t}"
            link_runs(shared / "runs", own / "runs")
            found = {}
            if "calib optimise" in args.methods:
                found["calib optimise"] = ours(
                    twin_dir, own, args.budget, binary, backend, noise=noise
                )
            if "calib feasibility" in args.methods:
                feas = tmp / f"feas{t}"
                link_runs(
                    own / "runs", feas / "runs"
                )  # the screening runs the paper strategy made, shared
                found["calib feasibility"] = ours(
                    twin_dir, feas, args.budget, binary, backend, "feasibility", noise
                )
            if "calib space-filling" in args.methods:
                sf = tmp / f"sf{t}"
                link_runs(own / "runs", sf / "runs")
                found["calib space-filling"] = ours(
                    twin_dir, sf, args.budget, binary, backend, "space-filling", noise
                )
            if "CMA-ES" in args.methods:
                found["CMA-ES"] = cma_search(
                    ws, exp, targets, tol, args.budget, binary, backend, args.seed + t
                )
            if "random search" in args.methods:
                found["random search"] = random_search(
                    ws,
                    exp,
                    targets,
                    tol,
                    args.budget,
                    binary,
                    backend,
                    np.random.default_rng(args.seed * 100 + t),
                )
            for name, n in found.items():
                counts[name].append(n)
            truth = ", ".join(
                f"{p.name}={values[p.name] / p.display_factor:.3g}" for p in base.space
            )
            print(
                f"target {t} ({truth}): "
                + "; ".join(
                    f"{name} {n if n is not None else f'not within {args.budget}'}"
                    for name, n in found.items()
                ),
                flush=True,
            )
    backend.close()
    print()
    for name, ns in counts.items():
        if not ns:
            continue
        reached = [n for n in ns if n is not None]
        failed = len(ns) - len(reached)
        penalised = [n if n is not None else args.budget + 1 for n in ns]
        median = statistics.median(penalised) if penalised else float("nan")
        worst = max(penalised) if penalised else float("nan")
        med = f"{median:g}" if median <= args.budget else f">{args.budget}"
        wst = f"{worst:g}" if worst <= args.budget else f">{args.budget}"
        print(
            f"{name:<15} median {med:>4} simulations, worst {wst:>4}; reached the tolerances on "
            f"{len(reached)} of {len(ns)} targets ({failed} not within the budget)"
        )


if __name__ == "__main__":
    main()
