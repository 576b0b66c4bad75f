"""``calib bfe``: Eq. 1 on a torque and force curve."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from ...cli.options import echo, exit_codes
from ...errors import CalibError
from .analysis import bfe_from_curve, curve_header
from .measurement import _read_curve
from .spec import CURVE, plan_from_spec

# an FT4 export names no blade: the instrument's 25 mm vessel's blade is assumed
DEFAULT_BLADE_MM = 23.5
DEFAULT_HELIX_DEG = -5.0


def register(app: typer.Typer) -> None:
    app.command(epilog=exit_codes())(bfe)


def bfe(
    path: Annotated[
        Path,
        typer.Argument(
            metavar="CSV_OR_RUN_DIR",
            help=(
                "curve with columns height_mm, torque_mNm, force_N (an FT4 export, or a run's "
                f"{CURVE}), or an FT4 run directory"
            ),
        ),
    ],
    blade_diameter_mm: Annotated[
        float | None,
        typer.Option(
            metavar="MM",
            help=(
                f"blade diameter (mm; default: the one the run's {CURVE} names, else "
                f"{DEFAULT_BLADE_MM:g})"
            ),
        ),
    ] = None,
    helix_angle_deg: Annotated[
        float | None,
        typer.Option(
            metavar="DEG",
            help=f"helix angle (deg; default: the one the run's {CURVE} names, else "
            f"{DEFAULT_HELIX_DEG:g})",
        ),
    ] = None,
) -> None:
    """Basic flowability energy of a torque and force curve, in mJ.

    Eq. 1 of the paper on a curve of height_mm, torque_mNm and force_N.  calib's own ft4.csv names
    the blade it was simulated with (its comment lines blade_diameter_mm and helix_angle_deg); for
    a file that names none, the blade is assumed and said so.  Prints the BFE; writes no file.
    """

    csv = path / CURVE if path.is_dir() else path
    if path.is_dir() and not csv.is_file():
        raise CalibError(f"not an FT4 run directory (no {CURVE})", path=path)
    if not csv.is_file():
        raise CalibError("no such file", path=csv)
    if blade_diameter_mm is not None and not blade_diameter_mm > 0:
        raise CalibError("must be positive", field="--blade-diameter-mm")
    if helix_angle_deg is not None and not 0 < abs(helix_angle_deg) < 90:
        raise CalibError("must be between -90 and 90 deg and not zero", field="--helix-angle-deg")
    curve = _read_curve(csv, "curve")
    named = _blade_of(csv)
    assumed = [
        f"{label} {default:g} {unit}"
        for given, key, label, default, unit in (
            (blade_diameter_mm, "blade_diameter_mm", "blade diameter", DEFAULT_BLADE_MM, "mm"),
            (helix_angle_deg, "helix_angle_deg", "helix angle", DEFAULT_HELIX_DEG, "deg"),
        )
        if given is None and key not in named
    ]
    if assumed:
        echo(
            f"note: {csv.name} names no blade: assumed {' and '.join(assumed)} "
            "(change with --blade-diameter-mm, --helix-angle-deg)"
        )
    blade = blade_diameter_mm or named.get("blade_diameter_mm", DEFAULT_BLADE_MM)
    helix = helix_angle_deg or named.get("helix_angle_deg", DEFAULT_HELIX_DEG)
    energy = bfe_from_curve(curve, blade * 1e-3, math.radians(helix))
    echo(
        f"BFE = {energy * 1e3:.4f} mJ  ({len(curve)} samples, {curve['height_mm'].min():.2f} to "
        f"{curve['height_mm'].max():.2f} mm, blade {blade:g} mm, helix {helix:g} deg)"
    )


def _blade_of(csv: Path) -> dict[str, float]:
    """The blade a curve file names, else, for a run's ft4.csv beside its spec.json, the run's."""
    named = curve_header(csv)
    spec = csv.parent / "spec.json"
    if "blade_diameter_mm" in named or csv.name != CURVE or not spec.is_file():
        return named
    try:
        plan = plan_from_spec(json.loads(spec.read_text()))
    except Exception:  # not an FT4 run's spec: the curve alone decides
        return named
    return {
        "blade_diameter_mm": plan.blade.diameter * 1e3,
        "helix_angle_deg": math.degrees(plan.bfe_traverse.helix_angle),
    }
