"""The FT4 compressibility test, as a rig: a servo piston presses the split bed through normal-
stress steps; the compressibility at each is the bed's volume change in % of the split volume.

Settings ``[compressibility]`` (``.deck.CompressibilitySettings``), deck (``deck``), spec
(``spec``), parse (``parse``).  Responses: the compressibility (%) at each of the settings'
normal stresses (``compressibility_pct_at_<stress>Pa``); error: the curve's NRMSE.  The rig is
configured by its settings (the stresses name its responses).

Measured data (``[measured]``): the FT4's export as a CSV file (``curve = "file.csv"``, columns
``normal_stress_kPa`` and ``compressibility_pct``), or the two columns as lists in the table; the
targets are the measured curve at the settings' stresses (linear between measured points; a
stress outside the measured range has no target).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import pandas as pd

from ... import checks as ck
from ...errors import CalibError
from ..base import PARTICLE_DOCS, calib_lines, finite, load_settings_table
from ..scalar import (
    SOURCE_DOC,
    CurveSet,
    Measured,
    ScalarRig,
    at_abscissae,
    read_xy_csv,
    xy_from_table,
)
from . import deck
from .parse import CURVE, parse
from .presets import PRESETS
from .spec import RESULT_VERSION, plan_from_spec, settings_dict

COLUMNS = ("normal_stress_kPa", "compressibility_pct")
WHAT = "compressibility curve"
_KEYS = {
    "vessel_bore_mm": ("vessel_bore", 1e-3),
    "normal_stresses_kPa": ("normal_stresses", ("list", 1e3)),
    "particle_shape": ("particle_shape", None),
    "aspect_ratio": ("aspect_ratio", 1.0),
    "contact_model": ("contact_model", None),
    "fill_factor": ("fill_factor", 1.0),
    "settle_speed_mm_s": ("settle_speed", 1e-3),
    "approach_speed_mm_s": ("approach_speed", 1e-3),
    "piston_clearance_mm": ("piston_clearance", 1e-3),
    "hold_speed_mm_s": ("hold_speed", 1e-3),
    "touch_stress_kPa": ("touch_stress", 1e3),
}
#: the reference's entry of each ``[compressibility]`` key (docs/reference/experiment-file.md)
DOCS = {
    **PARTICLE_DOCS,
    "vessel_bore_mm": ck.KeyDoc("the FT4 vessel's bore", "mm", "25, 50"),
    "normal_stresses_kPa": ck.KeyDoc(
        "the normal stresses the piston holds, in the order applied (a response at each)",
        "kPa",
        "rising, each in (0, 1000]",
    ),
    "fill_factor": ck.KeyDoc("the fill's height over the split height", allowed="[1, 3]"),
    "settle_speed_mm_s": ck.KeyDoc(
        "the rms particle speed under which the bed counts as settled", "mm/s", "(0, 100]"
    ),
    "approach_speed_mm_s": ck.KeyDoc("the servo piston's speed limit", "mm/s", "[0.1, 100]"),
    "piston_clearance_mm": ck.KeyDoc(
        "the piston's start above the highest sphere's top", "mm", "[0, 5]"
    ),
    "hold_speed_mm_s": ck.KeyDoc("a stress holds once the piston moves slower", "mm/s", "(0, 10]"),
    "touch_stress_kPa": ck.KeyDoc(
        "the piston's first hold, where the bed's height is read",
        "kPa",
        "above 0, below the first normal stress",
    ),
}
#: the keys of ``[measured]``: the curve as a file or as its two columns, and the source
MEASURED_KEYS = ("curve", "source", *COLUMNS)
MEASURED_DOCS = {
    "curve": ck.KeyDoc(
        f"the FT4's export: a CSV file (beside experiment.toml) with columns {', '.join(COLUMNS)}",
        type="string",
    ),
    "source": SOURCE_DOC,
    "normal_stress_kPa": ck.KeyDoc(
        "the measured curve's normal stresses (instead of curve)",
        "kPa",
        "positive, rising",
        "list of numbers",
    ),
    "compressibility_pct": ck.KeyDoc(
        "the volume change at each, in % of the split volume",
        "%",
        "each in [-100, 100]",
        "list of numbers",
    ),
}


def load_settings(path: Path, raw: Any) -> deck.CompressibilitySettings:
    return load_settings_table(
        path,
        "compressibility",
        raw,
        _KEYS,
        deck.CompressibilitySettings,
        list_hint="normal stresses in kPa, e.g. [0.5, 1, 2, 4]",
    )


def read_curve(path: Path, where: str) -> pd.DataFrame:
    """A measured compressibility curve (the FT4's export): stress (kPa) and compressibility (%)."""
    return _bounded(read_xy_csv(path, where, COLUMNS, WHAT), path, where)


def _bounded(curve: pd.DataFrame, path: Path, where: str) -> pd.DataFrame:
    if (curve["compressibility_pct"].abs() > 100).any():
        raise CalibError(
            "compressibility_pct is a volume change in % of the split volume: |value| <= 100",
            path=path,
            field=where,
        )
    return curve


def curve_targets(curve: pd.DataFrame, stresses) -> dict[str, float]:
    """The measured compressibility at each stress (Pa) inside the measured range, by response
    key."""
    return at_abscissae(curve, stresses, 1e3, deck.stress_key)


class Compressibility(ScalarRig):
    name = "compressibility"
    label = "compressibility"
    outputs = ("split.dump", deck.RAW, CURVE)
    twin_curves = (CURVE,)
    settings_table = "compressibility"
    result_version = RESULT_VERSION
    template = deck.TEMPLATE
    presets = PRESETS
    #: a measured curve's two forms: the file a twin writes, or its columns as lists (calib twin)
    measured_forms = {"curve": COLUMNS}
    settings_keys = _KEYS
    settings_docs = DOCS
    measured_keys = MEASURED_KEYS
    measured_docs = MEASURED_DOCS

    def __init__(self, settings: deck.CompressibilitySettings | None = None):
        self.settings = settings
        stresses = (settings or deck.CompressibilitySettings()).normal_stresses
        keys = tuple(deck.stress_key(s) for s in stresses)
        self.curves = (
            CurveSet(keys, "%", "compressibility_nrmse", 0.10, "compressibility curve NRMSE"),
        )
        self.main_responses = keys
        self.plotted_responses = tuple(dict.fromkeys((keys[len(keys) // 2], keys[-1])))
        super().__init__()

    def configured(self, settings) -> Compressibility:
        return _configured(settings) if settings is not None else RIG

    def plan_from_spec(self, spec: dict) -> deck.CompressibilityPlan:
        return plan_from_spec(spec)

    def meshes(self, plan):
        return deck.meshes(plan).values()

    def settings_dict(self, settings) -> dict:
        return settings_dict(settings)

    def write(self, run_dir: Path, plan, template_dir: Path | None = None) -> Path:
        return deck.write_compressibility_deck(run_dir, plan, template_dir)

    def silent_steps(self, plan) -> int:
        return deck.silent_steps(plan)

    def parse(self, run_dir: Path, spec: dict, plan=None) -> dict:
        return parse(run_dir, spec, plan or plan_from_spec(spec))

    def watch(self, run_dir: Path) -> tuple[str, int]:

        marks = calib_lines(Path(run_dir))
        held = sum(1 for k in marks if k.startswith("step_"))
        if "piston_start" in marks:
            return f"pressing ({held} steps held)", held
        if "inserted_atoms" in marks:
            return "settling", 0
        return "filling", 0

    def progress_total(self, plan) -> int:
        return len(plan.forces)

    def describe(self, r: dict) -> list[str]:
        d, lines = r.get("deck", {}), []
        if d:
            lines += [
                f"particles       {r.get('particles', '?')} {d.get('particle_shape')} "
                f"(sphere radius {d.get('sphere_radius_mm'):g} mm), "
                f"contact model {d.get('contact_model')}",
                f"timestep        {d.get('timestep_s'):.3g} s (limited by {d.get('limited_by')})",
                f"bed             {d.get('split_height_mm'):.3g} mm split in the "
                f"{d.get('vessel_bore_mm'):g} mm vessel, "
                f"piston {d.get('piston_diameter_mm'):.3g} mm",
            ]
        if r.get("status") == "ok":
            stresses = d.get("normal_stresses_kPa", [])
            pts = [
                f"{s:g} kPa {r[deck.stress_key(s * 1e3)]:.2f} %"
                for s in stresses
                if deck.stress_key(s * 1e3) in r
            ]
            lines.append("compressibility " + ", ".join(pts))
        return lines

    def load_settings(self, path: Path, table: dict) -> deck.CompressibilitySettings:
        return load_settings(path, table)

    def load_measurement(self, path: Path, table: dict) -> Measured:
        ck.check_keys(path, "measured", table, MEASURED_KEYS)
        source = ck.string(path, "measured.source", table.get("source", ""))
        curve = xy_from_table(path, table, COLUMNS, WHAT)
        if curve is None:
            return Measured({}, source)
        curve = _bounded(curve, path, "measured")
        stresses = (self.settings or deck.CompressibilitySettings()).normal_stresses
        values = curve_targets(curve, stresses)
        if not values:
            raise ck.fail(
                path,
                "measured",
                "the measured curve covers none of compressibility.normal_stresses_kPa",
            )
        return Measured(values, source)

    def twin_measurement(
        self, run_dir: Path, result: dict, out_dir: Path, name: str = "measured"
    ) -> dict:
        keys = self.curves[0].keys
        if not all(finite(result.get(k)) for k in keys):
            raise CalibError("the twin run measured no compressibility curve", path=run_dir)
        curve = pd.read_csv(Path(run_dir) / CURVE)
        file = f"{name}_compressibility.csv"
        with open(Path(out_dir) / file, "w") as fh:
            fh.write(
                f"# TWIN TARGET, not an instrument measurement: calib run {result['run_id']} at "
                "the parameters in truth.toml\n"
            )
            curve[list(COLUMNS)].to_csv(fh, index=False, float_format="%.9g")
        return {"curve": file}

    def plot_calibration(
        self, root: Path, history, best_dir: Path, measured, targets: dict, tol: dict
    ) -> None:
        """``calibration_compressibility.png``: the best run's curve over the measured points."""
        from matplotlib.figure import Figure

        curve = pd.read_csv(Path(best_dir) / CURVE)
        fig = Figure(figsize=(6, 3.5), dpi=120)
        ax = fig.subplots()
        ax.plot(
            curve["normal_stress_kPa"],
            curve["compressibility_pct"],
            "o-",
            label=f"simulated (best run {Path(best_dir).name[:8]})",
        )
        stresses = [
            s
            for s in (self.settings or deck.CompressibilitySettings()).normal_stresses
            if deck.stress_key(s) in targets
        ]
        ax.plot(
            [s * 1e-3 for s in stresses],
            [targets[deck.stress_key(s)] for s in stresses],
            "ks--",
            label=measured.curve_kind,
        )
        ax.set_xlabel("normal stress (kPa)")
        ax.set_ylabel("compressibility (% of the split volume)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(Path(root) / "calibration_compressibility.png")


RIG = Compressibility()


@functools.lru_cache(maxsize=64)
def _configured(settings: deck.CompressibilitySettings) -> Compressibility:
    return Compressibility(settings)
