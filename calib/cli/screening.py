"""``calib run plackett-burman``: the screening study."""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path
from typing import Annotated, Literal

import typer

from ..config.experiment import load_experiment
from ..errors import CalibError
from ..runs.liggghts import find_liggghts
from ..study.screening import run_plackett_burman
from .options import (
    BackendOpt,
    ClusterConfigOpt,
    ClusterOpt,
    LiggghtsOpt,
    NoProgressOpt,
    RetryOpt,
    SchedulerOpt,
    WorkspaceOpt,
    echo,
    exit_codes,
    open_backend,
    workspace_of,
)

run_app = typer.Typer(
    no_args_is_help=True, rich_markup_mode=None, help="Designed studies (many runs)."
)


def register(app: typer.Typer) -> None:
    run_app.command(
        "plackett-burman",
        epilog=exit_codes(
            failed="some runs failed: the rest are recorded, and the model and first estimate are "
            "fitted to the finished runs and written all the same"
        ),
    )(plackett_burman)
    app.add_typer(run_app, name="run")


def plackett_burman(
    experiment_dir: Annotated[
        Path,
        typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)"),
    ],
    workspace: WorkspaceOpt = None,
    jobs: Annotated[
        int | None,
        typer.Option(metavar="N", help="LIGGGHTS processes at once (default: the number of cores)"),
    ] = None,
    mpi: Annotated[int, typer.Option(metavar="N", help="MPI ranks per run (through mpirun)")] = 1,
    timeout: Annotated[
        float | None,
        typer.Option(
            metavar="SECONDS", help="time-out per run (s; default: the experiment's timeout_s)"
        ),
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="write the design and the rendered decks only")
    ] = False,
    preset: Annotated[
        Literal["tiny", "quick", "paper"] | None,
        typer.Option(help="particle size and bed of the deck (default: the experiment's)"),
    ] = None,
    liggghts: LiggghtsOpt = None,
    templates: Annotated[
        Path | None, typer.Option(metavar="DIR", help="user template directory")
    ] = None,
    no_progress: NoProgressOpt = False,
    retry_failed: RetryOpt = False,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """The 12-row Plackett-Burman screening study, its linear response model and first estimates.

    Writes to WORKSPACE: design.csv (the design, one row per corner), a run directory per
    simulation under runs/, responses.csv, effects.csv, effects.png, main_effects.png and, with
    measured data in the experiment, estimate.toml.  With few parameters two rows of the design can
    be the same simulation: it runs once and is counted once.  A corner whose run failed is left
    out of the fit (it is a run failure, so the exit code is 1): the effects of the others remain
    usable, but look at the failed run before trusting the corners near it.
    """

    exp = load_experiment(experiment_dir)
    if mpi < 1:
        raise CalibError("must be at least 1", field="--mpi")
    binary = None if dry_run else find_liggghts(liggghts)
    ws = workspace_of(workspace, exp.name)
    opened = (
        nullcontext()
        if dry_run
        else open_backend(backend_kind, jobs, scheduler, cluster, cluster_config, ws)
    )
    with opened as backend:
        echo(
            f"calib run plackett-burman: {exp.name}, {len(exp.space)} parameters, "
            f"preset {preset or exp.preset}, "
            f"workspace {ws}" + ("" if dry_run else f", {backend.jobs} job(s) at once")
        )
        study = run_plackett_burman(
            exp,
            ws,
            binary=binary,
            backend=backend,
            timeout_s=timeout,
            mpi=mpi,
            dry_run=dry_run,
            preset=preset,
            template_dir=templates,
            progress=not no_progress,
            retry_failed=retry_failed,
        )
    _print_study(study, exp)
    if study.report is not None and study.report.tally.failed:
        raise typer.Exit(1)


def _print_study(study, exp) -> None:
    root = study.workspace
    echo(f"design          {root / 'design.csv'} ({len(study.design)} rows)")
    if study.report is not None:
        r = study.report
        echo(
            f"runs            {r.tally} ({r.executed} run now, {r.reused} reused from earlier; "
            "rows that are the same simulation count once)"
        )
        if r.failed:
            echo("failed runs:")
            for run_dir, reason in r.failed:
                echo(f"  {run_dir.name}  {reason}")
    if study.responses is not None:
        echo(f"responses       {root / 'responses.csv'}")
    if study.effects is not None:
        echo(
            f"effects         {root / 'effects.csv'}, {root / 'effects.png'}, "
            f"{root / 'main_effects.png'}"
        )
        top = study.effects[study.effects["rank"] == 1]
        for _, row in top.iterrows():
            echo(
                f"  {row['response']:<24} most sensitive to {row['parameter']} "
                f"(effect {row['effect']:+.4g}, R2 {row['r2']:.3f})"
            )
    if study.estimate is not None:
        est = study.estimate
        echo(f"first estimate  {root / 'estimate.toml'}")
        for name, value in est.values.items():
            par = exp.space[name]
            echo(f"  {name:<28} {value / par.display_factor:.4g} {par.display_unit or par.unit}")
    for note in study.notes:
        echo(f"note: {note}")
