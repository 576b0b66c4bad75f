"""``calib cg``: coarse-grained continuum fields from dumps."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer
from typer.core import TyperCommand

from ..errors import CalibError
from ..fields.command import coarse_grain_files
from .options import echo, exit_codes


class _Command(TyperCommand):
    """A command whose DUMP argument shows as DUMP... in the help, not as DUMP <list[Path]>."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for param in self.params:
            if param.name == "dumps":
                param.display_type = lambda ctx: "..."


def register(app: typer.Typer) -> None:
    app.command("cg", cls=_Command, epilog=exit_codes())(coarse_grain)


def coarse_grain(
    dumps: Annotated[
        list[Path],
        typer.Argument(
            metavar="DUMP",
            help="LIGGGHTS particle dumps (dump custom; .gz too), one or more, in time order",
        ),
    ],
    out: Annotated[Path, typer.Option("-o", "--out", metavar="FILE", help="HDF5 file to write")],
    contacts: Annotated[
        list[Path] | None,
        typer.Option(
            "--contacts",
            metavar="FILE",
            help="contact dumps (dump local of compute pair/gran/local); repeatable",
        ),
    ] = None,
    spacing_mm: Annotated[
        float | None, typer.Option("--spacing-mm", metavar="MM", help="grid spacing (mm)")
    ] = None,
    cells: Annotated[
        tuple[int, int, int] | None,
        typer.Option("--cells", metavar="NX NY NZ", help="cell counts along x, y and z"),
    ] = None,
    width_factor: Annotated[
        float, typer.Option(metavar="K", help="kernel width w = K x mean particle radius")
    ] = 3.0,
    average: Annotated[
        bool, typer.Option("--average", help="also write the time average over all frames")
    ] = False,
    vtk: Annotated[
        Path | None,
        typer.Option("--vtk", metavar="DIR", help="directory for VTK rectilinear grids (.vtr)"),
    ] = None,
    plots: Annotated[
        Path | None, typer.Option("--plots", metavar="DIR", help="directory for PNG slices")
    ] = None,
    contact_mode: Annotated[
        Literal["line", "point"],
        typer.Option(help="line (Eq. 2, weighted along the branch) or point (faster)"),
    ] = "line",
) -> None:
    """Coarse-grain LIGGGHTS dumps into continuum fields on a grid.

    Density, velocity and, with --contacts, stress (the paper's Eqs. 2-6).  Writes the HDF5 file
    --out and, when asked, VTK grids to --vtk and PNG slices to --plots.  A dosing run
    (calib dosing run) writes what it reads: calib cg RUN_DIR/particles.dump --contacts
    RUN_DIR/contacts_pp.dump --contacts RUN_DIR/contacts_pw.dump -o fields.h5.
    """

    if (spacing_mm is None) == (cells is None):
        raise CalibError(
            "give exactly one of --spacing-mm or --cells", field="--spacing-mm/--cells"
        )
    if spacing_mm is not None and not spacing_mm > 0:
        raise CalibError("must be positive", field="--spacing-mm")
    if contact_mode not in ("line", "point"):
        raise CalibError("must be line or point", field="--contact-mode")
    for path in [*dumps, *(contacts or [])]:
        if not path.is_file():
            raise CalibError("no such dump file", path=path)
    summary = coarse_grain_files(
        list(dumps),
        list(contacts) if contacts else None,
        spacing=None if spacing_mm is None else spacing_mm * 1e-3,
        cells=tuple(cells) if cells else None,
        width_factor=width_factor,
        average=average,
        out=out,
        vtk_dir=vtk,
        plots_dir=plots,
        contact_mode=contact_mode,
    )
    shape = "x".join(str(n) for n in summary["grid_shape"])
    echo(
        f"wrote {out}: {summary['frames']} frame(s) on a {shape} grid, spacing "
        + " x ".join(f"{s * 1e3:.3g}" for s in summary["spacing_m"])
        + " mm"
    )
    if summary["mass_total_kg"]:
        kept = (
            summary["mass_in_grid_kg"][-1] / summary["mass_total_kg"][-1]
            if summary["mass_total_kg"][-1]
            else float("nan")
        )
        echo(
            f"mass in the grid / particle mass (last frame): {kept:.6f}; "
            f"particles outside the box (max): {summary['particles_outside_max']}"
        )
    if contacts:
        echo(f"contacts used: {summary['contacts_used']}")
