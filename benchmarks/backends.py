"""The local backend against a Dask LocalCluster on the same tiny Plackett-Burman study.

Run: ``python benchmarks/backends.py [--workers 2] [--liggghts PATH]``.  The study is the
quickstart with 3 parameters and the smallest design (4 runs).  For each backend it prints the
wall time, the serial time of the runs (the sum of LIGGGHTS wall times), the parallel efficiency
``serial / (wall x workers)`` and the mean per-run overhead: the time from ``submit`` to the
future's result minus the LIGGGHTS wall time (deck rendering and parsing included, the same on
both).  The overhead of the Dask path is the difference of the two (target: < 0.5 s per run).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from concurrent.futures import Future
from pathlib import Path

import tomlkit

from calib.config.experiment import load_experiment
from calib.runner.backends.dask import DaskBackend
from calib.runner.backends.local import LocalBackend
from calib.runner.batch import run_specs
from calib.runs.liggghts import build_id, find_liggghts
from calib.runs.workspace import Workspace
from calib.study.screening import pb_design, specs_for

QUICKSTART = Path(__file__).resolve().parents[1] / "experiments" / "quickstart"


class Timed:
    """A backend proxy that records each run's submit-to-result latency."""

    def __init__(self, inner):
        self.inner = inner
        self.jobs = inner.jobs
        self.latencies: list[tuple[float, dict]] = []

    def submit(self, run_dir, spec, **kwargs) -> Future:
        t0 = time.perf_counter()
        fut = self.inner.submit(run_dir, spec, **kwargs)
        fut.add_done_callback(
            lambda f: self.latencies.append((time.perf_counter() - t0, f.result()))
        )
        return fut

    def cancel(self) -> None:
        self.inner.cancel()

    def close(self) -> None:
        self.inner.close()


def small_experiment(root: Path) -> Path:
    target = root / "quickstart3"
    shutil.copytree(QUICKSTART, target)
    path = target / "experiment.toml"
    doc = tomlkit.parse(path.read_text())
    del doc["parameters"]["cohesion_energy_density"]
    fixed = tomlkit.inline_table()
    fixed.update({"value": 10, "unit": "kJ/m3"})
    doc["material"]["cohesion_energy_density"] = fixed
    doc.setdefault("calibration", tomlkit.table())["smallest_design"] = True
    path.write_text(tomlkit.dumps(doc))
    return target


def measure(
    name: str, backend, specs: list[dict], workspace: Path, binary: str, workers: int
) -> dict:
    timed = Timed(backend)
    ws = Workspace(workspace)
    with ws:
        t0 = time.perf_counter()
        report = run_specs(ws, specs, binary=binary, backend=timed, progress=False)
        wall = time.perf_counter() - t0
    failed = [r for r in report.results if r is None or r.get("status") != "ok"]
    if failed:
        raise SystemExit(
            f"{name}: {len(failed)} run(s) failed: "
            f"{failed[0].get('reason') if failed[0] else 'missing'}"
        )
    serial = sum(r["wall_time_s"] for r in report.results)
    overhead = [lat - r["wall_time_s"] for lat, r in timed.latencies]
    return {
        "name": name,
        "runs": len(specs),
        "wall": wall,
        "serial": serial,
        "efficiency": serial / (wall * workers),
        "overhead": statistics.mean(overhead),
        "overhead_max": max(overhead),
        "results": report.results,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--liggghts", default=None)
    args = parser.parse_args()
    binary = find_liggghts(args.liggghts)
    with tempfile.TemporaryDirectory(prefix="calib-bench-") as tmp:
        root = Path(tmp)
        experiment = load_experiment(small_experiment(root))
        specs = specs_for(experiment, pb_design(experiment), build_id(binary))
        rows = [
            measure(
                "local", LocalBackend(args.workers), specs, root / "ws_local", binary, args.workers
            )
        ]
        t0 = time.perf_counter()
        dask = DaskBackend.local(n_workers=args.workers, threads_per_worker=1)
        dask.check_shared(root / "ws_dask")
        startup = time.perf_counter() - t0
        try:
            rows.append(measure("dask", dask, specs, root / "ws_dask", binary, args.workers))
        finally:
            dask.close()
    same = all(
        a["bfe_mJ"] == b["bfe_mJ"]
        and a["bulk_density_g_ml"] == b["bulk_density_g_ml"]
        and a["torque_curve"] == b["torque_curve"]
        for a, b in zip(rows[0]["results"], rows[1]["results"], strict=True)
    )
    print(f"tiny Plackett-Burman study: {len(specs)} runs, {args.workers} workers, {binary}")
    print(
        f"{'backend':8} {'wall s':>8} {'serial s':>9} {'efficiency':>10} "
        f"{'overhead/run s':>15} {'max s':>6}"
    )
    for r in rows:
        print(
            f"{r['name']:8} {r['wall']:8.2f} {r['serial']:9.2f} {r['efficiency']:10.2f} "
            f"{r['overhead']:15.3f} {r['overhead_max']:6.3f}"
        )
    extra = rows[1]["overhead"] - rows[0]["overhead"]
    print(
        f"Dask path overhead per run: {extra:+.3f} s "
        f"(target < 0.5 s: {'met' if extra < 0.5 else 'NOT met'})"
    )
    print(f"LocalCluster start + workspace check (once per study): {startup:.2f} s")
    print(f"physics identical on both backends: {same}")


if __name__ == "__main__":
    main()
