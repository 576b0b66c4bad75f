"""Does the heap's angle see friction and rolling friction?  The slope preset's angle of repose
against the particles' friction and rolling friction, beyond the replicate scatter.

    python benchmarks/heap_slope.py [--preset quick] [--seeds 1 2 3] [--jobs 2]
                                    [--workspace DIR] [--plot FILE] [--ends-only]
                                    [--line friction|rolling_friction]

The quickstart heap (``experiments/quickstart_heap``: Hertz bi-spheres, E = 5 MPa) at low cohesion
(1 kJ/m3, the box's floor) and wall friction 0.3, on two lines through one centre (friction 0.5,
rolling friction 0.1): friction 0.2, 0.5, 0.8 at rolling friction 0.1, and rolling friction
0.02, 0.1, 0.3 at friction 0.5; each point at every insertion seed.

Every finished run is kept in ``benchmarks/results/heap_slope_<preset>_runs.json`` (keyed by its
point, seed and run id: a run whose physics changed gets a new id and runs again), so a second
call resumes instead of re-running; the workspace (default ``calib-runs/heap_slope``) keeps the
run directories.  Written: ``benchmarks/results/heap_slope_<preset>.md``, the table per point
(mean and standard deviation over the seeds of the angle of repose, the equivalent shape's angle,
the heap's height), each line's effect (last point minus first) against the pooled replicate
standard deviation, and the cost per run; ``--plot`` draws the centre's first seed's heap;
``--ends-only`` starts no run at the centre (the lines' ends are what the effects compare; the
centre's finished runs still count), ``--line`` runs one line's points only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import resource
import statistics
import sys
from pathlib import Path

from calib.config.experiment import load_experiment
from calib.rigs.heap.plot import plot_heap
from calib.runner.backends.local import LocalBackend
from calib.runner.batch import run_specs
from calib.runs.liggghts import build_id, find_liggghts
from calib.runs.spec import run_id
from calib.runs.workspace import Workspace, atomic_write_json, atomic_write_text
from calib.study.trial import first_spec

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
EXPERIMENT = REPO / "experiments" / "quickstart_heap"
FIXED = {"cohesion_energy_density": 1e3}  # SI: J/m3
CENTRE = {"friction": 0.5, "rolling_friction": 0.1, "friction_wall": 0.3}
LINES = {
    "friction": (0.2, 0.5, 0.8),
    "rolling_friction": (0.02, 0.1, 0.3),
    "friction_wall": (0.1, 0.3, 0.6),
}
KEPT = (
    "status",
    "reason",
    "angle_of_repose_deg",
    "flank_angles_deg",
    "equivalent_angle_deg",
    "surface_angle_deg",
    "heap_height_mm",
    "toe_radius_mm",
    "fill_height_mm",
    "wall_time_s",
)


def points() -> list[dict]:
    """The distinct points of both lines (the centre once)."""
    out: list[dict] = []
    for name, levels in LINES.items():
        for level in levels:
            p = {**CENTRE, name: level}
            if p not in out:
                out.append(p)
    return out


def key(point: dict, seed: int) -> str:
    return " ".join(f"{n}={point[n]:g}" for n in CENTRE) + f" seed={seed}"


def spread(values: list[float]) -> tuple[float, float]:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return math.nan, math.nan
    return statistics.mean(finite), statistics.stdev(finite) if len(finite) > 1 else math.nan


def write_markdown(path: Path, store: dict, args, command: str) -> None:
    runs = store["runs"]
    # every call that added runs to the store, in order, then this one
    commands = list(dict.fromkeys([*store.get("commands", []), command]))
    lines = [
        *[f"`{c}`  " for c in commands],
        "",
        f"The quickstart heap (`experiments/quickstart_heap`, Hertz bi-spheres, E = 5 MPa), preset "
        f"`{args.preset}`, the plate's surface `{args.plate}`, cohesion 1 kJ/m³, insertion seeds "
        f"{', '.join(map(str, args.seeds))} (a row's runs: those its commands ran); "
        f"{args.jobs} runs at a time on a 2-core machine shared "
        "with other simulations. The angle of repose is the rig's observable (the slot's fitted "
        "flanks, the cylinder's equivalent cone); the other angle is its diagnostic (the slot's "
        "equivalent ridge, the cylinder's silhouette fit).",
        "",
        "| friction | rolling friction | wall friction | runs ok | angle of repose (deg) "
        "| the other angle (deg) | heap height (mm) |",
        "|---|---|---|---|---|---|---|",
    ]
    table: dict[tuple[float, ...], dict] = {}
    for p in points():
        rows = [runs.get(key(p, s)) for s in args.seeds]
        if not any(rows):
            continue
        ok = [r for r in rows if r and r["result"].get("status") == "ok"]
        stat = {
            name: spread([r["result"].get(name, math.nan) for r in ok])
            for name in ("angle_of_repose_deg", "heap_height_mm")
        }
        stat["other"] = spread(
            [
                r["result"].get(
                    "equivalent_angle_deg", r["result"].get("surface_angle_deg", math.nan)
                )
                for r in ok
            ]
        )
        stat["n"] = len(ok)
        stat["values"] = [r["result"]["angle_of_repose_deg"] for r in ok]
        table[tuple(p[n] for n in CENTRE)] = stat
        a, e, h = (stat[n] for n in ("angle_of_repose_deg", "other", "heap_height_mm"))
        lines.append(
            f"| {p['friction']:g} | {p['rolling_friction']:g} | {p['friction_wall']:g} | "
            f"{len(ok)}/{sum(1 for r in rows if r)} | "
            f"{a[0]:.1f} ± {a[1]:.1f} | {e[0]:.1f} ± {e[1]:.1f} | {h[0]:.1f} ± {h[1]:.1f} |"
        )
    sds = [s["angle_of_repose_deg"][1] for s in table.values() if s["n"] > 1]
    pooled = math.sqrt(statistics.mean([s * s for s in sds])) if sds else math.nan
    lines += ["", f"Pooled replicate standard deviation of the angle: {pooled:.2f}°.", ""]
    for name, levels in LINES.items():
        first = {**CENTRE, name: levels[0]}
        last = {**CENTRE, name: levels[-1]}
        sa = table.get(tuple(first[n] for n in CENTRE))
        sb = table.get(tuple(last[n] for n in CENTRE))
        if sa is None or sb is None:
            continue
        a, b = sa["angle_of_repose_deg"][0], sb["angle_of_repose_deg"][0]
        se = pooled * math.sqrt(1 / max(sa["n"], 1) + 1 / max(sb["n"], 1))
        lines.append(
            f"- {name.replace('_', ' ')} {levels[0]:g} → {levels[-1]:g}: the angle moves "
            f"{b - a:+.1f}° ({(b - a) / pooled:+.1f} pooled replicate standard deviations, "
            f"t = {(b - a) / se:+.1f} against the standard error of the difference of the means)."
        )
    walls = [r["result"].get("wall_time_s", math.nan) for r in runs.values()]
    walls = [w for w in walls if math.isfinite(w)]
    cpu = [b["cpu_s"] / b["runs"] for b in store.get("batches", []) if b["runs"]]
    lines += [
        "",
        f"Cost: {len(walls)} runs, wall time per run median {statistics.median(walls):.0f} s "
        f"(range {min(walls):.0f}–{max(walls):.0f} s)"
        + (
            f"; LIGGGHTS CPU time per run {statistics.mean(cpu):.0f} s (the batches' child CPU "
            "time over their runs)"
            if cpu
            else ""
        )
        + ".",
        "",
        "Per run (angle of repose, deg): "
        + "; ".join(
            f"{k}: {v['result'].get('angle_of_repose_deg', math.nan):.1f}"
            for k, v in sorted(runs.items())
        ),
        "",
    ]
    atomic_write_text(path, "\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--workspace", type=Path, default=REPO / "calib-runs" / "heap_slope")
    ap.add_argument("--plot", type=Path, default=None)
    ap.add_argument("--ends-only", action="store_true")
    ap.add_argument("--line", choices=tuple(LINES), nargs="+", default=None)
    ap.add_argument(
        "--plate",
        choices=("rough", "wall"),
        default="rough",
        help="the plate's surface ([heap] plate_friction); wall: its own store and page",
    )
    args = ap.parse_args()
    command = "python benchmarks/heap_slope.py " + " ".join(sys.argv[1:])
    exp = load_experiment(EXPERIMENT)
    if args.plate != "rough":
        exp = with_plate(exp, args.plate)
    binary = find_liggghts()
    build = build_id(binary)
    tag = args.preset if args.plate == "rough" else f"{args.preset}_{args.plate}_plate"
    store_path = RESULTS / f"heap_slope_{tag}_runs.json"
    store = json.loads(store_path.read_text()) if store_path.is_file() else {"runs": {}}
    store.setdefault("batches", [])
    todo: dict[str, dict] = {}
    for p in points():
        if args.ends_only and p == CENTRE:
            continue
        if args.line and not any(
            all(p[n] == CENTRE[n] for n in LINES if n != line) for line in args.line
        ):
            continue
        for seed in args.seeds:
            spec = first_spec(
                dataclasses.replace(exp, seed=seed),
                exp.values_at({**FIXED, **p}),
                build=build,
                preset=args.preset,
            )
            k = key(p, seed)
            if store["runs"].get(k, {}).get("run_id") != run_id(spec):
                todo[k] = spec
    print(f"{len(todo)} runs to do, {len(store['runs'])} kept", flush=True)
    with Workspace(args.workspace) as ws:
        if todo:
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            report = run_specs(
                ws,
                list(todo.values()),
                binary=binary,
                backend=LocalBackend(args.jobs),
                progress=False,
            )
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            store["batches"].append({"runs": report.executed, "cpu_s": round(cpu, 1)})
            store.setdefault("commands", []).append(command)
            for (k, spec), result in zip(todo.items(), report.results, strict=True):
                if result is None:
                    continue
                store["runs"][k] = {
                    "run_id": run_id(spec),
                    "result": {n: result[n] for n in KEPT if n in result},
                }
            atomic_write_json(store_path, store)
        if args.plot:
            centre = first_spec(
                dataclasses.replace(exp, seed=args.seeds[0]),
                exp.values_at({**FIXED, **CENTRE}),
                build=build,
                preset=args.preset,
            )
            plot_heap(ws.run_dir(centre), args.plot)
    write_markdown(RESULTS / f"heap_slope_{tag}.md", store, args, command)
    print((RESULTS / f"heap_slope_{tag}.md").read_text())


def with_plate(exp, plate: str):
    """The experiment with its heap's plate surface ``plate``."""
    m = exp.measurements[0]
    settings = dataclasses.replace(m.settings, plate_friction=plate)
    return dataclasses.replace(exp, measurements=(dataclasses.replace(m, settings=settings),))


if __name__ == "__main__":
    main()
