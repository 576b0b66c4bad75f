"""``calib cg``: coarse-grained continuum fields from dumps."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer
from typer.core import TyperCommand

from ..errors import CalibError
from ..fields.command import DEFAULT_MAX_BYTES, coarse_grain_files, format_size, parse_size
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
            help=(
                "contact dump (dump local of compute pair/gran/local); repeat for a dump "
                "continued in further files, in time order"
            ),
        ),
    ] = None,
    spacing_mm: Annotated[
        float | None,
        typer.Option(
            "--spacing-mm", metavar="MM", help="grid spacing (mm; default: the kernel width w)"
        ),
    ] = None,
    cells: Annotated[
        tuple[int, int, int] | None,
        typer.Option(
            "--cells",
            metavar="NX NY NZ",
            help="cell counts along x, y and z (instead of --spacing-mm)",
        ),
    ] = None,
    every: Annotated[int, typer.Option("--every", metavar="N", help="keep one frame in N")] = 1,
    max_size: Annotated[
        str,
        typer.Option(
            "--max-size",
            metavar="SIZE",
            help="refuse to write more than SIZE (e.g. 500MB, 20GB; before compression)",
        ),
    ] = format_size(DEFAULT_MAX_BYTES).replace(" ", ""),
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

    Density, velocity and, with --contacts, stress (the paper's Eqs. 2-6), on a grid over the
    particles' extent with a spacing of the kernel width w unless --spacing-mm or --cells say
    otherwise.  Writes the HDF5 file --out (float32, gzip-compressed; its directory is created)
    and, when asked, VTK grids to --vtk and PNG slices to --plots; the expected size is printed
    first, and above --max-size nothing is written.  A dosing run
    (calib dosing run) writes what it reads: calib cg RUN_DIR/particles.dump --contacts
    RUN_DIR/contacts_pp.dump -o fields.h5 (the particle-particle contacts give the contact stress;
    a second --contacts continues the first in time, it does not add the wall contacts of
    contacts_pw.dump).
    """

    if spacing_mm is not None and cells is not None:
        raise CalibError(
            "give at most one of --spacing-mm or --cells", field="--spacing-mm/--cells"
        )
    if spacing_mm is not None and not spacing_mm > 0:
        raise CalibError("must be positive", field="--spacing-mm")
    if cells is not None and min(cells) < 1:
        raise CalibError("must be positive integers", field="--cells")
    if every < 1:
        raise CalibError(f"must be at least 1, got {every}", field="--every")
    max_bytes = parse_size(max_size)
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
        every=every,
        max_bytes=max_bytes,
        announce=echo,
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
