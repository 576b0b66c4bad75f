"""FT4 results: the basic flowability energy (Eq. 1), the curves, the poured bulk density.

Sign convention: the force and torque are those the powder exerts *against* the blade's motion,
so both are positive when they resist it.  The blade descends (the powder pushes it up: the
resisting force is +F_z on the blade) and turns counter-clockwise seen from above (the resisting
torque is -T_z about the blade's axis).

Eq. 1 of the paper, BFE = integral from H_min to H_max of (F + T / (r tan a)) dH, with r the
blade radius and a the helix angle (its magnitude): T / (r tan a) is the torque's work per unit
of descent, since the blade turns by dH / (r tan a) radians while descending dH.
The integral is the trapezoidal rule over the samples, ordered by height.

All functions take and return SI values; column names carry the units at the edges.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import CalibError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

CSV_COLUMNS = ("time_s", "height_mm", "torque_mNm", "force_N", "energy_mJ")
TORQUE_FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
TORQUE_PREFIX = "torque_mNm_at_"


def torque_key(fraction: float) -> str:
    """The response name of the torque at a fraction of the traverse: ``torque_mNm_at_50pct``."""
    return f"{TORQUE_PREFIX}{round(fraction * 100):d}pct"


def flow_energy_integrand(
    force: np.ndarray, torque: np.ndarray, radius: float, helix_angle: float
) -> np.ndarray:
    """F + T / (r tan a) (N), the energy per unit descent."""
    t = math.tan(abs(helix_angle))
    if t == 0:
        raise CalibError("the helix angle must not be zero", field="helix_angle_deg")
    return np.asarray(force, dtype=float) + np.asarray(torque, dtype=float) / (radius * t)


def bfe(
    height: np.ndarray, force: np.ndarray, torque: np.ndarray, radius: float, helix_angle: float
) -> float:
    """Eq. 1: the flow energy (J) over the traverse [min(height), max(height)]."""
    h = np.asarray(height, dtype=float)
    if h.size < 2:
        raise CalibError("at least two samples are needed to integrate the flow energy")
    f = flow_energy_integrand(force, torque, radius, helix_angle)
    order = np.argsort(h, kind="stable")
    return float(np.trapezoid(f[order], h[order]))


def cumulative_energy(
    height: np.ndarray, force: np.ndarray, torque: np.ndarray, radius: float, helix_angle: float
) -> np.ndarray:
    """Energy (J) spent from the first sample to each sample along the traverse (in sample
    order)."""
    h = np.asarray(height, dtype=float)
    f = flow_energy_integrand(force, torque, radius, helix_angle)
    dh = np.abs(np.diff(h))
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * dh)])


def read_columns(path: Path, n: int) -> np.ndarray:
    """The numeric rows of a LIGGGHTS text output with exactly ``n`` columns (comment lines, and a
    line cut short by a killed run, are skipped), as an array of shape (rows, n)."""
    rows = []
    for line in Path(path).read_text(errors="replace").splitlines():
        parts = line.split()
        if len(parts) != n or parts[0].startswith("#"):
            continue
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            continue
    return np.array(rows, dtype=float).reshape(-1, n)


def read_raw(path: Path) -> pd.DataFrame:
    """``ft4_raw.txt`` written by the deck's ``fix ave/time``: step, then the interval averages of
    time, blade height, force and torque (SI)."""
    cols = ["time_s", "blade_z_m", "fx_N", "fy_N", "fz_N", "tx_Nm", "ty_Nm", "tz_Nm"]
    return pd.DataFrame(read_columns(path, len(cols) + 1)[:, 1:], columns=cols)


def curve_from_raw(
    raw: pd.DataFrame, radius: float, helix_angle: float, direction: int = -1, sense: int = 1
) -> pd.DataFrame:
    """The ``ft4.csv`` table: time_s, height_mm (blade mid-plane above the floor), torque_mNm,
    force_N (both resisting positive) and the cumulative energy_mJ.

    ``direction`` is the blade's vertical sense (-1 descending, +1 rising) and ``sense`` its sense
    of rotation (+1 counter-clockwise seen from above): the resisting force is -direction F_z and
    the resisting torque -sense T_z, so that the energy is the work the blade does on the powder
    whichever way it moves."""
    height = raw["blade_z_m"].to_numpy()
    force = -direction * raw["fz_N"].to_numpy()
    torque = -sense * raw["tz_Nm"].to_numpy()
    energy = cumulative_energy(height, force, torque, radius, helix_angle)
    return pd.DataFrame(
        {
            "time_s": raw["time_s"].to_numpy(),
            "height_mm": height * 1e3,
            "torque_mNm": torque * 1e3,
            "force_N": force,
            "energy_mJ": energy * 1e3,
        }
    )


def write_curve(path: Path, curve: pd.DataFrame, blade_diameter: float, helix_angle: float) -> None:
    """``ft4.csv``: the curve, after comment lines naming the blade it was measured with
    (``# blade_diameter_mm = 19.5``, ``# helix_angle_deg = -5``), so that its BFE can be computed
    from the file alone.  Readers skip the comment lines (``pd.read_csv(path, comment="#")``)."""
    with open(path, "w") as fh:
        fh.write(f"# blade_diameter_mm = {blade_diameter * 1e3:.9g}\n")
        fh.write(f"# helix_angle_deg = {math.degrees(helix_angle):.9g}\n")
        curve.to_csv(fh, index=False, float_format="%.9g")


def curve_header(path: Path) -> dict[str, float]:
    """The ``# key = number`` lines at the top of a curve file (its blade, when calib wrote it)."""
    header: dict[str, float] = {}
    with open(path, errors="replace") as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            try:
                header.update(tomllib.loads(line[1:].strip()))
            except tomllib.TOMLDecodeError:  # a comment in words
                continue
    return {k: float(v) for k, v in header.items() if isinstance(v, (int, float))}


def bfe_from_curve(curve: pd.DataFrame, blade_diameter: float, helix_angle: float) -> float:
    """BFE (J) of a curve with columns height_mm, torque_mNm, force_N (simulated or exported)."""
    return bfe(
        curve["height_mm"].to_numpy() * 1e-3,
        curve["force_N"].to_numpy(),
        curve["torque_mNm"].to_numpy() * 1e-3,
        0.5 * blade_diameter,
        helix_angle,
    )


def torque_at_fractions(
    curve: pd.DataFrame,
    fractions=TORQUE_FRACTIONS,
    *,
    top: float | None = None,
    bottom: float | None = None,
    half_window: float = 0.05,
) -> dict[str, float]:
    """Torque (mN m) at fixed fractions of the traverse, 0 = top (start) and 1 = bottom (stop):
    the mean over the window f +- ``half_window`` of the traverse (the default tiles the traverse
    with the default fractions), so that one torque spike does not make the point.  A window with
    no sample takes the linear interpolation at its centre.

    ``top`` and ``bottom`` (mm) default to the curve's own extent; pass the deck's start and stop
    heights to compare curves of different lengths on the same axis.
    """
    h = curve["height_mm"].to_numpy(dtype=float)
    t = curve["torque_mNm"].to_numpy(dtype=float)
    hi = float(np.max(h)) if top is None else top
    lo = float(np.min(h)) if bottom is None else bottom
    span = hi - lo
    pos = (hi - h) / span if span > 0 else np.zeros_like(h)
    order = np.argsort(h)
    out = {}
    for f in fractions:
        inside = np.abs(pos - f) <= half_window + 1e-12
        if inside.any():
            value = float(np.mean(t[inside]))
        else:
            value = float(np.interp(hi - f * span, h[order], t[order]))
        out[torque_key(f)] = value
    return out


def below(bed: pd.DataFrame, height: float) -> pd.DataFrame:
    """The part of a whole bed that a split at ``height`` keeps: the bodies whose sphere centres all
    lie below it (what the deck's ``delete_atoms region above mol yes`` leaves)."""
    if len(bed) == 0:
        return bed
    if "mol" in bed.columns:
        top = bed.groupby("mol")["z"].transform("max")
        return bed[top < height]
    return bed[bed["z"] < height]


def bulk_density(split: pd.DataFrame, split_volume: float) -> tuple[float, int]:
    """Poured bulk density (kg/m3) = mass of the split bed / vessel volume, and the particle count.

    For bi-spheres every sphere of a body carries the body's mass (LIGGGHTS multisphere), so the
    mass is counted once per body (``mol``); plain spheres count one by one.
    """
    if len(split) == 0:
        return 0.0, 0
    if "mol" in split.columns:
        bodies = split.groupby("mol")["mass"].first()
        return float(bodies.sum()) / split_volume, int(len(bodies))
    return float(split["mass"].sum()) / split_volume, int(len(split))
