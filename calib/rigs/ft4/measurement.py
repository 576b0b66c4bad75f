"""The FT4 rig's tables of an experiment file: ``[ft4]`` (the test's settings) and
``[measured]`` (the poured bulk density, the FT4 curve and its BFE), checked."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ... import checks as ck
from ...errors import CalibError
from ..base import PARTICLE_DOCS, load_settings_table
from .deck import FACES, PACKING_GUESS, FT4Settings

CURVE_COLUMNS = ("height_mm", "torque_mNm", "force_N")


SETTINGS_KEYS = {
    "vessel_bore_mm": ("vessel_bore", 1e-3),
    "tip_speed_mm_s": ("tip_speed", 1e-3),
    "helix_angle_deg": ("helix_angle_deg", 1.0),
    "particle_shape": ("particle_shape", None),
    "aspect_ratio": ("aspect_ratio", 1.0),
    "contact_model": ("contact_model", None),
    "fill_factor": ("fill_factor", 1.0),
    "settle_speed_mm_s": ("settle_speed", 1e-3),
    "start_clearance_mm": ("start_clearance", 1e-3),
    "stop_clearance_mm": ("stop_clearance", 1e-3),
    "descent_face": ("descent_face", None),
    "conditioning": ("conditioning", bool),
    "conditioning_tip_speed_mm_s": ("conditioning_tip_speed", 1e-3),
    "conditioning_helix_angle_deg": ("conditioning_helix_angle_deg", 1.0),
    "upward_traverse": ("upward_traverse", bool),
    "upward_tip_speed_mm_s": ("upward_tip_speed", 1e-3),
    "upward_helix_angle_deg": ("upward_helix_angle_deg", 1.0),
    "test_cycles": ("test_cycles", int),
    "flow_rate_speeds_mm_s": ("flow_rate_speeds", ("list", 1e-3)),
}
_SPEED = "[1, 1000]"
#: the reference's entry of each ``[ft4]`` key (docs/reference/experiment-file.md)
DOCS = {
    **PARTICLE_DOCS,
    "vessel_bore_mm": ck.KeyDoc("the FT4 vessel's bore", "mm", "25, 50"),
    "tip_speed_mm_s": ck.KeyDoc("the blade tip's speed on the test descent", "mm/s", "(0, 1000]"),
    "helix_angle_deg": ck.KeyDoc(
        "the blade's helix angle on the test descent (negative: descending)", "deg", "[-45, 0)"
    ),
    "fill_factor": ck.KeyDoc(
        f"the fill's height over the split height at a solid fraction of {PACKING_GUESS:g}",
        allowed="[1, 3]",
    ),
    "settle_speed_mm_s": ck.KeyDoc(
        "the rms particle speed under which the bed counts as settled", "mm/s"
    ),
    "start_clearance_mm": ck.KeyDoc(
        "the blade's lowest point above the bed's surface where the descent starts", "mm"
    ),
    "stop_clearance_mm": ck.KeyDoc(
        "the blade's lowest point above the floor where the descent stops",
        "mm",
        default="one particle length, at least 1 mm",
    ),
    "descent_face": ck.KeyDoc(
        "the face of the twisted blade that leads on the test descent", allowed=", ".join(FACES)
    ),
    "conditioning": ck.KeyDoc(
        "a conditioning cycle before the split and between test cycles (conditioned bulk density)"
    ),
    "conditioning_tip_speed_mm_s": ck.KeyDoc("the conditioning's tip speed", "mm/s", _SPEED),
    "conditioning_helix_angle_deg": ck.KeyDoc(
        "the conditioning's helix angle (its magnitude)", "deg", "[1, 45]"
    ),
    "upward_traverse": ck.KeyDoc(
        "the test cycle's upward traverse (specific energy); repeated cycles need it"
    ),
    "upward_tip_speed_mm_s": ck.KeyDoc(
        "the upward traverse's tip speed", "mm/s", _SPEED, default="tip_speed_mm_s"
    ),
    "upward_helix_angle_deg": ck.KeyDoc(
        "the upward traverse's helix angle (its magnitude)", "deg", "[1, 45]"
    ),
    "test_cycles": ck.KeyDoc(
        "test cycles at tip_speed_mm_s (the stability index from 2 on; needs upward_traverse)",
        allowed="[1, 20]",
    ),
    "flow_rate_speeds_mm_s": ck.KeyDoc(
        "further test cycles at these tip speeds (the flow rate index: the last one's energy over "
        "the first one's; needs upward_traverse)",
        "mm/s",
        f"two or more, each in {_SPEED}",
    ),
}


_MEASURED_KEYS = ("bulk_density_g_ml", "curve", "bfe_mJ", "source")
#: the FT4 cycle's measured numbers: (the setting that makes the deck measure it, plausible range)
CYCLE_MEASURED = {
    "conditioned_bulk_density_g_ml": ("conditioning", (0.01, 25.0)),
    "specific_energy_mJ_g": ("upward_traverse", (0.0, 1e4)),
    "stability_index": ("test_cycles", (0.0, 100.0)),
    "flow_rate_index": ("flow_rate_speeds_mm_s", (0.0, 100.0)),
}
#: every key ``[measured]`` accepts
MEASURED_KEYS = (*_MEASURED_KEYS, *CYCLE_MEASURED)
_CYCLE_DOCS = {
    "conditioned_bulk_density_g_ml": ("the conditioned bed's bulk density", "g/mL"),
    "specific_energy_mJ_g": (
        "the specific energy: the upward energy of the last two test cycles per gram",
        "mJ/g",
    ),
    "stability_index": ("the stability index: the last test cycle's energy over the first's", "-"),
    "flow_rate_index": (
        "the flow rate index: the last flow-rate speed's energy over the first's",
        "-",
    ),
}
#: the reference's entry of each ``[measured]`` key
MEASURED_DOCS = {
    "bulk_density_g_ml": ck.KeyDoc("the poured bulk density", "g/mL", "(0.01, 25)", "number"),
    "curve": ck.KeyDoc(
        "the FT4 curve: a CSV file (beside experiment.toml) with columns "
        f"{', '.join(CURVE_COLUMNS)}",
        type="string",
    ),
    "bfe_mJ": ck.KeyDoc(
        "the BFE the instrument reports (else Eq. 1 on the curve)", "mJ", "> 0", "number"
    ),
    "source": ck.KeyDoc(
        'where the data come from; a text starting with "twin" marks a twin target, one holding '
        '"stand-in" a simulated curve beside measured numbers',
        type="string",
    ),
    **{
        key: ck.KeyDoc(
            f"{_CYCLE_DOCS[key][0]} (needs ft4.{setting})",
            _CYCLE_DOCS[key][1],
            f"({lo:g}, {hi:g})",
            "number",
        )
        for key, (setting, (lo, hi)) in CYCLE_MEASURED.items()
    },
}


@dataclass(frozen=True)
class Measured:
    """What the instrument gave: the poured bulk density and the FT4 curve (and its BFE)."""

    bulk_density_g_ml: float | None = None
    curve_path: Path | None = None
    curve: pd.DataFrame | None = None  # height_mm, torque_mNm, force_N
    bfe_mJ: float | None = None
    source: str = ""
    #: the FT4 cycle's numbers given (``CYCLE_MEASURED``'s keys)
    cycle: dict = field(default_factory=dict)

    @property
    def curve_kind(self) -> str:
        """What the FT4 curve is, from ``source``: "twin target" (a simulation standing for the
        whole measurement), "stand-in" (a simulated curve beside measured numbers) or "measured"."""
        source = (self.source or "").lower()
        return (
            "twin target"
            if source.startswith("twin")
            else "stand-in"
            if "stand-in" in source
            else "measured"
        )


def _read_curve(path: Path, where: str) -> pd.DataFrame:
    try:
        df = pd.read_csv(path, comment="#")
    except Exception as exc:  # pandas raises many kinds
        raise CalibError(f"cannot read the FT4 curve: {exc}", path=path, field=where) from None
    missing = [c for c in CURVE_COLUMNS if c not in df.columns]
    if missing:
        raise CalibError(
            f"missing column(s) {', '.join(missing)}; an FT4 curve needs "
            f"{', '.join(CURVE_COLUMNS)}",
            path=path,
            field=where,
        )
    df = df[list(CURVE_COLUMNS)].apply(pd.to_numeric, errors="coerce")
    if df.isna().any().any() or len(df) < 3:
        raise CalibError("the FT4 curve needs at least 3 rows of numbers", path=path, field=where)
    if not np.isfinite(df.to_numpy(dtype=float)).all():
        raise CalibError("the FT4 curve holds an infinite value (inf)", path=path, field=where)
    return df


def load_settings(path: Path, raw: Any) -> FT4Settings:
    return load_settings_table(
        path,
        "ft4",
        raw,
        SETTINGS_KEYS,
        FT4Settings,
        list_hint="tip speeds in mm/s, e.g. [100, 70, 40, 10]",
    )


def load_measured(path: Path, raw: Any, settings: FT4Settings | None = None) -> Measured:
    """``[measured]``; the FT4 cycle's numbers only where ``settings`` make the deck measure
    them."""
    table = ck.table(path, "measured", raw)
    ck.check_keys(path, "measured", table, MEASURED_KEYS)
    cycle = {}
    for key, (setting, (lo, hi)) in CYCLE_MEASURED.items():
        if key not in table:
            continue
        value = ck.number(path, f"measured.{key}", table[key])
        if not lo < value < hi:
            raise ck.fail(
                path,
                f"measured.{key}",
                f"{value:g} is not plausible (expected in ({lo:g}, {hi:g}))",
            )
        if settings is None or key not in cycle_observables(settings):
            raise ck.fail(
                path,
                f"measured.{key}",
                f"the deck does not measure it: set ft4.{setting} "
                "(docs/rigs/ft4.md, The whole test cycle)",
            )
        cycle[key] = value
    bulk = table.get("bulk_density_g_ml")
    if bulk is not None:
        bulk = ck.number(path, "measured.bulk_density_g_ml", bulk)
        if not 0.01 < bulk < 25:
            raise ck.fail(
                path, "measured.bulk_density_g_ml", f"{bulk:g} g/mL is not a plausible bulk density"
            )
    curve = curve_path = None
    if "curve" in table:
        curve_path = (path.parent / ck.string(path, "measured.curve", table["curve"])).resolve()
        if not curve_path.is_file():
            raise ck.fail(
                path, "measured.curve", f"the measured FT4 curve file {curve_path} does not exist"
            )
        curve = _read_curve(curve_path, "measured.curve")
    bfe = table.get("bfe_mJ")
    if bfe is not None:
        bfe = ck.number(path, "measured.bfe_mJ", bfe, positive=True)
    source = ck.string(path, "measured.source", table.get("source", ""))
    return Measured(bulk, curve_path, curve, bfe, source, cycle)


def cycle_observables(settings: FT4Settings) -> list[str]:
    """The FT4 cycle's observables the settings make the deck measure."""
    out = []
    if settings.conditioning:
        out.append("conditioned_bulk_density_g_ml")
    if settings.upward_traverse:
        out.append("specific_energy_mJ_g")
    if settings.test_cycles >= 2:
        out.append("stability_index")
    if len(settings.flow_rate_speeds) >= 2:
        out.append("flow_rate_index")
    return out
