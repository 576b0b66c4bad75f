"""``calib dosing run``: a powder in the dosing wheel (hopper, wheel with dose units, vibrating
floor), one run per insertion seed, through the runner like every other run; ``calib dosing
predict``: the wheel at points of a calibration's posterior, each run analysed, their spread the
posterior predictive of the dosing figures."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from ..config.experiment import Experiment
from ..errors import CalibError
from ..material.particles import MAX_SEED, check_seed
from ..material.properties import Material
from ..report.predict import plot_groups, plot_predict
from ..rigs import get_rig
from ..rigs.presets import sphere_radius as calibration_radius
from ..runner.backends.local import Backend
from ..runner.batch import run_specs
from ..runs.liggghts import build_id
from ..runs.workspace import Workspace, atomic_write_csv
from .calibrated import MaterialSource
from .predict import (
    check_workspace,
    draw,
    finished,
    names,
    spread,
    summarise_columns,
    write_tables,
)

DOSING = "dosing_wheel"


def run_dosing(
    source: MaterialSource | Material,
    *,
    preset: str,
    workspace: Path,
    binary: str,
    speed_rpm: float | None = None,
    time_s: float | None = None,
    sphere_radius: float | None = None,
    timeout_s: float | None = None,
    seed: int | None = None,
    replicates: int = 1,
    force: bool = False,
    backend: Backend | None = None,
    progress: bool = False,
) -> list[tuple[Path, dict]]:
    """Run the dosing wheel in ``workspace`` (or reuse its finished results): one run per insertion
    seed ``seed``, ``seed + 1``, ... (``replicates`` of them, differing only in the seed).

    ``speed_rpm``, ``time_s`` and ``sphere_radius`` (m) of None take the preset's values (tiny:
    60 rpm for 1 s, spheres of 1 mm radius); the first insertion seed is ``seed``, else the
    source's.  The runs go through the runner on ``backend``
    (default: local processes): resumed, locked, shown with progress, on Dask when asked.  With
    ``force`` a finished result is archived and the run made again.
    """
    if isinstance(source, Material):
        source = MaterialSource(source)
    if isinstance(replicates, bool) or not isinstance(replicates, int) or replicates < 1:
        raise CalibError(f"must be a positive integer, got {replicates!r}", field="--replicates")
    first = source.seed if seed is None else check_seed(seed, "--seed")
    if first + replicates - 1 > MAX_SEED:
        raise CalibError(
            f"the last insertion seed, {first + replicates - 1}, is above {MAX_SEED}",
            field="--replicates",
        )
    rig = get_rig(DOSING)
    settings = rig.settings(preset, speed_rpm=speed_rpm, time_s=time_s, sphere_radius=sphere_radius)
    build = build_id(binary)
    specs = [
        rig.spec(
            settings,
            source.material,
            preset=preset,
            seed=first + k,
            numerics=source.numerics,
            build=build,
        )
        for k in range(replicates)
    ]
    with Workspace(workspace) as ws:
        if force:
            for spec in specs:
                ws.archive_result(ws.prepare(spec))
        report = run_specs(
            ws,
            specs,
            binary=binary,
            backend=backend,
            timeout_s=timeout_s,
            progress=progress,
            label="dosing",
        )
    return list(zip(report.run_dirs, report.results, strict=True))


@dataclass
class DosingPrediction:
    """A dosing wheel run at N points of a calibration's posterior (or its prior box) and K
    insertion seeds at the median: the tables, what predictive.json holds, the files written."""

    table: pd.DataFrame  # one row per point: its parameters and the paper's analyses
    replicates: pd.DataFrame  # one row per insertion seed at the median point
    record: dict
    written: list[Path]
    failed: int
    ratio: dict = field(default_factory=dict)


def prediction_dir(workspace: Path, preset: str, sphere_radius: float | None = None) -> Path:
    """Where a dosing prediction at ``preset`` is written: one directory per preset and particle
    size (``sphere_radius`` in m, None: the preset's), as their decks differ and their figures
    are not comparable."""
    size = "" if sphere_radius is None else f"_r{sphere_radius * 1e3:g}mm"
    return Path(workspace) / "predict" / f"dosing_{preset}{size}"


def predict_dosing(
    source: Experiment,
    workspace: Path,
    *,
    samples: int,
    replicates: int,
    binary: str,
    seed: int = 0,
    prior: bool = False,
    preset: str = "tiny",
    speed_rpm: float | None = None,
    time_s: float | None = None,
    sphere_radius: float | None = None,
    backend: Backend | None = None,
    timeout_s: float | None = None,
    progress: bool = True,
) -> DosingPrediction:
    """The dosing wheel with the calibrated powder at ``samples`` points of the workspace's
    posterior.csv (``prior``: points uniform in the calibration's box), drawn with ``seed`` as
    ``calib predict`` draws them, each at the experiment's insertion seed S; and ``replicates``
    runs at the median point with seeds S, S + 1, ....  Each finished run is analysed as ``calib
    dosing analyse`` does; the spread of each figure over the points is the predictive, the
    replicates' its share from the deck's own scatter.  Writes predictive.csv, replicates.csv,
    predictive.json and predictive.png (``prior_`` before the first three for the prior) to
    ``prediction_dir(workspace, preset, sphere_radius)``.  ``sphere_radius`` (m) of None runs
    the calibration's particle size (its experiment's preset's: 1 mm at tiny and quick), as the
    calibrated parameters hold at that size only: the dosed mass and the force per mass by layer
    change with it (benchmarks/dosing_posterior.py, quick preset)."""
    if isinstance(samples, bool) or samples < 0 or samples == 1:
        raise CalibError(
            f"needs 0 (the median's replicates only) or at least 2 samples, got {samples}",
            field="--samples",
        )
    if replicates < 0 or replicates == 1:
        raise CalibError(
            f"needs 0 (no split) or at least 2 replicates, got {replicates}", field="--replicates"
        )
    if samples == 0 and replicates == 0:
        raise CalibError("nothing to run: give --samples or --replicates", field="--samples")
    if seed < 0:
        raise CalibError(f"must be a non-negative integer, got {seed}", field="--seed")
    rig = get_rig(DOSING)
    if preset not in rig.presets:
        raise CalibError(
            f"the dosing wheel has no {preset!r} preset; it has {', '.join(rig.presets)}",
            field="--preset",
        )
    first = source.seed
    if first + max(replicates, 1) - 1 > MAX_SEED:
        raise CalibError(
            f"the last insertion seed, {first + replicates - 1}, is above {MAX_SEED}",
            field="--replicates",
        )
    check_workspace(source, workspace)
    points, rows, median = draw(source, workspace, max(samples, 2), seed, prior)
    if samples == 0:
        points, rows = [], []
    if sphere_radius is None:
        sphere_radius = calibration_radius(source.preset)
    settings = rig.settings(preset, speed_rpm=speed_rpm, time_s=time_s, sphere_radius=sphere_radius)
    build = build_id(binary)

    def spec(values: dict[str, float], insertion_seed: int) -> dict:
        return rig.spec(
            settings,
            source.material(source.values_at(values)),
            preset=preset,
            seed=insertion_seed,
            numerics=source.numerics,
            build=build,
        )

    specs = [spec(v, first) for v in points]
    seeds = [first + k for k in range(replicates)]
    rep_specs = [spec(median, s) for s in seeds]
    columns = list(rig.metrics_units)
    directory = prediction_dir(workspace, preset, settings.sphere_radius)
    files = names(prior)
    with Workspace(workspace) as ws:
        report = run_specs(
            ws,
            [*specs, *rep_specs],
            binary=binary,
            backend=backend,
            timeout_s=timeout_s,
            progress=progress,
            label="dosing prior samples" if prior else "dosing samples",
        )

        def analysed(run_dir: Path, result: dict | None) -> dict:
            """A run's status, reason, CPU time and figures (NaN for a failed run)."""
            head = {"wall_time_s": (result or {}).get("wall_time_s", math.nan)}
            nan = dict.fromkeys(columns, math.nan)
            if result is None or result.get("status") != "ok":
                reason = (result or {}).get("reason", "no result")
                return {"status": "failed", "reason": reason, **head, **nan}
            try:
                figures = rig.metrics(run_dir, result)
            except CalibError as exc:  # a run that never reached its discharge
                return {"status": "failed", "reason": exc.detail, **head, **nan}
            return {"status": "ok", "reason": "", **head, **figures}

        done = list(zip(report.run_dirs, report.results, strict=True))
        table = pd.DataFrame(
            [
                {
                    "sample": i + 1,
                    ("draw" if prior else "posterior_row"): row,
                    **{q.label: values[q.name] / q.display_factor for q in source.space},
                    "run_id": d.name,
                    **analysed(d, r),
                }
                for i, (row, values, (d, r)) in enumerate(
                    zip(rows, points, done[: len(specs)], strict=True)
                )
            ],
            columns=[
                "sample",
                "draw" if prior else "posterior_row",
                *(q.label for q in source.space),
                "run_id",
                "status",
                "reason",
                "wall_time_s",
                *columns,
            ],
        )
        reps = pd.DataFrame(
            [
                {"insertion_seed": s, "run_id": d.name, **analysed(d, r)}
                for s, (d, r) in zip(seeds, done[len(specs) :], strict=True)
            ],
            columns=["insertion_seed", "run_id", "status", "reason", "wall_time_s", *columns],
        )
        summary = summarise_columns(columns, rig.metrics_units, table, reps, {})
        failed = int((table["status"] != "ok").sum() + (reps["status"] != "ok").sum())
        record = {
            "source": str(source.path),
            "target": "dosing_wheel",
            "kind": "prior predictive" if prior else "posterior predictive",
            "preset": preset,
            "speed_rpm": settings.speed_rpm,
            "time_s": settings.time_s,
            "sphere_radius_mm": settings.radius(rig.presets[preset]) * 1e3,
            "samples": len(points),
            "failed": failed,
            "median_point": {q.label: median[q.name] / q.display_factor for q in source.space},
            "replicate_seeds": seeds,
            "observables": summary,
        }
        written, ratio, _ = write_tables(directory, prior, table, reps, record)
        plot = directory / files["plot"]
        title = f"dosing wheel ({preset}) predicted from {source.name}"
        if points:
            plot_predict(
                finished(directory, prior=False),
                finished(directory, prior=True),
                PLOTTED,
                rig.metrics_units,
                {},
                plot,
                title=title,
            )
        else:  # the median's replicates alone
            ok = reps[reps["status"] == "ok"]
            group = [(f"seeds {', '.join(map(str, seeds))} at the median", ok, "tab:blue")]
            plot_groups(group, PLOTTED, rig.metrics_units, {}, plot, title=title)
        written.append(plot)
    return DosingPrediction(table, reps, record, written, failed, ratio)


#: the figures predictive.png shows: the paper's four findings and the dose itself
PLOTTED = [
    "bodies_out",
    "flow_peakiness_cv",
    "floor_covered_area_mm2",
    "bin_1_reduction_pct",
    "force_per_mass_H4_N_kg",
]


#: a difference between two powders' predictions counts when the permutation test's two-sided
#: p-value on the difference of their means is below this
ALPHA = 0.05


def is_prediction(directory: Path) -> bool:
    """A directory ``calib dosing predict`` wrote (its predictive.csv and predictive.json)."""
    d = Path(directory)
    return (d / names(False)["predictive"]).is_file() and (d / "predictive.json").is_file()


def _source_name(directory: Path) -> str:
    record = json.loads((Path(directory) / "predictive.json").read_text())
    source = Path(record.get("source", directory))
    return source.parent.name if source.suffix == ".toml" else source.name


def compare_predictions(
    dir_a: Path,
    dir_b: Path,
    out: Path,
    labels: tuple[str | None, str | None] = (None, None),
    *,
    n_resamples: int = 20000,
) -> pd.DataFrame:
    """Two powders' dosing predictions side by side, figure by figure: each one's median and
    90 % interval over its posterior samples, the deck's own scatter (its replicates' standard
    deviation), whether the two intervals overlap, and a permutation test of the difference of
    the means (two-sided, ``n_resamples`` relabellings drawn with seed 0; every relabelling, an
    exact test, when there are fewer: 12 870 for 8 samples against 8).
    ``differ`` is the test's verdict at ``ALPHA``.  Writes compare.csv and compare_predictive.png
    (both powders' samples per figure) to ``out``."""
    dirs = [Path(dir_a), Path(dir_b)]
    for d in dirs:
        if not is_prediction(d):
            raise CalibError(
                "not a dosing prediction (no predictive.csv and predictive.json): run calib "
                "dosing predict first",
                path=d,
            )
    records = [json.loads((d / "predictive.json").read_text()) for d in dirs]
    if records[0].get("preset") != records[1].get("preset"):
        raise CalibError(
            f"the predictions are of the {records[0].get('preset')} and the "
            f"{records[1].get('preset')} dosing presets: their figures are not comparable",
            path=dirs[1],
        )
    sizes = [r.get("sphere_radius_mm") for r in records]
    if None not in sizes and sizes[0] != sizes[1]:
        raise CalibError(
            f"the predictions are of spheres of {sizes[0]:g} and {sizes[1]:g} mm radius: their "
            "figures are not comparable",
            path=dirs[1],
        )
    la, lb = (label or _source_name(d) for label, d in zip(labels, dirs, strict=True))
    if la == lb:
        la, lb = f"{la} (a)", f"{lb} (b)"
    tables = [finished(d, prior=False) for d in dirs]
    reps = []
    for d in dirs:
        path = d / names(False)["replicates"]
        t = pd.read_csv(path) if path.is_file() else pd.DataFrame(columns=["status"])
        reps.append(t[t["status"] == "ok"])
    rows = []
    for name, unit in get_rig(DOSING).metrics_units.items():
        a, b = (t[name].to_numpy(dtype=float) if name in t else np.empty(0) for t in tables)
        a, b = a[np.isfinite(a)], b[np.isfinite(b)]
        row = {"metric": name, "unit": unit}
        for label, v, r in ((la, a, reps[0]), (lb, b, reps[1])):
            s_v = spread(v)
            row[f"{label} n"] = s_v["n"]
            for key in ("median", "low90", "high90"):
                row[f"{label} {key}"] = s_v.get(key, math.nan)
            runs = spread(r[name].to_numpy(dtype=float) if name in r else np.empty(0))
            row[f"{label} runs_std"] = runs.get("std", math.nan)
        if len(a) >= 2 and len(b) >= 2:
            row["overlap90"] = bool(
                row[f"{la} low90"] <= row[f"{lb} high90"]
                and row[f"{lb} low90"] <= row[f"{la} high90"]
            )
            if np.ptp(np.concatenate([a, b])) > 0:
                test = stats.permutation_test(
                    (a, b),
                    lambda x, y, axis: np.mean(x, axis=axis) - np.mean(y, axis=axis),
                    permutation_type="independent",
                    vectorized=True,
                    n_resamples=n_resamples,
                    alternative="two-sided",
                    rng=np.random.default_rng(0),
                )
                row["p_value"] = float(test.pvalue)
            else:
                row["p_value"] = 1.0  # every sample of both the same figure
            row["differ"] = bool(row["p_value"] < ALPHA)
        else:
            row["overlap90"], row["p_value"], row["differ"] = None, math.nan, None
        rows.append(row)
    table = pd.DataFrame(rows)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_csv(out / "compare.csv", table)
    plot_groups(
        [(la, tables[0], "tab:blue"), (lb, tables[1], "tab:red")],
        PLOTTED,
        get_rig(DOSING).metrics_units,
        {},
        out / "compare_predictive.png",
        title=f"dosing wheel ({records[0].get('preset')}): {la} and {lb}, posterior predictive",
    )
    return table
