"""The FT4 compressibility test, as a rig: a servo piston presses the split bed through normal-
stress steps; the compressibility at each is the bed's volume change in % of the split volume.

Settings ``[compressibility]`` (:class:`~.deck.CompressibilitySettings`), deck (``deck``), spec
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

import numpy as np
import pandas as pd

from ... import checks as ck
from ...decks.materials import CONTACT_MODELS
from ...errors import CalibError
from ..scalar import CurveSet, Measured, ScalarRig, finite
from . import deck
from .parse import CURVE, parse
from .presets import PRESETS
from .spec import compressibility_spec, plan_from_spec, settings_dict

COLUMNS = ("normal_stress_kPa", "compressibility_pct")
_KEYS = {
    "vessel_bore_mm": ("vessel_bore", 1e-3),
    "normal_stresses_kPa": ("normal_stresses", list),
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


def load_settings(path: Path, raw: Any) -> deck.CompressibilitySettings:
    table = ck.table(path, "compressibility", raw)
    ck.check_keys(path, "compressibility", table, _KEYS)
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        attr, factor = _KEYS[key]
        where = f"compressibility.{key}"
        if factor is None:
            kwargs[attr] = ck.string(path, where, value)
        elif factor is list:
            if not isinstance(value, list) or not value:
                raise ck.fail(path, where, f"must be a list of normal stresses in kPa, e.g. [0.5, 1, 2, 4], got {value!r}")
            kwargs[attr] = tuple(ck.number(path, f"{where}[{i}]", v, positive=True) * 1e3 for i, v in enumerate(value, 1))
        else:
            kwargs[attr] = ck.number(path, where, value) * factor
    settings = deck.CompressibilitySettings(**kwargs)
    try:
        settings.validate()
    except CalibError as exc:
        raise ck.reraise(exc, path) from None
    if settings.contact_model not in CONTACT_MODELS:
        raise ck.fail(path, "compressibility.contact_model",
                      f"must be one of {', '.join(CONTACT_MODELS)}, got {settings.contact_model!r}")
    return settings


def read_curve(path: Path, where: str) -> pd.DataFrame:
    """A measured compressibility curve (the FT4's export): stress (kPa) and compressibility (%)."""
    try:
        df = pd.read_csv(path, comment="#")
    except Exception as exc:  # pandas raises many kinds
        raise CalibError(f"cannot read the compressibility curve: {exc}", path=path, field=where) from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise CalibError(f"missing column(s) {', '.join(missing)}; a compressibility curve needs {', '.join(COLUMNS)}",
                         path=path, field=where)
    return _checked(df[list(COLUMNS)].apply(pd.to_numeric, errors="coerce"), path, where)


def _checked(df: pd.DataFrame, path: Path, where: str) -> pd.DataFrame:
    a = df.to_numpy(dtype=float)
    if len(df) < 2 or not np.isfinite(a).all():
        raise CalibError("the compressibility curve needs at least 2 rows of finite numbers", path=path, field=where)
    if (a[:, 0] <= 0).any() or (np.diff(a[:, 0]) <= 0).any():
        raise CalibError("normal_stress_kPa must be positive and rising", path=path, field=where)
    if (np.abs(a[:, 1]) > 100).any():
        raise CalibError("compressibility_pct is a volume change in % of the split volume: |value| <= 100", path=path,
                         field=where)
    return df


def curve_targets(curve: pd.DataFrame, stresses) -> dict[str, float]:
    """The measured compressibility at each stress (Pa) inside the measured range, by response key."""
    x = curve["normal_stress_kPa"].to_numpy(dtype=float) * 1e3
    y = curve["compressibility_pct"].to_numpy(dtype=float)
    return {deck.stress_key(s): float(np.interp(s, x, y)) for s in stresses if x[0] - 1e-9 <= s <= x[-1] + 1e-9}


class Compressibility(ScalarRig):
    name = "compressibility"
    label = "compressibility"
    outputs = ("split.dump", deck.RAW, CURVE)
    settings_table = "compressibility"
    presets = PRESETS

    def __init__(self, settings: deck.CompressibilitySettings | None = None):
        self.settings = settings
        stresses = (settings or deck.CompressibilitySettings()).normal_stresses
        keys = tuple(deck.stress_key(s) for s in stresses)
        self.curves = (CurveSet(keys, "%", "compressibility_nrmse", 0.10, "compressibility curve NRMSE"),)
        self.main_responses = keys
        self.plotted_responses = tuple(dict.fromkeys((keys[len(keys) // 2], keys[-1])))
        super().__init__()

    def configured(self, settings) -> Compressibility:
        return _configured(settings) if settings is not None else RIG

    def plan_from_spec(self, spec: dict) -> deck.CompressibilityPlan:
        return plan_from_spec(spec)

    def write(self, run_dir: Path, plan, template_dir: Path | None = None) -> Path:
        return deck.write_compressibility_deck(run_dir, plan, template_dir)

    def silent_steps(self, plan) -> int:
        return deck.silent_steps(plan)

    def parse(self, run_dir: Path, spec: dict, plan=None) -> dict:
        return parse(run_dir, spec, plan or plan_from_spec(spec))

    def watch(self, run_dir: Path) -> tuple[str, int]:
        from ..base import calib_lines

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
            lines += [f"particles       {r.get('particles', '?')} {d.get('particle_shape')} (sphere radius "
                      f"{d.get('sphere_radius_mm'):g} mm), contact model {d.get('contact_model')}",
                      f"timestep        {d.get('timestep_s'):.3g} s (limited by {d.get('limited_by')})",
                      f"bed             {d.get('split_height_mm'):.3g} mm split in the {d.get('vessel_bore_mm'):g} mm vessel, "
                      f"piston {d.get('piston_diameter_mm'):.3g} mm"]
        if r.get("status") == "ok":
            stresses = d.get("normal_stresses_kPa", [])
            pts = [f"{s:g} kPa {r[deck.stress_key(s * 1e3)]:.2f} %" for s in stresses if deck.stress_key(s * 1e3) in r]
            lines.append("compressibility " + ", ".join(pts))
        return lines

    def load_settings(self, path: Path, table: dict) -> deck.CompressibilitySettings:
        return load_settings(path, table)

    def load_measurement(self, path: Path, table: dict) -> Measured:
        ck.check_keys(path, "measured", table, ("curve", "source", *COLUMNS))
        source = ck.string(path, "measured.source", table.get("source", ""))
        if "curve" in table:
            if any(c in table for c in COLUMNS):
                raise ck.fail(path, "measured.curve", "give the curve as a file or as the two lists, not both")
            file = Path(path).parent / ck.string(path, "measured.curve", table["curve"])
            curve = read_curve(file, "measured.curve")
        elif all(c in table for c in COLUMNS):
            cols = {}
            for c in COLUMNS:
                v = table[c]
                if not isinstance(v, list):
                    raise ck.fail(path, f"measured.{c}", f"must be a list of numbers, got {v!r}")
                cols[c] = [ck.number(path, f"measured.{c}[{i}]", x) for i, x in enumerate(v, 1)]
            if len(cols[COLUMNS[0]]) != len(cols[COLUMNS[1]]):
                raise ck.fail(path, "measured", "normal_stress_kPa and compressibility_pct differ in length")
            curve = _checked(pd.DataFrame(cols), path, "measured")
        elif any(c in table for c in COLUMNS):
            raise ck.fail(path, "measured", "give both normal_stress_kPa and compressibility_pct")
        else:
            return Measured({}, source)
        stresses = (self.settings or deck.CompressibilitySettings()).normal_stresses
        values = curve_targets(curve, stresses)
        if not values:
            raise ck.fail(path, "measured", "the measured curve covers none of compressibility.normal_stresses_kPa")
        return Measured(values, source)

    def spec(self, experiment, values, *, build, preset=None, template_dir=None) -> dict:
        return compressibility_spec(experiment, values, build=build, preset=preset, template_dir=template_dir)

    def fingerprint(self, experiment) -> dict:
        return settings_dict(experiment.settings)

    def twin_measurement(self, run_dir: Path, result: dict, out_dir: Path, name: str = "measured") -> dict:
        keys = self.curves[0].keys
        if not all(finite(result.get(k)) for k in keys):
            raise CalibError("the twin run measured no compressibility curve", path=run_dir)
        curve = pd.read_csv(Path(run_dir) / CURVE)
        file = f"{name}_compressibility.csv"
        with open(Path(out_dir) / file, "w") as fh:
            fh.write(f"# TWIN TARGET, not an instrument measurement: calib run {result['run_id']} at the parameters "
                     "in truth.toml\n")
            curve[list(COLUMNS)].to_csv(fh, index=False, float_format="%.9g")
        return {"curve": file}

    def plot_calibration(self, root: Path, history, best_dir: Path, experiment, targets: dict, tol: dict) -> None:
        """``calibration_compressibility.png``: the best run's curve over the measured points."""
        from matplotlib.figure import Figure

        curve = pd.read_csv(Path(best_dir) / CURVE)
        fig = Figure(figsize=(6, 3.5), dpi=120)
        ax = fig.subplots()
        ax.plot(curve["normal_stress_kPa"], curve["compressibility_pct"], "o-",
                label=f"simulated (best run {Path(best_dir).name[:8]})")
        stresses = [s for s in (self.settings or deck.CompressibilitySettings()).normal_stresses
                    if deck.stress_key(s) in targets]
        ax.plot([s * 1e-3 for s in stresses], [targets[deck.stress_key(s)] for s in stresses], "ks--",
                label=experiment.measured.curve_kind)
        ax.set_xlabel("normal stress (kPa)")
        ax.set_ylabel("compressibility (% of the split volume)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(Path(root) / "calibration_compressibility.png")


RIG = Compressibility()


@functools.lru_cache(maxsize=64)
def _configured(settings: deck.CompressibilitySettings) -> Compressibility:
    return Compressibility(settings)
