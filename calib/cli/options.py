"""What every module of the command line shares: the common options, the workspace's default, and
plain output.  (A rig's ``cli`` module adds its own commands with these.)"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

LiggghtsOpt = Annotated[
    Path | None,
    typer.Option(
        "--liggghts",
        metavar="PATH",
        help="LIGGGHTS binary (else $CALIB_LIGGGHTS, else liggghts on PATH)",
    ),
]
BackendOpt = Annotated[
    Literal["local", "dask"], typer.Option("--backend", help="local (processes here) or dask")
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        metavar="ADDRESS",
        help="address of a running Dask scheduler (with --backend dask)",
    ),
]
ClusterOpt = Annotated[
    Literal["slurm", "pbs"] | None,
    typer.Option(
        "--cluster", help="slurm or pbs: start workers through dask-jobqueue (with --backend dask)"
    ),
]
ClusterConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--cluster-config",
        metavar="FILE",
        help="TOML file with a [cluster.slurm] / [cluster.pbs] section",
    ),
]
RetryOpt = Annotated[
    bool,
    typer.Option(
        "--retry-failed",
        help="run the failed runs once more (after a fix, or with a longer --timeout); "
        "otherwise a failed run is a result and is not run again",
    ),
]
WorkspaceOpt = Annotated[
    Path | None,
    typer.Option(
        "--workspace",
        metavar="DIR",
        help="workspace directory (default: calib-runs/<experiment name>)",
    ),
]
JobsOpt = Annotated[
    int | None,
    typer.Option("--jobs", metavar="N", help="runs at once (default: the number of cores)"),
]
TimeoutOpt = Annotated[
    float | None, typer.Option("--timeout", metavar="SECONDS", help="time-out per run (s)")
]


def workspace_of(ws: Path | None, name: str) -> Path:
    """The ``--workspace`` given, else ``calib-runs/<experiment name>``."""
    return ws if ws is not None else Path("calib-runs") / name


def echo(text: str = "") -> None:
    typer.echo(text)
