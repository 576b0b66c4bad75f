"""``calib export`` and ``calib import``: a workspace's finished runs as one compact file
(``calib.runs.archive``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..runs.archive import export_workspace, import_archive
from ..runs.liggghts import build_id, find_liggghts
from .options import LiggghtsOpt, echo, exit_codes


def register(app: typer.Typer) -> None:
    app.command("export", epilog=exit_codes())(export_cmd)
    app.command("import", epilog=exit_codes())(import_cmd)


def export_cmd(
    workspace: Annotated[Path, typer.Argument(metavar="WORKSPACE", help="the workspace to export")],
    out: Annotated[Path, typer.Argument(metavar="FILE", help="the archive to write (.tar.gz)")],
) -> None:
    """A workspace's finished runs as one compact file, to share, archive or resume elsewhere.

    FILE (a gzip-compressed tar) holds each finished run's spec.json, result.json and CSV curves,
    and the workspace's own CSV, JSON and TOML files (history.csv, noise.json, calibrated.toml...):
    a few kB a run.  Dumps, logs and decks stay behind.  `calib import FILE WORKSPACE` adds them to
    another workspace, where every command reuses them.
    """
    runs, size = export_workspace(workspace, out)
    echo(f"exported        {runs} finished runs of {workspace} to {out} ({size / 1024:.1f} kB)")


def import_cmd(
    file: Annotated[Path, typer.Argument(metavar="FILE", help="an archive of calib export")],
    workspace: Annotated[Path, typer.Argument(metavar="WORKSPACE", help="the workspace to add to")],
    liggghts: LiggghtsOpt = None,
) -> None:
    """Add an archive's runs to a workspace, where every command then reuses them.

    Every run is checked before any is written: its directory must be named by its spec's run id,
    and it must have run with this machine's LIGGGHTS build (else one line, exit 2, nothing
    written).  A run the workspace holds finished is kept; the archive's workspace files are
    written where the workspace lacks them.
    """
    build = build_id(find_liggghts(liggghts))
    report = import_archive(file, workspace, build)
    echo(
        f"imported        {len(report.added)} runs into {workspace}"
        + (f", {len(report.kept)} already there and kept" if report.kept else "")
    )
    if report.files:
        echo(f"  files         {', '.join(report.files)}")
    if report.skipped_files:
        echo(f"  kept its own  {', '.join(report.skipped_files)}")
