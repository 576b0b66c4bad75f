"""``calib simulate``: one run of an experiment's rig."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from ..config.experiment import load_experiment
from ..runs.liggghts import find_liggghts
from ..study.simulate import simulate as run_one
from .options import (
    LiggghtsOpt,
    NoProgressOpt,
    WorkspaceOpt,
    echo,
    exit_codes,
    workspace_of,
)


def register(app: typer.Typer) -> None:
    app.command("simulate", epilog=exit_codes(failed="the run failed (result.json says why)"))(
        simulate
    )


def simulate(
    experiment_dir: Annotated[
        Path,
        typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)"),
    ],
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            metavar="NAME=VALUE",
            help="NAME=VALUE, in the unit the experiment uses for NAME; repeatable",
        ),
    ] = None,
    preset: Annotated[
        Literal["tiny", "quick", "paper"] | None,
        typer.Option(help="particle size and bed of the deck (default: the experiment's)"),
    ] = None,
    workspace: WorkspaceOpt = None,
    liggghts: LiggghtsOpt = None,
    timeout: Annotated[
        float | None, typer.Option(metavar="SECONDS", help="time-out of the run (s)")
    ] = None,
    mpi: Annotated[int, typer.Option(metavar="N", help="MPI ranks for the run")] = 1,
    templates: Annotated[
        Path | None,
        typer.Option(
            metavar="DIR", help="user template directory overriding the packaged templates"
        ),
    ] = None,
    force: Annotated[bool, typer.Option(help="re-run even when a finished result exists")] = False,
    no_progress: NoProgressOpt = False,
) -> None:
    """Render, run and parse one simulation of the experiment's rig.

    Writes the run directory WORKSPACE/runs/<run id>/: spec.json, the deck in.liggghts, LIGGGHTS's
    log.liggghts, the rig's outputs (FT4: ft4.csv, the torque and force curve) and result.json
    (FT4: BFE and bulk density).  A finished run is not run again (--force re-runs it).
    """

    exp = load_experiment(experiment_dir)
    overrides = exp.parse_set(set_ or [])
    values = exp.values_at(overrides)
    binary = find_liggghts(liggghts)
    ws = workspace_of(workspace, exp.name)
    echo(f"calib simulate: {exp.name}, preset {preset or exp.preset}, workspace {ws}")
    run_dir, result = run_one(
        exp,
        values,
        ws,
        binary,
        preset=preset,
        timeout_s=timeout,
        mpi=mpi,
        template_dir=templates,
        force=force,
        progress=not no_progress,
    )
    _print_result(run_dir, result, exp)
    if result.get("status") != "ok":
        raise typer.Exit(1)


def _print_result(run_dir: Path, r: dict, experiment) -> None:
    echo(f"run directory   {run_dir}")
    for line in experiment.measurements[0].rig.describe(r):
        echo(line)
    if r.get("status") == "ok":
        echo(f"wall time       {r.get('wall_time_s', float('nan')):.1f} s")
    else:
        echo(f"FAILED          {r.get('reason')}")
