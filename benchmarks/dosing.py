"""Wall time of dosing-wheel runs (tiny by default, quick with --quick) and of the analyses on a
synthetic paper-size frame set (1.2e5 bi-spheres, 50 frames, in memory: the dump reading is
benchmarked in benchmarks/coarse_grain.py).

    python benchmarks/dosing.py [--quick] [--no-run] [--frames 50] [--bodies 120000] [--keep DIR]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from calib.material.properties import Material
from calib.rigs.dosing import analysis
from calib.rigs.dosing.deck import get_preset
from calib.rigs.dosing.geometry import DosingGeometry
from calib.runs.liggghts import find_liggghts


def run_preset(name: str, binary: str, keep: Path | None = None) -> None:
    from calib.rigs.dosing.run import analyse_run
    from calib.study.dosing import run_dosing

    material = Material.build("hertz_sjkr2", {"youngs_modulus": 5e6})
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        [(run_dir, r)] = run_dosing(
            material,
            speed_rpm=None,
            time_s=None,
            preset=name,
            workspace=keep or Path(tmp),
            binary=binary,
            timeout_s=None,
            force=True,
        )
        t1 = time.perf_counter()
        s = analyse_run(run_dir)
        t2 = time.perf_counter()
    p = get_preset(name)
    print(
        f"preset {name}: {r['status']} ({r['reason']}); {r.get('particles_inserted')} bi-spheres, "
        f"{p.time_s:g} s at {p.speed_rpm:g} rpm, {r['deck']['rotate_steps']} steps of "
        f"{r['deck']['timestep_s']:g} s"
    )
    print(
        f"  LIGGGHTS wall time {r['wall_time_s']:.1f} s (run_dosing {t1 - t0:.1f} s), "
        f"analyses {t2 - t1:.2f} s"
    )
    print(
        f"  mass inserted {r.get('mass_inserted_g', math.nan):.3f} g, "
        f"out {r.get('mass_out_g', math.nan):.3f} g, "
        f"mean flow {s['mean_flow_rate_g_s']:.3f} g/s, CV {s['flow_peakiness_cv']:.2f}, "
        f"floor covered {s['floor_covered_area_mm2']:.0f} mm2, "
        f"mass balance error {r.get('mass_balance_error')}"
    )


def synthetic(n_bodies: int, n_frames: int, seed: int = 11) -> None:
    g = DosingGeometry().scaled(5.0)
    rng = np.random.default_rng(seed)
    r = 0.5e-3
    timers = dict.fromkeys(("bodies", "bins", "layers", "floor"), 0.0)
    edges = np.linspace(-g.housing_radius, g.housing_radius, 5)
    per_frame, series_frames = [], []
    n_contacts = 3 * n_bodies
    for k in range(n_frames):
        # bodies spread over the wheel's disc, the hopper and the floor; two spheres per body
        cx = rng.uniform(-g.housing_radius, g.housing_radius, n_bodies)
        cz = rng.uniform(g.floor_z, g.top_z, n_bodies)
        cy = rng.uniform(-0.5 * g.wheel_width, 0.5 * g.wheel_width, n_bodies)
        mol = np.repeat(np.arange(1, n_bodies + 1), 2)
        off = np.tile([-0.25 * r, 0.25 * r], n_bodies)
        data = {
            "mol": mol,
            "mass": np.full(2 * n_bodies, 1e-6),
            "x": np.repeat(cx, 2) + off,
            "y": np.repeat(cy, 2),
            "z": np.repeat(cz, 2),
        }
        xi = rng.uniform(-g.housing_radius, g.housing_radius, (n_contacts, 3))
        xj = xi + rng.normal(0, r, (n_contacts, 3))
        f = rng.normal(0, 1e-3, (n_contacts, 3))
        t0 = time.perf_counter()
        b = analysis.bodies(data)
        t1 = time.perf_counter()
        series_frames.append((0.1 * k, 0.05 * k, b))
        analysis.bin_mass(b, 0.05 * k, g)
        t2 = time.perf_counter()
        fc = analysis.compressive_normal_force(xi, xj, f)
        per_frame.append(analysis.layer_force_mass(0.5 * (xi + xj), fc, b, edges, g.housing_radius))
        t3 = time.perf_counter()
        mask = analysis.on_floor(b, g, 1.25 * r)
        analysis.covered_area(b["x"][mask], b["y"][mask], 2.5 * r, 0.5 * g.floor_x, 0.5 * g.floor_y)
        t4 = time.perf_counter()
        timers["bodies"] += t1 - t0
        timers["bins"] += t2 - t1
        timers["layers"] += t3 - t2
        timers["floor"] += t4 - t3
    t0 = time.perf_counter()
    series = analysis.bin_mass_series(series_frames, g)
    analysis.reduction_rates(series, g)
    analysis.layer_profile(per_frame, edges)
    t = np.linspace(0, 22, 221)
    analysis.peakiness(analysis.flow_rate(t, np.cumsum(rng.uniform(0, 1e-4, 221)))["flow_rate_g_s"])
    timers["series+flow"] = time.perf_counter() - t0
    total = sum(timers.values())
    print(
        f"synthetic analyses: {n_bodies} bi-spheres ({2 * n_bodies} spheres), "
        f"{n_contacts} contacts per frame, "
        f"{n_frames} frames: {total:.2f} s on one core (target < 60 s)"
    )
    print("  " + ", ".join(f"{k} {v:.2f} s" for k, v in timers.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="also run the quick preset (minutes)")
    ap.add_argument("--no-run", action="store_true", help="skip the LIGGGHTS runs")
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--bodies", type=int, default=120_000)
    ap.add_argument("--liggghts", default=None)
    ap.add_argument(
        "--keep",
        type=Path,
        default=None,
        help="workspace that keeps the run directories (default: a temporary one)",
    )
    args = ap.parse_args()
    if not args.no_run:
        binary = find_liggghts(args.liggghts)
        run_preset("tiny", binary, args.keep)
        if args.quick:
            run_preset("quick", binary, args.keep)
    synthetic(args.bodies, args.frames)


if __name__ == "__main__":
    main()
