"""``calib contact``: one contact pressed, unloaded and pulled off in LIGGGHTS, over the closed
form."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from ...cli.options import exit_codes
from ...errors import CalibError
from ...material.contact import PAIRS
from ...runs.liggghts import find_liggghts
from ...study.calibrated import material_source
from ..presets import sphere_radius
from .rig import run_contact
from .run import DEFAULT_RADIUS


def register(app: typer.Typer) -> None:
    app.command("contact", epilog=exit_codes(failed="the LIGGGHTS run failed"))(contact_command)


def contact_command(
    experiment_or_material: Annotated[
        Path,
        typer.Argument(
            metavar="EXPERIMENT_OR_TOML",
            help=(
                "an experiment directory (its material at the centre of its box) or "
                "a calibrated.toml"
            ),
        ),
    ],
    pair: Annotated[
        Literal["sphere-sphere", "sphere-wall"],
        typer.Option(
            "--pair",
            help=(
                "sphere-sphere (two spheres of the particle radius) or sphere-wall "
                "(a sphere on a plane wall)"
            ),
        ),
    ] = "sphere-sphere",
    peak_force_mn: Annotated[
        float | None,
        typer.Option(
            "--peak-force-mn",
            metavar="MN",
            help=(
                "first-loading force at the turning point (mN; default: the force at an overlap of "
                "2 % of the radius)"
            ),
        ),
    ] = None,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            metavar="DIR",
            help="output directory (deck, LIGGGHTS files, contact.csv, contact.png)",
        ),
    ] = Path("calib-runs/contact"),
    liggghts: Annotated[
        Path | None,
        typer.Option(
            "--liggghts",
            metavar="PATH",
            help="LIGGGHTS binary (else $CALIB_LIGGGHTS, else liggghts on PATH)",
        ),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            metavar="NAME=VALUE",
            help=(
                "NAME=VALUE: a parameter in the experiment's unit, any other material property in "
                "SI (repeatable)"
            ),
        ),
    ] = None,
    radius_mm: Annotated[
        float | None,
        typer.Option(
            "--radius-mm",
            metavar="MM",
            help="sphere radius (mm; default: the preset's sphere radius)",
        ),
    ] = None,
) -> None:
    """Press one sphere onto another (or onto a wall), unload and pull off.

    Compares LIGGGHTS's force with calib's closed form.  Writes to --out: the deck, LIGGGHTS's
    files, contact.csv and contact.png.
    """
    if pair not in PAIRS:
        raise CalibError(f"must be one of {', '.join(PAIRS)}, got {pair!r}", field="--pair")
    if peak_force_mn is not None and not peak_force_mn > 0:
        raise CalibError(
            f"must be a positive force in mN, got {peak_force_mn:g}", field="--peak-force-mn"
        )
    if radius_mm is not None and not radius_mm > 0:
        raise CalibError(f"must be a positive length in mm, got {radius_mm:g}", field="--radius-mm")
    source = material_source(experiment_or_material, set_)
    material = source.material
    radius = sphere_radius(source.preset) if source.preset is not None else DEFAULT_RADIUS
    binary = find_liggghts(liggghts)
    result = run_contact(
        material,
        pair=pair,
        peak_force_N=None if peak_force_mn is None else peak_force_mn * 1e-3,
        out_dir=out,
        binary=binary,
        radius_m=radius if radius_mm is None else radius_mm * 1e-3,
    )
    typer.echo(
        f"{material.model}, {pair}, R = {result['sphere_radius_mm']:g} mm: "
        f"peak {result['peak_force_mN']:.4g} mN at an overlap of {result['delta_max_um']:.4g} um"
    )
    typer.echo(
        f"time step {result['timestep_s']:g} s (calib's rule, limited by {result['limited_by']}; "
        "the motion is prescribed, so it only sets the resolution), "
        f"speed {result['speed_mm_s']:.3g} mm/s, damping at the peak "
        f"{result['damping_at_peak_mN']:.3g} mN (in the closed form)"
    )
    if result["status"] != "ok":
        typer.echo(f"LIGGGHTS run failed: {result['reason']} (files in {out})")
        raise typer.Exit(1)
    typer.echo(
        f"max |LIGGGHTS - closed form| = {result['max_deviation_pct']:.3g} % of the peak force "
        f"(at {result['worst_overlap_um']:.4g} um, {result['worst_branch']} branch)"
    )
    typer.echo(f"wrote {result['csv']} and {result['png']}")
