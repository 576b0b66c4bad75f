"""What every module of the command line shares: the common options, the workspace's default, and
plain output.  (A rig's ``cli`` module adds its own commands with these.)"""

from __future__ import annotations

import math
from contextlib import closing
from pathlib import Path
from typing import Annotated, Literal

import typer

from ..runner.backends import Backend, make_backend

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


def open_backend(
    kind: str,
    jobs: int | None,
    scheduler: str | None,
    cluster: str | None,
    cluster_config: Path | None,
    workspace: Path,
) -> closing[Backend]:
    """The backend that ``--backend``, ``--jobs``, ``--scheduler``, ``--cluster`` and
    ``--cluster-config`` ask for, closed when its ``with`` block ends (an error or Ctrl-C
    included), so that no command leaves a pool or a cluster's jobs behind."""
    return closing(
        make_backend(
            kind,
            jobs=jobs,
            scheduler=scheduler,
            cluster=cluster,
            cluster_config=cluster_config,
            workspace=workspace,
        )
    )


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
NoProgressOpt = Annotated[bool, typer.Option("--no-progress", help="no progress display")]
TimeoutOpt = Annotated[
    float | None, typer.Option("--timeout", metavar="SECONDS", help="time-out per run (s)")
]


def workspace_of(ws: Path | None, name: str) -> Path:
    """The ``--workspace`` given, else ``calib-runs/<experiment name>``."""
    return ws if ws is not None else Path("calib-runs") / name


def echo(text: str = "") -> None:
    typer.echo(text)


RUNS_FAILED = "some runs failed (the rest are recorded)"


def exit_codes(*, failed: str | None = None, budget: str | None = None) -> str:
    """The exit-code paragraph of a command's help (its epilog): 0, 2 and 128+N for every command,
    1 (``failed``: when) and 3 (``budget``: when) for the commands that return them."""
    codes = ["0 done"]
    if failed:
        codes.append(f"1 {failed}")
    codes.append("2 bad input (one line names the file or option and what is wrong)")
    if budget:
        codes.append(f"3 {budget}")
    codes.append("128+N interrupted by signal N (130: Ctrl-C, 143: SIGTERM)")
    return "Exit codes: " + "; ".join(codes) + "."


def predictive_line(name: str, e: dict) -> str:
    """One observable of a prediction (``calib predict``, ``calib dosing predict``): its median
    and 90 % interval, the runs' share of the spread and the measured value, with units."""
    s = e["predictive"]
    u = "" if e["unit"] in ("", "-") else f" {e['unit']}"  # none for a count or a ratio
    if not s.get("n"):
        if e["runs"]["replicates"]:
            r = e["runs"]
            return f"  {name:<22} replicates' median {r['median']:.4g}{u}, std {r['std']:.3g}{u}"
        return f"  {name:<22} no finished sample"
    line = f"  {name:<22} median {s['median']:.4g}{u}, 90 % [{s['low90']:.4g}, {s['high90']:.4g}]"
    if math.isfinite(e["runs_share"]):
        line += (
            f"; runs' scatter {e['runs']['std']:.3g}{u} (std), "
            f"{e['runs_share'] * 100:.0f} % of the variance"
        )
    if "measured" in e:
        line += f"; measured {e['measured']:.4g}{u}"
    return line
