"""``calibrated.toml``: written by ``calib optimise`` (the best trial's parameters and full
material, the numerics, the fit, one uncertainty band per parameter), its band replaced by ``calib
posterior``'s, and read back (its material, numerics and parameters) by every command that runs a
calibrated powder; and the material of any source such a command takes (an experiment directory
or a calibrated.toml).

The ``[uncertainty]`` table holds one band per parameter and one verdict of identification
(``not_identified``): the posterior's once ``calib posterior`` has run (90 % interval and median),
before that the screening estimate of a linear response model around the best trial (95 %),
labelled by its ``source``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import tomlkit

from ..config.experiment import load_experiment, numerics_table
from ..errors import CalibError
from ..material.adhesion import bond_of
from ..material.catalogue import CATALOGUE, CONTACT_MODELS, check_value
from ..material.properties import Material
from ..material.timestep import Numerics
from ..rigs.presets import sphere_radius
from ..runs.workspace import atomic_write_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

CALIBRATED = "calibrated.toml"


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
        raise CalibError(
            f"contact_model must be one of {CONTACT_MODELS}, got {model!r}",
            path=path,
            field="contact_model",
        )
    table = raw.get("material")
    if not isinstance(table, dict) or not table:
        raise CalibError(
            "missing [material] table of SI property values", path=path, field="material"
        )
    values: dict[str, float] = {}
    for name, value in table.items():
        where = f"material.{name}"
        if name not in CATALOGUE:
            raise CalibError(
                f"unknown material property; known: {', '.join(sorted(CATALOGUE))}",
                path=path,
                field=where,
            )
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise CalibError(
                f"must be a finite number (SI, {CATALOGUE[name].unit}), got {value!r}",
                path=path,
                field=where,
            )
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
    return MaterialSource(
        material, load_numerics_toml(source), 1, None if preset is None else str(preset)
    )


@dataclass(frozen=True)
class Band:
    """One uncertainty band per parameter (SI), where it came from and its level, and the
    parameters the data do not identify."""

    source: str  # "screening estimate" or "posterior"
    level: float
    bounds: dict[str, tuple[float, float]]
    not_identified: tuple[str, ...] = ()
    median: dict[str, float] = field(default_factory=dict)

    @property
    def comment(self) -> str:
        if self.source == "posterior":
            return (
                f"calib posterior: the {self.level * 100:g} % interval and the median of each "
                "parameter, experiment's units"
            )
        return (
            f"screening estimate: the {self.level * 100:g} % band of each parameter from a linear "
            "response model around the best run, experiment's units (calib posterior replaces it)"
        )


def calibrated_values(experiment, spec: dict) -> dict[str, float]:
    """The calibrated parameters' values (SI) of a run: read from its material, and a stress Bond
    number recovered from the SI value it set at the run's particle size."""
    out = {}
    for p in experiment.space:
        if CATALOGUE[p.name].sets is None:
            out[p.name] = float(spec["material"][p.name])
        else:
            out[p.name] = bond_of(
                p.name, spec["material"], spec["contact_model"], sphere_radius(spec["preset"])
            )
    return out


def write_calibrated(
    path: Path,
    experiment,
    *,
    run_id: str,
    run_dirs: Sequence[Path],
    converged: bool,
    errors: Mapping[str, float],
    responses: Mapping[str, float],
    tolerances: Mapping[str, float],
    band: Band | None,
) -> None:
    """``calibrated.toml`` (tomlkit): floats exactly; an error without a target is a comment, not
    nan."""
    spec = json.loads(
        (Path(run_dirs[0]) / "spec.json").read_text()
    )  # every run of the trial has its material
    doc = tomlkit.document()
    doc.add(
        tomlkit.comment(
            "calibrated by calib optimise: the best run of the calibration and its full material"
        )
    )
    doc.add(tomlkit.comment(f"experiment {experiment.path}"))
    doc.add("contact_model", str(spec["contact_model"]))
    doc.add("run_id", str(run_id))
    if "measurements" in experiment.raw:
        doc.add("run_ids", [str(Path(d).name) for d in run_dirs])  # one per measurement
    doc.add("converged", bool(converged))
    doc.add("preset", str(spec["preset"]))
    doc.add(tomlkit.nl())
    values = calibrated_values(experiment, spec)
    bonds = {CATALOGUE[name].sets: name for name in values if CATALOGUE[name].sets}
    material = tomlkit.table().comment(
        "SI units, every property of the contact model; a calibrated stress Bond number stands for "
        "the SI property it sets, so that the material scales with the particle size"
    )
    for k, v in sorted(spec["material"].items()):
        if k in bonds:
            material.add(bonds[k], float(values[bonds[k]]))
        elif not (k.endswith("_wall") and k[:-5] in bonds and v == spec["material"][k[:-5]]):
            material.add(
                k, float(v)
            )  # (a wall twin that followed a Bond number's target follows it again)
    parameters = tomlkit.table().comment("the calibrated parameters, in the experiment's units")
    for p in experiment.space:
        value = tomlkit.item(float(values[p.name]) / p.display_factor)
        parameters.add(p.name, value.comment(p.display_unit or p.unit))
    fit = tomlkit.table().comment(
        "errors of the best run against the measured targets, and the tolerances"
    )
    for k in experiment.error_tolerances:
        v = float(errors[k])
        if math.isfinite(v):
            fit.add(k, v)
        else:
            fit.add(tomlkit.comment(f"{k}: no target"))
    for k, v in tolerances.items():
        fit.add(f"tolerance_{k}", float(v))
    for k in experiment.main_responses:
        fit.add(k, float(responses[k]))
    numerics = tomlkit.table().comment(
        "the solver settings the runs used (calib dosing run uses them too)"
    )
    for k, v in Numerics.of(spec.get("numerics")).as_dict().items():
        numerics.add(k, v)
    for name, table in (
        ("material", material),
        ("parameters", parameters),
        ("numerics", numerics),
        ("uncertainty", _band_table(experiment, band)),
        ("fit", fit),
    ):
        doc.add(name, table)
    atomic_write_text(Path(path), tomlkit.dumps(doc))


def replace_band(path: Path, experiment, band: Band) -> None:
    """``calibrated.toml`` with its ``[uncertainty]`` table replaced by ``band``."""
    doc = tomlkit.parse(Path(path).read_text())
    for old in ("uncertainty", "identifiability", "posterior"):
        if old in doc:
            del doc[old]
    doc.add("uncertainty", _band_table(experiment, band))
    atomic_write_text(Path(path), tomlkit.dumps(doc))


def _band_table(experiment, band: Band | None):
    table = tomlkit.table()
    if band is None:
        return table.comment("no uncertainty band (see the notes of calib optimise)")
    table.comment(band.comment)
    table.add("source", band.source)
    table.add("level", float(band.level))
    for p in experiment.space:
        if p.name in band.bounds:
            lo, hi = band.bounds[p.name]
            table.add(p.name, [float(lo) / p.display_factor, float(hi) / p.display_factor])
    if band.median:
        median = tomlkit.inline_table()
        median.update(
            {
                p.name: float(band.median[p.name]) / p.display_factor
                for p in experiment.space
                if p.name in band.median
            }
        )
        table.add("median", median)
    table.add("not_identified", [str(n) for n in band.not_identified])
    return table


def load_parameters(path: Path, experiment) -> dict[str, float]:
    """The calibrated parameters (SI) of a ``calibrated.toml`` (``calib noise --at best``)."""
    path = Path(path)
    if not path.is_file():
        raise CalibError(f"no {path.name} here", path=path)
    try:
        given = tomllib.loads(path.read_text()).get("parameters", {})
    except tomllib.TOMLDecodeError as exc:
        raise CalibError(f"malformed TOML: {exc}", path=path) from None
    missing = [p.name for p in experiment.space if p.name not in given]
    if missing:
        raise CalibError(f"no value for {', '.join(missing)}", path=path, field="parameters")
    return {p.name: float(given[p.name]) * p.display_factor for p in experiment.space}
