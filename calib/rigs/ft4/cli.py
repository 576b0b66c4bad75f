"""``calib bfe``: Eq. 1 on a torque and force curve."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from ...cli.options import echo, exit_codes
from ...errors import CalibError
from .analysis import bfe_from_curve
from .measurement import _read_curve


def register(app: typer.Typer) -> None:
    app.command(epilog=exit_codes())(bfe)


def bfe(
    csv: Annotated[
        Path,
        typer.Argument(metavar="CSV", help="curve with columns height_mm, torque_mNm, force_N"),
    ],
    blade_diameter_mm: Annotated[
        float, typer.Option(metavar="MM", help="blade diameter (mm)")
    ] = 23.5,
    helix_angle_deg: Annotated[float, typer.Option(metavar="DEG", help="helix angle (deg)")] = -5.0,
) -> None:
    """Basic flowability energy of a torque and force curve, in mJ.

    Eq. 1 of the paper on a curve of height_mm, torque_mNm and force_N.  Prints the BFE; writes no
    file.
    """

    if not csv.is_file():
        raise CalibError("no such file", path=csv)
    if not blade_diameter_mm > 0:
        raise CalibError("must be positive", field="--blade-diameter-mm")
    if not 0 < abs(helix_angle_deg) < 90:
        raise CalibError("must be between -90 and 90 deg and not zero", field="--helix-angle-deg")
    curve = _read_curve(csv, "curve")
    energy = bfe_from_curve(curve, blade_diameter_mm * 1e-3, math.radians(helix_angle_deg))
    echo(
        f"BFE = {energy * 1e3:.4f} mJ  ({len(curve)} samples, {curve['height_mm'].min():.2f} to "
        f"{curve['height_mm'].max():.2f} mm, blade {blade_diameter_mm:g} mm, "
        f"helix {helix_angle_deg:g} deg)"
    )
