"""``calib dosing run | analyse | compare``: the dosing wheel with a (calibrated) powder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

import pandas as pd
import typer

from ...cli.options import (
    RUNS_FAILED,
    BackendOpt,
    ClusterConfigOpt,
    ClusterOpt,
    JobsOpt,
    LiggghtsOpt,
    NoProgressOpt,
    SchedulerOpt,
    TimeoutOpt,
    WorkspaceOpt,
    echo,
    exit_codes,
    open_backend,
    predictive_line,
    workspace_of,
)
from ...config.experiment import load_experiment
from ...errors import CalibError
from ...material.particles import MAX_SEED, check_seed
from ...runs.liggghts import find_liggghts
from ...study.calibrated import material_source
from ...study.dosing import (
    PLOTTED,
    compare_predictions,
    is_prediction,
    predict_dosing,
    run_dosing,
)
from .run import analyse_run, compare_runs

SpeedOpt = Annotated[
    float | None, typer.Option(metavar="RPM", help="wheel speed (rpm; default: the preset's)")
]
DosingTimeOpt = Annotated[
    float | None,
    typer.Option(metavar="SECONDS", help="physical time of dosing (s; default: the preset's)"),
]
DosingPresetOpt = Annotated[
    Literal["tiny", "quick", "paper"], typer.Option(help="size of the dosing deck")
]
SphereRadiusOpt = Annotated[
    float | None,
    typer.Option(
        "--sphere-radius-mm",
        metavar="MM",
        help="each sphere's radius (mm; default: the preset's, tiny 1, quick 0.7); the wheel "
        "stays the preset's and the bodies keep its powder volume. 1 is the calibration rigs' "
        "size at tiny and quick",
    ),
]
CalibrationRadiusOpt = Annotated[
    float | None,
    typer.Option(
        "--sphere-radius-mm",
        metavar="MM",
        help="each sphere's radius (mm; default: the calibration's, 1 at tiny and quick, which "
        "the calibrated parameters hold for); the wheel stays the preset's and the bodies keep "
        "its powder volume",
    ),
]


dosing_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=None,
    help="The dosing-wheel deck with a (calibrated) powder, and its analyses.",
)


def check_speed_and_time(
    speed_rpm: float | None, time_s: float | None, sphere_radius_mm: float | None = None
) -> float | None:
    """``--speed-rpm``, ``--time-s`` and ``--sphere-radius-mm``: positive when given (the
    radius within 0.01-10 mm).  Returns the radius in m, None when not given."""
    for value, option in ((speed_rpm, "--speed-rpm"), (time_s, "--time-s")):
        if value is not None and not value > 0:
            raise CalibError("must be positive", field=option)
    if sphere_radius_mm is None:
        return None
    if not 0.01 <= sphere_radius_mm <= 10:
        raise CalibError(
            f"must be in [0.01, 10] mm, got {sphere_radius_mm:g}", field="--sphere-radius-mm"
        )
    return sphere_radius_mm * 1e-3


def register(app: typer.Typer) -> None:
    app.add_typer(dosing_app, name="dosing")


@dosing_app.command("run", epilog=exit_codes(failed=RUNS_FAILED))
def dosing_run(
    experiment_dir: Annotated[
        Path | None,
        typer.Argument(metavar="EXPERIMENT", help="an experiment directory whose material to use"),
    ] = None,
    material: Annotated[
        Path | None,
        typer.Option(
            "--material", metavar="FILE", help="calibrated.toml (contact_model and [material])"
        ),
    ] = None,
    speed_rpm: SpeedOpt = None,
    time_s: DosingTimeOpt = None,
    preset: DosingPresetOpt = "tiny",
    sphere_radius_mm: SphereRadiusOpt = None,
    workspace: Annotated[Path, typer.Option(metavar="DIR", help="workspace directory")] = Path(
        "calib-runs/dosing"
    ),
    liggghts: LiggghtsOpt = None,
    timeout: Annotated[
        float | None, typer.Option(metavar="SECONDS", help="time-out of the run (s)")
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            metavar="N",
            help="insertion seed (default: the experiment's, else 1); "
            "runs that differ only in it are replicates",
        ),
    ] = None,
    replicates: Annotated[
        int,
        typer.Option(
            metavar="N",
            help="runs with the insertion seeds SEED, SEED+1, ... "
            "(replicates: their scatter is the deck's own)",
        ),
    ] = 1,
    jobs: Annotated[
        int | None,
        typer.Option(metavar="N", help="LIGGGHTS processes at once (default: the number of cores)"),
    ] = None,
    force: Annotated[bool, typer.Option(help="re-run even when a finished result exists")] = False,
    no_progress: NoProgressOpt = False,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """Run the dosing wheel with a powder.

    The deck: a hopper, the wheel with its dose units, a vibrating floor.  Writes a run directory
    per seed, WORKSPACE/runs/<run id>/: spec.json, in.liggghts, log.liggghts, result.json,
    dosing_raw.txt (masses and forces over time), particles.dump (every particle, dump custom: id
    type mol mass radius x y z vx vy vz fx fy fz, one frame per output interval), contacts_pp.dump
    and contacts_pw.dump (particle-particle and particle-wall contacts, dump local of compute
    pair/gran/local, the same frames) and final.dump.  Coarse-grain a run with calib cg
    RUN_DIR/particles.dump --contacts RUN_DIR/contacts_pp.dump -o fields.h5.
    """
    if (experiment_dir is None) == (material is None):
        raise CalibError(
            "give an EXPERIMENT_DIR or --material calibrated.toml (one of them)",
            field="EXPERIMENT_DIR/--material",
        )
    radius = check_speed_and_time(speed_rpm, time_s, sphere_radius_mm)
    if replicates < 1:
        raise CalibError(f"must be at least 1, got {replicates}", field="--replicates")
    if seed is not None:
        check_seed(seed, "--seed")
        if seed + replicates - 1 > MAX_SEED:
            raise CalibError(
                f"the last seed, {seed + replicates - 1}, is above {MAX_SEED}", field="--replicates"
            )
    binary = find_liggghts(liggghts)
    with open_backend(backend_kind, jobs, scheduler, cluster, cluster_config, workspace) as backend:
        runs = run_dosing(
            material_source(experiment_dir or material),
            speed_rpm=speed_rpm,
            time_s=time_s,
            sphere_radius=radius,
            preset=preset,
            workspace=workspace,
            binary=binary,
            timeout_s=timeout,
            force=force,
            seed=seed,
            replicates=replicates,
            backend=backend,
            progress=not no_progress,
        )
    shown = (
        ("status", "status", "{}", ""),
        ("reason", "reason", "{}", ""),
        ("mass_inserted_g", "mass inserted", "{:.4g}", " g"),
        ("mass_out_g", "mass out", "{:.4g}", " g"),
        ("mass_sink_g", "mass in the sink", "{:.4g}", " g"),
        ("mass_in_system_g", "mass in system", "{:.4g}", " g"),
        ("mass_balance_error", "mass balance error", "{:.2g}", " (relative)"),
        ("lost_particles", "lost particles", "{}", ""),
        ("wall_time_s", "wall time", "{:.1f}", " s"),
    )
    for run_dir, result in runs:
        echo(f"run directory       {run_dir}")
        echo(f"{'insertion seed':<20}{json_seed(run_dir)}")
        for key, label, fmt, unit in shown:
            if result.get(key) is not None:
                echo(f"{label:<20}{fmt.format(result[key])}{unit}")
    if any(result.get("status") != "ok" for _, result in runs):
        raise typer.Exit(1)


def json_seed(run_dir: Path) -> int:
    return int(json.loads((Path(run_dir) / "spec.json").read_text())["seed"])


@dosing_app.command("analyse", epilog=exit_codes())
def dosing_analyse(
    run_dir: Annotated[Path, typer.Argument(metavar="RUN_DIR", help="a dosing run directory")],
) -> None:
    """Mass per dose unit, mass flow rate, floor coverage and force profile of a dosing run.

    Writes CSV tables and PNG plots to RUN_DIR/analysis.
    """
    if not (run_dir / "result.json").is_file():
        raise CalibError("not a finished dosing run directory (no result.json)", path=run_dir)
    summary = analyse_run(run_dir)
    echo(f"analysis in {run_dir / 'analysis'}")
    for key, value in summary.items():
        if isinstance(value, (int, float, str)):
            echo(f"  {key:<32} {value:.4g}" if isinstance(value, float) else f"  {key:<32} {value}")
    bins = pd.read_csv(run_dir / "analysis" / "bin_reduction.csv")
    echo("  dose-unit bins (1 bottom .. 4 top at the start of discharge):")
    echo(f"  {'bin':>5} {'start g':>9} {'end g':>9} {'first pass %':>13} {'start to end %':>15}")
    for row in bins.itertuples():
        echo(
            f"  {row.bin:>5} {row.mass_start_g:>9.3f} {row.mass_end_g:>9.3f} "
            f"{row.reduction_rate_pct:>13.1f} {row.net_change_pct:>15.1f}"
        )


@dosing_app.command("compare", epilog=exit_codes())
def dosing_compare(
    run_a: Annotated[
        Path,
        typer.Argument(
            metavar="A", help="first dosing run directory, or a dosing prediction's directory"
        ),
    ],
    run_b: Annotated[
        Path, typer.Argument(metavar="B", help="second one, of the same kind as the first")
    ],
    out: Annotated[Path, typer.Option("--out", metavar="DIR", help="output directory")] = Path(
        "dosing-compare"
    ),
    label_a: Annotated[
        str | None,
        typer.Option(
            "--label-a",
            metavar="TEXT",
            help="name of the first powder (default: its run id, or its experiment's name)",
        ),
    ] = None,
    label_b: Annotated[
        str | None,
        typer.Option(
            "--label-b",
            metavar="TEXT",
            help="name of the second powder (default: its run id, or its experiment's name)",
        ),
    ] = None,
) -> None:
    """Two powders side by side: one table and overlaid plots.

    Of two run directories: their analyses in one table (compare.csv) and overlaid plots.  Of two
    directories calib dosing predict wrote (WORKSPACE/predict/dosing_<preset>): per figure, each
    powder's median and 90 % interval over its posterior samples and its deck's own scatter,
    whether the intervals overlap, and a permutation test of the difference (p-value; differ at
    p < 0.05), in compare.csv and compare_predictive.png.  Written to --out.
    """
    predictions = [is_prediction(d) for d in (run_a, run_b)]
    if any(predictions):
        if not all(predictions):
            bad = run_b if predictions[0] else run_a
            raise CalibError(
                "is not a dosing prediction, the other is: compare two predictions or two runs",
                path=bad,
            )
        table = compare_predictions(run_a, run_b, out, (label_a, label_b))
        la, lb = (c[: -len(" median")] for c in table.columns if c.endswith(" median"))

        def band(r, label: str) -> str:
            lo, hi = r[label + " low90"], r[label + " high90"]
            return f"{r[label + ' median']:.4g} [{lo:.4g}, {hi:.4g}]"

        def yes(v) -> str:
            return "-" if v is None else ("yes" if v else "no")

        records = table.to_dict("records")
        heads = [f"{la}: median [90 %]", f"{lb}: median [90 %]"]
        wa, wb = (
            max(len(h), *(len(band(r, x)) for r in records)) + 2
            for h, x in zip(heads, (la, lb), strict=True)
        )
        echo(
            f"{'figure':<24}{'unit':<6}{heads[0]:<{wa}}{heads[1]:<{wb}}{'overlap':<9}{'p':<9}differ"
        )
        for r in records:
            echo(
                f"{r['metric']:<24}{r['unit']:<6}{band(r, la):<{wa}}{band(r, lb):<{wb}}"
                f"{yes(r['overlap90']):<9}{r['p_value']:<9.3g}{yes(r['differ'])}"
            )
        echo(f"written to {out}")
        return
    for d in (run_a, run_b):
        if not (d / "result.json").is_file():
            raise CalibError(
                "not a finished dosing run directory (no result.json) nor a dosing prediction",
                path=d,
            )
    table = compare_runs(run_a, run_b, out, (label_a, label_b))
    echo(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    echo(f"written to {out}")


@dosing_app.command(
    "predict", epilog=exit_codes(failed="fewer than two samples (or replicates) finished")
)
def dosing_predict(
    experiment_dir: Annotated[
        Path,
        typer.Argument(
            metavar="EXPERIMENT",
            help="the calibrated experiment (its workspace holds posterior.csv)",
        ),
    ],
    samples: Annotated[
        int,
        typer.Option(
            metavar="N", help="points drawn from the posterior (or the box); 0: replicates only"
        ),
    ] = 8,
    replicates: Annotated[
        int,
        typer.Option(
            metavar="K",
            help="insertion seeds at the posterior median, for the deck's own scatter (0: none)",
        ),
    ] = 2,
    prior: Annotated[
        bool,
        typer.Option(
            "--prior", help="the prior predictive: N points uniform in the calibration's box"
        ),
    ] = False,
    seed: Annotated[int, typer.Option(metavar="N", help="seed of the draw")] = 0,
    preset: DosingPresetOpt = "tiny",
    sphere_radius_mm: CalibrationRadiusOpt = None,
    speed_rpm: SpeedOpt = None,
    time_s: DosingTimeOpt = None,
    workspace: WorkspaceOpt = None,
    jobs: JobsOpt = None,
    timeout: TimeoutOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: NoProgressOpt = False,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """The dosing wheel with a calibrated powder at N points of its posterior.

    Each point's material is the calibrated experiment's with the point's parameters; each run
    is analysed as calib dosing analyse does.  Writes to WORKSPACE/predict/dosing_<preset>/
    (dosing_<preset>_r<R>mm with --sphere-radius-mm R): predictive.csv (a row per point: its
    parameters, bodies dosed, flow rate and its CV, floor area, each dose unit's first-pass
    change, the force per mass by layer), replicates.csv (K insertion seeds at the posterior
    median: the deck's own scatter), predictive.json (per figure: median, 90 % interval, the
    runs' and the parameters' shares) and predictive.png; with --prior the same files named
    prior_*.  Compare two powders' predictions with calib
    dosing compare DIR_A DIR_B.
    """
    radius = check_speed_and_time(speed_rpm, time_s, sphere_radius_mm)
    source = load_experiment(experiment_dir)
    ws = workspace_of(workspace, source.name)
    binary = find_liggghts(liggghts)
    kind = "prior predictive" if prior else "posterior predictive"
    echo(
        f"calib dosing predict: {source.name}, {kind}, {samples} samples and {replicates} "
        f"replicates, dosing preset {preset}, workspace {ws}"
    )
    with open_backend(backend_kind, jobs, scheduler, cluster, cluster_config, ws) as backend:
        result = predict_dosing(
            source,
            ws,
            samples=samples,
            replicates=replicates,
            binary=binary,
            seed=seed,
            prior=prior,
            preset=preset,
            speed_rpm=speed_rpm,
            time_s=time_s,
            sphere_radius=radius,
            backend=backend,
            timeout_s=timeout,
            progress=not no_progress,
        )
    for label, table in (("samples", result.table), ("replicates", result.replicates)):
        if not len(table):
            continue
        bad = table[table["status"] != "ok"]
        echo(
            f"{label:<16}{len(table) - len(bad)} ok, {len(bad)} failed"
            + "".join(f"\n  {r.run_id}: {r.reason}" for r in bad.itertuples())
        )
    for name in PLOTTED:
        echo(predictive_line(name, result.record["observables"][name]))
    if result.ratio:
        echo(
            "width ratio     the posterior predictive's 90 % width over the prior predictive's: "
            + ", ".join(f"{n} {result.ratio[n]:.2f}" for n in PLOTTED if n in result.ratio)
        )
    echo(f"sphere radius   {result.record['sphere_radius_mm']:g} mm")
    echo(f"written         {', '.join(str(w) for w in result.written)}")
    ok = max(
        int((result.table["status"] == "ok").sum()) if len(result.table) else 0,
        int((result.replicates["status"] == "ok").sum()) if len(result.replicates) else 0,
    )
    if ok < 2:
        raise typer.Exit(1)
