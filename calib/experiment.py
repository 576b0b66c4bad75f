"""``experiments/<name>/experiment.toml`` -> a validated, frozen :class:`Experiment`.

Every mistake in the file raises :class:`~calib.errors.CalibError` naming the file and the
field.  The format is documented in the README ("The experiment file").
"""

from __future__ import annotations

import difflib
import itertools
import math
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .decks.ft4 import FT4Settings, check_seed
from .decks.materials import CATALOGUE, CONTACT_MODELS, Material, check_value
from .decks.presets import PRESETS
from .decks.timestep import Numerics
from .errors import CalibError
from .parameters import SCALES, Parameter, ParameterSpace
from .tolerances import DEFAULT_TOLERANCES
from .units import factor_to_si

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DECKS = ("ft4_bfe",)
CURVE_COLUMNS = ("height_mm", "torque_mNm", "force_N")
DEFAULT_MAX_RUNS = 24

_TOP_KEYS = ("name", "description", "deck", "preset", "seed", "timeout_s", "ft4", "material",
             "parameters", "measured", "targets", "calibration", "numerics")
_NUMERICS_KEYS = ("timestep_scale", "tangential_damping")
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
_PARAM_KEYS = ("low", "high", "unit", "scale", "description")
_MATERIAL_TABLE_KEYS = ("value", "unit")
_MEASURED_KEYS = ("bulk_density_g_ml", "curve", "bfe_mJ", "source")
#: ``[targets]`` key -> key of :data:`~calib.fit.optimise.DEFAULT_TOLERANCES`
_TARGET_KEYS = {f"{k}_tolerance": k for k in DEFAULT_TOLERANCES}
_CALIBRATION_KEYS = ("max_runs", "smallest_design")


@dataclass(frozen=True)
class Measured:
    """What the instrument gave: the poured bulk density and the FT4 curve (and its BFE)."""

    bulk_density_g_ml: float | None = None
    curve_path: Path | None = None
    curve: pd.DataFrame | None = None  # height_mm, torque_mNm, force_N
    bfe_mJ: float | None = None
    source: str = ""

    @property
    def curve_kind(self) -> str:
        """What the FT4 curve is, from ``source``: "twin target" (a simulation standing for the
        whole measurement), "stand-in" (a simulated curve beside measured numbers) or "measured"."""
        source = (self.source or "").lower()
        return "twin target" if source.startswith("twin") else "stand-in" if "stand-in" in source else "measured"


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
    #: [targets]: tolerance of each error as a fraction, keyed like DEFAULT_TOLERANCES
    tolerances: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_TOLERANCES))
    max_runs: int = DEFAULT_MAX_RUNS  # [calibration]: budget of calib optimise, screening included
    smallest_design: bool = False  # [calibration]: the smallest Plackett-Burman design, not 12 runs
    numerics: Numerics = Numerics()  # [numerics]: the solver settings (step scale, tangential damping)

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


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _unknown(path: Path, where: str, key: str, known: Iterable[str],
             what: str = "field") -> CalibError:
    """``unknown field 'tolerence'; did you mean 'tolerance'? known: ...``"""
    names = sorted(known)
    close = difflib.get_close_matches(key, names, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ";"
    return _fail(path, _join(where, key), f"unknown {what} {key!r}{hint} known: {', '.join(names)}")


def _check_keys(path: Path, where: str, table: dict[str, Any], known: Iterable[str]) -> None:
    known = tuple(known)
    for key in table:
        if key not in known:
            raise _unknown(path, where, key, known)


def _table(path: Path, where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(path, where, f"must be a table, got {value!r}")
    return value


def _string(path: Path, where: str, value: Any) -> str:
    if not isinstance(value, str):
        raise _fail(path, where, f"must be a string, got {value!r}")
    return value


def _boolean(path: Path, where: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise _fail(path, where, f"must be true or false (a TOML boolean, unquoted), got {value!r}")
    return value


def _positive_int(path: Path, where: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise _fail(path, where, f"must be a positive integer, got {value!r}")
    return value


def _number(path: Path, where: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(path, where, f"must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise _fail(path, where, f"must be positive, got {value!r}")
    return float(value)


def _choice(path: Path, where: str, value: Any, choices: Iterable[str]) -> str:
    choices = tuple(choices)
    if _string(path, where, value) not in choices:
        raise _fail(path, where, f"must be one of {', '.join(choices)}, got {value!r}")
    return value


def _property(path: Path, where: str, name: str, model: str) -> None:
    """Refuse a name that is no material property of ``model``."""
    if name not in CATALOGUE:
        known = [n for n, prop in CATALOGUE.items() if model in prop.models]
        raise _unknown(path, where, name, known, f"{model} material property")
    if model not in CATALOGUE[name].models:
        raise _fail(path, _join(where, name), f"not a property of contact model {model!r}")


def _reraise(exc: CalibError, path: Path, field_: str | None = None) -> CalibError:
    return CalibError(exc.detail, path=path, field=field_ or exc.field)


def _material_value(path: Path, name: str, value: Any) -> float:
    prop = CATALOGUE[name]
    where = f"material.{name}"
    if isinstance(value, dict):
        _check_keys(path, where, value, _MATERIAL_TABLE_KEYS)
        if "value" not in value:
            raise _fail(path, f"{where}.value", 'missing; write { value = ..., unit = "..." }')
        unit = _string(path, f"{where}.unit", value["unit"]) if "unit" in value else None
        f = factor_to_si(unit, prop.unit, where=f"{path}: {where}.unit")
        return _number(path, f"{where}.value", value["value"]) * f
    return _number(path, where, value)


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
    if not np.isfinite(df.to_numpy(dtype=float)).all():
        raise CalibError("the FT4 curve holds an infinite value (inf)", path=path, field=where)
    return df


def _ft4(path: Path, raw: Any) -> FT4Settings:
    table = _table(path, "ft4", raw)
    _check_keys(path, "ft4", table, _FT4_KEYS)
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        attr, factor = _FT4_KEYS[key]
        where = f"ft4.{key}"
        if factor is None:
            kwargs[attr] = _string(path, where, value)
        else:
            kwargs[attr] = _number(path, where, value) * factor
    settings = FT4Settings(**kwargs)
    try:
        settings.validate()
    except CalibError as exc:
        raise _reraise(exc, path) from None
    if settings.contact_model not in CONTACT_MODELS:
        raise _fail(path, "ft4.contact_model",
                    f"must be one of {', '.join(CONTACT_MODELS)}, got {settings.contact_model!r}")
    return settings


def _material(path: Path, raw: Any, model: str) -> dict[str, float]:
    """The fixed material values (SI); the contact model's defaults fill in the others."""
    fixed: dict[str, float] = {}
    for key, value in _table(path, "material", raw).items():
        _property(path, "material", key, model)
        fixed[key] = _material_value(path, key, value)
        try:
            check_value(key, fixed[key])
        except CalibError as exc:
            raise _reraise(exc, path, f"material.{key}") from None
    return fixed


def _parameter(path: Path, pname: str, spec: Any) -> Parameter:
    where = f"parameters.{pname}"
    if not isinstance(spec, dict):
        raise _fail(path, where, "must be a table with low, high (and unit, scale, description)")
    _check_keys(path, where, spec, _PARAM_KEYS)
    for k in ("low", "high"):
        if k not in spec:
            raise _fail(path, f"{where}.{k}", "missing")
    prop = CATALOGUE[pname]
    unit = _string(path, f"{where}.unit", spec["unit"]) if "unit" in spec else prop.unit
    f = factor_to_si(unit, prop.unit, where=f"{path}: {where}.unit")
    bounds = {k: _number(path, f"{where}.{k}", spec[k]) * f for k in ("low", "high")}
    scale = _choice(path, f"{where}.scale", spec.get("scale", "linear"), SCALES)
    description = _string(path, f"{where}.description", spec.get("description", prop.description))
    for k, v in bounds.items():
        try:
            check_value(pname, v)
        except CalibError as exc:
            raise _reraise(exc, path, f"{where}.{k}") from None
    try:
        return Parameter(pname, bounds["low"], bounds["high"], prop.unit, scale, unit, f,
                         description)
    except CalibError as exc:
        raise _reraise(exc, path, where) from None


def _space(path: Path, raw: Any, model: str, fixed: dict[str, float]) -> ParameterSpace:
    params = []
    table = _table(path, "parameters", raw)
    for pname, spec in table.items():
        _property(path, "parameters", pname, model)
        if pname in fixed:
            raise _fail(path, f"parameters.{pname}", "is also fixed in [material]; keep one")
        target = CATALOGUE[pname].sets
        bond = next((n for n, p in CATALOGUE.items() if p.sets == pname), None)
        for other in (target, bond):
            if other is not None and (other in fixed or other in table):
                where = "[material]" if other in fixed else "[parameters]"
                raise _fail(path, f"parameters.{pname}", f"{other} in {where} sets the same property; keep one")
        params.append(_parameter(path, pname, spec))
    if len(params) > 11:
        raise _fail(path, "parameters",
                    f"{len(params)} parameters; a 12-run Plackett-Burman design takes at most 11")
    return ParameterSpace(tuple(params))


def numerics_table(path: Path, raw: Any) -> Numerics:
    """A ``[numerics]`` table (of an experiment or a calibrated.toml) -> Numerics; errors name ``path``."""
    table = _table(path, "numerics", raw)
    _check_keys(path, "numerics", table, _NUMERICS_KEYS)
    kwargs: dict[str, Any] = {}
    if "timestep_scale" in table:
        kwargs["timestep_scale"] = _number(path, "numerics.timestep_scale", table["timestep_scale"], positive=True)
    if "tangential_damping" in table:
        kwargs["tangential_damping"] = _boolean(path, "numerics.tangential_damping", table["tangential_damping"])
    numerics = Numerics(**kwargs)
    try:
        numerics.validate()
    except CalibError as exc:
        raise _reraise(exc, path) from None
    return numerics


def _measured(path: Path, raw: Any) -> Measured:
    table = _table(path, "measured", raw)
    _check_keys(path, "measured", table, _MEASURED_KEYS)
    bulk = table.get("bulk_density_g_ml")
    if bulk is not None:
        bulk = _number(path, "measured.bulk_density_g_ml", bulk)
        if not 0.01 < bulk < 25:
            raise _fail(path, "measured.bulk_density_g_ml",
                        f"{bulk:g} g/mL is not a plausible bulk density")
    curve = curve_path = None
    if "curve" in table:
        curve_path = (path.parent / _string(path, "measured.curve", table["curve"])).resolve()
        if not curve_path.is_file():
            raise _fail(path, "measured.curve",
                        f"the measured FT4 curve file {curve_path} does not exist")
        curve = _read_curve(curve_path, "measured.curve")
    bfe = table.get("bfe_mJ")
    if bfe is not None:
        bfe = _number(path, "measured.bfe_mJ", bfe, positive=True)
    source = _string(path, "measured.source", table.get("source", ""))
    return Measured(bulk, curve_path, curve, bfe, source)


def _tolerances(path: Path, raw: Any) -> dict[str, float]:
    """``[targets]``: each tolerance a fraction in (0, 10), e.g. 0.05 for 5 %."""
    table = _table(path, "targets", raw)
    _check_keys(path, "targets", table, _TARGET_KEYS)
    tolerances = dict(DEFAULT_TOLERANCES)
    for key, value in table.items():
        v = _number(path, f"targets.{key}", value)
        if not 0 < v < 10:
            raise _fail(path, f"targets.{key}",
                        f"must be a fraction in (0, 10), e.g. 0.05 for 5 %, got {value!r}")
        tolerances[_TARGET_KEYS[key]] = v
    return tolerances


def load_experiment(location: str | Path) -> Experiment:
    """Read ``experiment.toml`` (or a directory holding one); every table and key is checked."""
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

    _check_keys(path, "", raw, _TOP_KEYS)
    name = _string(path, "name", raw.get("name", path.parent.name))
    description = _string(path, "description", raw.get("description", ""))
    deck = _choice(path, "deck", raw.get("deck", "ft4_bfe"), DECKS)
    preset = _choice(path, "preset", raw.get("preset", "quick"), PRESETS)
    seed = check_seed(raw.get("seed", 1), "seed", path=path)
    timeout_s = _number(path, "timeout_s", raw.get("timeout_s", 3600.0), positive=True)

    settings = _ft4(path, raw.get("ft4", {}))
    model = settings.contact_model
    fixed = _material(path, raw.get("material", {}), model)
    space = _space(path, raw.get("parameters", {}), model, fixed)
    measured = _measured(path, raw.get("measured", {}))
    tolerances = _tolerances(path, raw.get("targets", {}))
    cal = _table(path, "calibration", raw.get("calibration", {}))
    _check_keys(path, "calibration", cal, _CALIBRATION_KEYS)
    max_runs = _positive_int(path, "calibration.max_runs", cal.get("max_runs", DEFAULT_MAX_RUNS))
    smallest = _boolean(path, "calibration.smallest_design", cal.get("smallest_design", False))
    numerics = numerics_table(path, raw.get("numerics", {}))

    exp = Experiment(path.resolve(), name, description, deck, preset, seed, settings, model, fixed,
                     space, measured, timeout_s, raw, tolerances=tolerances, max_runs=max_runs,
                     smallest_design=smallest, numerics=numerics)
    # the centre of the space (the fixed values alone when there are no parameters) must be a
    # valid material; Material.build fills what neither gives with the contact model's defaults
    try:
        exp.material(exp.values_at())
    except CalibError as exc:
        raise _reraise(exc, path) from None
    _check_bond_numbers(exp, path)
    return exp


#: what a stress Bond number's SI value depends on besides the number itself
_BOND_INPUTS = ("plasticity_ratio", "youngs_modulus", "poisson_ratio", "overlap_exponent")


def _check_bond_numbers(exp: Experiment, path: Path) -> None:
    """Stress Bond numbers get SI values per preset: convert them at the experiment's preset at
    every corner of the box of the parameters they depend on, so that a value out of range stops
    the load instead of a run in the middle of a study."""
    names = [p.name for p in exp.space if CATALOGUE[p.name].sets or p.name in _BOND_INPUTS]
    if not any(CATALOGUE[n].sets for n in [*names, *exp.fixed]):
        return
    radius = PRESETS[exp.preset].sphere_radius
    for corner in itertools.product(*[(exp.space[n].low, exp.space[n].high) for n in names]):
        values = exp.values_at(dict(zip(names, corner, strict=True)))
        try:
            exp.material(values).at_size(radius, where="parameters")
        except CalibError as exc:
            at = ", ".join(f"{n} = {v:g}" for n, v in zip(names, corner, strict=True))
            raise CalibError(f"{exc.detail} (at the corner {at} of the box, preset {exp.preset})",
                             path=path, field=exc.field) from None
