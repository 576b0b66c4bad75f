"""A ``calibrated.toml`` (written by ``calib optimise``) read back: its material and its
``[numerics]``; and the material of any source a rig that runs a powder takes (the dosing wheel, a
single contact): an experiment directory or a calibrated.toml."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..config.experiment import load_experiment, numerics_table
from ..errors import CalibError
from ..material.catalogue import CATALOGUE, CONTACT_MODELS, check_value
from ..material.properties import Material
from ..material.timestep import Numerics

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def load_material_toml(path: Path) -> Material:
    """``calibrated.toml`` -> Material; a CalibError names the file and the field on bad input."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise CalibError("file not found", path=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise CalibError(f"not valid TOML: {exc}", path=path) from None
    model = raw.get("contact_model")
    if model not in CONTACT_MODELS:
        raise CalibError(f"contact_model must be one of {CONTACT_MODELS}, got {model!r}", path=path, field="contact_model")
    table = raw.get("material")
    if not isinstance(table, dict) or not table:
        raise CalibError("missing [material] table of SI property values", path=path, field="material")
    values: dict[str, float] = {}
    for name, value in table.items():
        where = f"material.{name}"
        if name not in CATALOGUE:
            raise CalibError(f"unknown material property; known: {', '.join(sorted(CATALOGUE))}", path=path, field=where)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise CalibError(f"must be a finite number (SI, {CATALOGUE[name].unit}), got {value!r}", path=path, field=where)
        values[name] = float(value)
    try:
        return Material.build(model, values, where="material")
    except CalibError as exc:
        raise CalibError(exc.detail, path=path, field=exc.field) from None


def load_numerics_toml(path: Path) -> Numerics:
    """The ``[numerics]`` a calibrated.toml was made with (the defaults when it has none)."""
    path = Path(path)
    return numerics_table(path, tomllib.loads(path.read_text()).get("numerics", {}))


@dataclass(frozen=True)
class MaterialSource:
    """A powder to run: its material (SI), numerics, first insertion seed and preset (None: the
    source names none)."""

    material: Material
    numerics: Numerics = field(default_factory=Numerics)
    seed: int = 1
    preset: str | None = None


def material_source(source: Path, assignments: list[str] | None = None) -> MaterialSource:
    """An experiment directory (or its experiment.toml): its material at the centre of its box with
    ``NAME=VALUE`` overrides (``Experiment.parse_set``: a parameter in the experiment's unit), its
    numerics, seed and preset.  A calibrated.toml: its material with overrides in SI units, its
    numerics and its ``preset``."""
    source = Path(source)
    assignments = list(assignments or [])
    if source.is_dir() or source.name == "experiment.toml":
        exp = load_experiment(source)
        material = exp.material(exp.values_at(exp.parse_set(assignments)))
        return MaterialSource(material, exp.numerics, exp.seed, exp.preset)
    if not source.is_file():
        raise CalibError("no such experiment directory or calibrated.toml", path=source)
    material = load_material_toml(source)
    overrides: dict[str, float] = {}
    for item in assignments:
        name, sep, text = item.partition("=")
        name = name.strip()
        try:
            value = float(text) if sep else None
        except ValueError:
            value = None
        if value is None:
            raise CalibError(f"--set expects NAME=VALUE (SI units), got {item!r}", field="--set")
        overrides[name] = check_value(name, value, where=f"--set {name}")
    if overrides:
        material = material.replaced(overrides)
    preset = tomllib.loads(source.read_text()).get("preset")
    return MaterialSource(material, load_numerics_toml(source), 1, None if preset is None else str(preset))
