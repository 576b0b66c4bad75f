"""``experiments/<name>/experiment.toml`` -> a validated, frozen :class:`Experiment`.

Every mistake in the file raises :class:`~calib.errors.CalibError` naming the file and the
field.  The format is documented in the README ("The experiment file").
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .decks.ft4 import FT4Settings
from .decks.materials import CATALOGUE, CONTACT_MODELS, Material, check_value
from .decks.presets import PRESETS
from .errors import CalibError
from .parameters import SCALES, Parameter, ParameterSpace
from .units import factor_to_si

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DECKS = ("ft4_bfe",)
CURVE_COLUMNS = ("height_mm", "torque_mNm", "force_N")

_TOP_KEYS = {"name", "description", "deck", "preset", "seed", "ft4", "material", "parameters", "measured", "targets", "calibration", "timeout_s"}
_FT4_KEYS = {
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
}
_PARAM_KEYS = {"low", "high", "unit", "scale", "description"}
_MEASURED_KEYS = {"bulk_density_g_ml", "curve", "bfe_mJ", "source"}


@dataclass(frozen=True)
class Measured:
    """What the instrument gave: the poured bulk density and the FT4 curve (and its BFE)."""

    bulk_density_g_ml: float | None = None
    curve_path: Path | None = None
    curve: pd.DataFrame | None = None  # height_mm, torque_mNm, force_N
    bfe_mJ: float | None = None
    source: str = ""


@dataclass(frozen=True)
class Experiment:
    path: Path  # the experiment.toml
    name: str
    description: str
    deck: str
    preset: str
    seed: int
    ft4: FT4Settings
    material_model: str
    fixed: dict[str, float]  # SI values of the fixed material properties
    space: ParameterSpace
    measured: Measured
    timeout_s: float
    raw: dict[str, Any] = field(repr=False, default_factory=dict)

    @property
    def directory(self) -> Path:
        return self.path.parent

    def material(self, values: dict[str, float]) -> Material:
        """The full material: fixed values, then the given parameter values (SI)."""
        merged = dict(self.fixed)
        merged.update(values)
        return Material.build(self.material_model, merged, where=f"{self.path}: material")

    def parse_set(self, assignments: list[str]) -> dict[str, float]:
        """``NAME=VALUE`` strings -> SI values.  A parameter's VALUE is in the unit the
        experiment gives its bounds in; any other material property's in its SI unit."""
        out: dict[str, float] = {}
        for item in assignments:
            if "=" not in item:
                raise CalibError(f"--set expects NAME=VALUE, got {item!r}", field="--set")
            name, _, text = item.partition("=")
            name = name.strip()
            try:
                value = float(text)
            except ValueError:
                raise CalibError(f"--set {name}: {text!r} is not a number", field="--set") from None
            if name in self.space.names:
                p = self.space[name]
                out[name] = value * p.display_factor
            elif name in CATALOGUE and self.material_model in CATALOGUE[name].models:
                out[name] = value
            else:
                known = ", ".join(self.space.names) or "(none)"
                raise CalibError(
                    f"unknown parameter {name!r}; this experiment's parameters are {known} "
                    f"(or any {self.material_model} material property)",
                    field="--set",
                )
            check_value(name, out[name], where=f"--set {name}")
        return out

    def values_at(self, overrides: dict[str, float] | None = None) -> dict[str, float]:
        """Parameter values (SI): the centre of the space, overridden where given."""
        values = self.space.center()
        values.update(overrides or {})
        return values


def _fail(path: Path, field_: str, message: str) -> CalibError:
    return CalibError(message, path=path, field=field_)


def _number(path: Path, where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(path, where, f"must be a finite number, got {value!r}")
    return float(value)


def _material_value(path: Path, name: str, value: Any) -> float:
    prop = CATALOGUE[name]
    if isinstance(value, dict):
        extra = set(value) - {"value", "unit"}
        if extra or "value" not in value:
            raise _fail(path, f"material.{name}", "write a number, or a table { value = ..., unit = \"...\" }")
        f = factor_to_si(value.get("unit"), prop.unit, where=f"{path}: material.{name}.unit")
        return _number(path, f"material.{name}.value", value["value"]) * f
    return _number(path, f"material.{name}", value)


def _read_curve(path: Path, where: str) -> pd.DataFrame:
    try:
        df = pd.read_csv(path, comment="#")
    except Exception as exc:  # pandas raises many kinds
        raise CalibError(f"cannot read the FT4 curve: {exc}", path=path, field=where) from None
    missing = [c for c in CURVE_COLUMNS if c not in df.columns]
    if missing:
        raise CalibError(
            f"missing column(s) {', '.join(missing)}; an FT4 curve needs {', '.join(CURVE_COLUMNS)}",
            path=path, field=where,
        )
    df = df[list(CURVE_COLUMNS)].apply(pd.to_numeric, errors="coerce")
    if df.isna().any().any() or len(df) < 3:
        raise CalibError("the FT4 curve needs at least 3 rows of numbers", path=path, field=where)
    return df


def load_experiment(location: str | Path) -> Experiment:
    """Read ``experiment.toml`` (or a directory holding one)."""
    path = Path(location)
    if path.is_dir():
        path = path / "experiment.toml"
    if not path.is_file():
        raise CalibError("no experiment.toml here", path=path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CalibError(f"malformed TOML: {exc}", path=path) from None
    except UnicodeDecodeError:
        raise CalibError("not a text file", path=path) from None

    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise _fail(path, sorted(unknown)[0], f"unknown field; known top-level fields: {', '.join(sorted(_TOP_KEYS))}")
    name = str(raw.get("name", path.parent.name))
    deck = raw.get("deck", "ft4_bfe")
    if deck not in DECKS:
        raise _fail(path, "deck", f"must be one of {DECKS}, got {deck!r}")
    preset = raw.get("preset", "quick")
    if preset not in PRESETS:
        raise _fail(path, "preset", f"must be one of {', '.join(PRESETS)}, got {preset!r}")
    seed = raw.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 10**6:
        raise _fail(path, "seed", f"must be an integer in [0, 1e6), got {seed!r}")
    timeout_s = _number(path, "timeout_s", raw.get("timeout_s", 3600.0))

    # --- ft4 ---
    ft4_raw = raw.get("ft4", {})
    if not isinstance(ft4_raw, dict):
        raise _fail(path, "ft4", "must be a table")
    kwargs: dict[str, Any] = {}
    for key, value in ft4_raw.items():
        if key not in _FT4_KEYS:
            raise _fail(path, f"ft4.{key}", f"unknown field; known: {', '.join(_FT4_KEYS)}")
        attr, factor = _FT4_KEYS[key]
        kwargs[attr] = value if factor is None else _number(path, f"ft4.{key}", value) * factor
    settings = FT4Settings(**kwargs)
    try:
        settings.validate()
    except CalibError as exc:
        raise CalibError(exc.detail, path=path, field=exc.field) from None
    model = settings.contact_model
    if model not in CONTACT_MODELS:
        raise _fail(path, "ft4.contact_model", f"must be one of {CONTACT_MODELS}, got {model!r}")

    # --- material (fixed values) ---
    mat_raw = raw.get("material", {})
    if not isinstance(mat_raw, dict):
        raise _fail(path, "material", "must be a table")
    fixed: dict[str, float] = {}
    for key, value in mat_raw.items():
        if key not in CATALOGUE:
            raise _fail(path, f"material.{key}", f"unknown material property; known: {', '.join(sorted(CATALOGUE))}")
        if model not in CATALOGUE[key].models:
            raise _fail(path, f"material.{key}", f"not a property of contact model {model!r}")
        fixed[key] = _material_value(path, key, value)
        try:
            check_value(key, fixed[key])
        except CalibError as exc:
            raise CalibError(exc.detail, path=path, field=f"material.{key}") from None

    # --- parameters ---
    par_raw = raw.get("parameters", {})
    if not isinstance(par_raw, dict):
        raise _fail(path, "parameters", "must be a table of tables")
    params = []
    for pname, spec in par_raw.items():
        where = f"parameters.{pname}"
        if pname not in CATALOGUE:
            raise _fail(path, where, f"unknown material property; known: {', '.join(sorted(CATALOGUE))}")
        if model not in CATALOGUE[pname].models:
            raise _fail(path, where, f"not a property of contact model {model!r}")
        if pname in fixed:
            raise _fail(path, where, "is also fixed in [material]; keep one")
        if not isinstance(spec, dict):
            raise _fail(path, where, "must be a table with low, high (and unit, scale)")
        extra = set(spec) - _PARAM_KEYS
        if extra:
            raise _fail(path, f"{where}.{sorted(extra)[0]}", f"unknown field; known: {', '.join(sorted(_PARAM_KEYS))}")
        for k in ("low", "high"):
            if k not in spec:
                raise _fail(path, f"{where}.{k}", "missing")
        prop = CATALOGUE[pname]
        unit = spec.get("unit", prop.unit)
        f = factor_to_si(unit, prop.unit, where=f"{path}: {where}.unit")
        low = _number(path, f"{where}.low", spec["low"]) * f
        high = _number(path, f"{where}.high", spec["high"]) * f
        scale = spec.get("scale", "linear")
        if scale not in SCALES:
            raise _fail(path, f"{where}.scale", f"must be one of {SCALES}, got {scale!r}")
        for k, v in (("low", low), ("high", high)):
            try:
                check_value(pname, v)
            except CalibError as exc:
                raise CalibError(exc.detail, path=path, field=f"{where}.{k}") from None
        try:
            params.append(Parameter(pname, low, high, prop.unit, scale, unit, f, str(spec.get("description", prop.description))))
        except CalibError as exc:
            raise CalibError(exc.detail, path=path, field=where) from None
    if len(params) > 11:
        raise _fail(path, "parameters", f"{len(params)} parameters; a 12-run Plackett-Burman design takes at most 11")
    space = ParameterSpace(tuple(params))

    # --- measured ---
    meas_raw = raw.get("measured", {})
    if not isinstance(meas_raw, dict):
        raise _fail(path, "measured", "must be a table")
    extra = set(meas_raw) - _MEASURED_KEYS
    if extra:
        raise _fail(path, f"measured.{sorted(extra)[0]}", f"unknown field; known: {', '.join(sorted(_MEASURED_KEYS))}")
    bulk = meas_raw.get("bulk_density_g_ml")
    if bulk is not None:
        bulk = _number(path, "measured.bulk_density_g_ml", bulk)
        if not 0.01 < bulk < 25:
            raise _fail(path, "measured.bulk_density_g_ml", f"{bulk:g} g/mL is not a plausible bulk density")
    curve = curve_path = None
    if "curve" in meas_raw:
        curve_path = (path.parent / str(meas_raw["curve"])).resolve()
        if not curve_path.is_file():
            raise _fail(path, "measured.curve", f"the measured FT4 curve file {curve_path} does not exist")
        curve = _read_curve(curve_path, "measured.curve")
    bfe = meas_raw.get("bfe_mJ")
    if bfe is not None:
        bfe = _number(path, "measured.bfe_mJ", bfe)
    measured = Measured(bulk, curve_path, curve, bfe, str(meas_raw.get("source", "")))

    exp = Experiment(path.resolve(), name, str(raw.get("description", "")), deck, preset, seed, settings,
                     model, fixed, space, measured, timeout_s, raw)
    # the centre of the space must be a valid material
    try:
        exp.material(exp.space.center())
    except CalibError as exc:
        raise CalibError(exc.detail, path=path, field=exc.field) from None
    return exp
