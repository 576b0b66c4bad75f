"""``experiments/<name>/experiment.toml`` -> a validated, frozen ``Experiment``.

Every mistake in the file raises ``calib.errors.CalibError`` naming the file and the
field.
"""

from __future__ import annotations

import fnmatch
import itertools
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from .. import checks as ck
from ..errors import CalibError
from ..material.catalogue import CATALOGUE, check_value
from ..material.particles import MAX_SEED, check_seed
from ..material.properties import Material
from ..material.timestep import Numerics
from ..parameters import SCALES, Parameter, ParameterSpace
from ..rigs import CalibratedRig, get_rig, rig_names
from ..rigs.presets import PRESETS, sphere_radius
from .units import factor_to_si

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DEFAULT_MAX_RUNS = 24

#: the top-level tables besides the rig's own settings table (``[ft4]``)
_TOP_KEYS = (
    "name",
    "description",
    "deck",
    "preset",
    "seed",
    "timeout_s",
    "material",
    "parameters",
    "measured",
    "measurements",
    "targets",
    "calibration",
    "numerics",
)
_MEASUREMENT_KEYS = ("name", "rig", "measured", "targets")
#: a measurement's name: it prefixes the trial's columns (``slow.bfe_mJ``)
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
SEP = "."  # between a measurement's name and its own key
_NUMERICS_KEYS = ("timestep_scale", "tangential_damping")
_PARAM_KEYS = ("low", "high", "unit", "scale", "description")
_MATERIAL_TABLE_KEYS = ("value", "unit")
_CALIBRATION_KEYS = ("max_runs", "smallest_design", "strategy", "seeds")
#: how a calibration's trials seed their particle insertion: "common" (every trial at the
#: experiment's seed: common random numbers, one bed realisation's smooth surface) or "per-trial"
#: (a seed derived from the experiment's seed and the trial's point: each trial another
#: realisation, reproducible on resume)
SEED_MODES = ("common", "per-trial")
#: calib optimise's strategies: "paper" (the whole screening design, then the iterations),
#: "feasibility" (the screening stopped once a match is likelier from the model than from the
#: design's rest), "space-filling" (a Latin hypercube of k + 2 runs instead of the screening design,
#: then the feasibility strategy's iterations)
STRATEGIES = ("paper", "feasibility", "space-filling")

#: every table of the file (by its name in the reference) and the keys the loader accepts in it;
#: ``[material]`` takes the catalogue's properties; ``[targets]`` and the rigs' tables are theirs
TABLE_KEYS = {
    "": _TOP_KEYS,
    "parameters.NAME": _PARAM_KEYS,
    "material.NAME": _MATERIAL_TABLE_KEYS,
    "calibration": _CALIBRATION_KEYS,
    "numerics": _NUMERICS_KEYS,
    "measurements": _MEASUREMENT_KEYS,
}
_RIG = "a calibrated rig's name"
#: the reference's entry of each key of TABLE_KEYS (docs/reference/experiment-file.md; the types
#: and defaults not given here are the loader's, from an empty file)
KEY_DOCS: dict[str, dict[str, ck.KeyDoc]] = {
    "": {
        "name": ck.KeyDoc(
            "the experiment's name (the workspace is calib-runs/<name> by default)",
            type="string",
            default="the directory's name",
        ),
        "description": ck.KeyDoc("what the experiment is, in words"),
        "deck": ck.KeyDoc("the rig of the experiment's measurement", allowed=_RIG),
        "preset": ck.KeyDoc(
            "the fidelity preset of every run: particle size and bed (a rig may have fewer)",
            allowed=", ".join(PRESETS),
        ),
        "seed": ck.KeyDoc("the insertion seed of every run", allowed=f"[0, {MAX_SEED}]"),
        "timeout_s": ck.KeyDoc("the time-out of one run", "s", "> 0"),
        "material": ck.KeyDoc(
            "the fixed material properties (the contact model's defaults fill in the others)",
            type="table",
        ),
        "parameters": ck.KeyDoc(
            "the calibrated material properties, a table each (at most 11)", type="table"
        ),
        "measured": ck.KeyDoc(
            "the measured data of the one measurement (the rig's [measured] table); "
            "not with [[measurements]]",
            type="table",
        ),
        "measurements": ck.KeyDoc(
            "measurements calibrated together, each with its rig, settings, data and targets",
            type="array of tables",
        ),
        "targets": ck.KeyDoc(
            "the tolerance of each error, a fraction (the rig's [targets] keys)", type="table"
        ),
        "calibration": ck.KeyDoc("calib optimise's budget and strategy", type="table"),
        "numerics": ck.KeyDoc("the solver settings that are not material physics", type="table"),
    },
    "parameters.NAME": {
        "low": ck.KeyDoc("the lower bound, in unit", type="number", default="required"),
        "high": ck.KeyDoc("the upper bound, in unit", type="number", default="required"),
        "unit": ck.KeyDoc(
            "the unit of low and high (and of calib simulate --set values)",
            allowed="a spelling of the property's unit (see [material])",
            type="string",
            default="the property's SI unit",
        ),
        "scale": ck.KeyDoc(
            "the design's scale between the bounds (log: the geometric mean is the centre)",
            allowed=", ".join(SCALES),
        ),
        "description": ck.KeyDoc(
            "the parameter's label in reports", type="string", default="the property's meaning"
        ),
    },
    "material.NAME": {
        "value": ck.KeyDoc("the property's value, in unit", type="number", default="required"),
        "unit": ck.KeyDoc(
            "the unit of value",
            allowed="a spelling of the property's unit",
            type="string",
            default="the property's SI unit",
        ),
    },
    "calibration": {
        "max_runs": ck.KeyDoc(
            "calib optimise's budget of runs, the screening's included", allowed=">= 1"
        ),
        "smallest_design": ck.KeyDoc(
            "the smallest Plackett-Burman design for the parameters, not the 12-run one"
        ),
        "strategy": ck.KeyDoc(
            "paper: the whole screening design, then the iterations; feasibility: the screening "
            "stopped once a match is likelier from the model than from the design's rest; "
            "space-filling: a Latin hypercube of k + 2 runs, then the feasibility iterations",
            allowed=", ".join(STRATEGIES),
        ),
        "seeds": ck.KeyDoc(
            "common: every trial inserts its particles with the experiment's seed (one bed "
            "realisation, whose offset the posterior counts as the runs' scatter); per-trial: a "
            "seed derived from the seed and the trial's point, so that the emulators average the "
            "realisations (the posterior then counts the runs' scatter through them)",
            allowed=", ".join(SEED_MODES),
        ),
    },
    "numerics": {
        "timestep_scale": ck.KeyDoc(
            "the time-step rule's step times this (0.5: the half-step reference)",
            allowed="[0.05, 1]",
        ),
        "tangential_damping": ck.KeyDoc("LIGGGHTS' tangential_damping switch of the contact model"),
    },
    "measurements": {
        "name": ck.KeyDoc(
            "the measurement's name, the prefix of its columns in a trial (slow.bfe_mJ)",
            allowed="a letter, then letters, digits, _ or - (up to 32)",
            type="string",
            default="m1, m2, ... (its position)",
        ),
        "rig": ck.KeyDoc(
            "the measurement's rig", allowed=_RIG, type="string", default="the top-level deck"
        ),
        "measured": ck.KeyDoc("its measured data (the rig's [measured] table)", type="table"),
        "targets": ck.KeyDoc("its tolerances, over the top-level [targets]", type="table"),
    },
}


@dataclass(frozen=True)
class Measurement:
    """One measurement of the powder: a rig, its settings, its measured data and tolerances.  An
    experiment file's single ``[measured]`` table is the measurement with the empty name; each
    ``[[measurements]]`` entry has its own, which prefixes its keys in a trial's columns
    (``slow.bfe_mJ``)."""

    name: str
    rig_name: str
    settings: Any
    measured: Any
    tolerances: dict[str, float]
    #: ``[measured.uncertainty]``: per response (its own key), the measured value's standard
    #: uncertainty as ("cv", a fraction) or ("std", in the response's unit)
    uncertainty: Mapping[str, tuple[str, float]] = field(default_factory=dict)

    @cached_property
    def rig(self) -> CalibratedRig:
        """The rig as this measurement's settings configure it."""
        return get_rig(self.rig_name).configured(self.settings)

    def key(self, k: str) -> str:
        """``k`` as an experiment's trial names it: ``name.k``, or ``k`` for the unnamed one."""
        return f"{self.name}{SEP}{k}" if self.name else k

    def named(self, table: Mapping[str, Any]) -> dict[str, Any]:
        """A table of this measurement's own keys, keyed as the experiment names them."""
        return {self.key(k): v for k, v in table.items()}

    def own(self, table: Mapping[str, Any]) -> dict[str, Any]:
        """This measurement's entries of an experiment's table, under its own keys."""
        if not self.name:
            return dict(table)
        head = f"{self.name}{SEP}"
        return {k[len(head) :]: v for k, v in table.items() if k.startswith(head)}


@dataclass(frozen=True)
class Experiment:
    path: Path  # the experiment.toml
    name: str
    description: str
    preset: str
    seed: int
    material_model: str
    fixed: dict[str, float]  # SI values of the fixed material properties
    space: ParameterSpace
    timeout_s: float
    #: every measurement calibrated together, in the file's order (at least one)
    measurements: tuple[Measurement, ...]
    raw: dict[str, Any] = field(repr=False, default_factory=dict)
    max_runs: int = DEFAULT_MAX_RUNS  # [calibration]: budget of calib optimise, screening included
    smallest_design: bool = False  # [calibration]: the smallest Plackett-Burman design, not 12 runs
    strategy: str = "paper"  # [calibration]: one of STRATEGIES
    seeds: str = "common"  # [calibration]: one of SEED_MODES
    numerics: Numerics = (
        Numerics()
    )  # [numerics]: the solver settings (step scale, tangential damping)

    @property
    def directory(self) -> Path:
        return self.path.parent

    @property
    def tolerances(self) -> dict[str, float]:
        """Each error's tolerance (a fraction), keyed as the trials name them."""
        return {k: v for m in self.measurements for k, v in m.named(m.tolerances).items()}

    # what the trials of this experiment measure, over every measurement and keyed as they name it
    @cached_property
    def response_names(self) -> list[str]:
        return [m.key(r) for m in self.measurements for r in m.rig.response_names()]

    @cached_property
    def main_responses(self) -> list[str]:
        return [m.key(r) for m in self.measurements for r in m.rig.main_responses]

    @cached_property
    def plotted_responses(self) -> list[str]:
        return [m.key(r) for m in self.measurements for r in m.rig.plotted_responses]

    @cached_property
    def observable_units(self) -> dict[str, str]:
        return {m.key(r): u for m in self.measurements for r, u in m.rig.observables.items()}

    @cached_property
    def error_tolerances(self) -> dict[str, tuple[str, str]]:
        """{error: (tolerance key, label)}; a named measurement's labels carry its name."""
        return self._named("error_tolerances")

    @cached_property
    def relative_tolerances(self) -> dict[str, tuple[str, str]]:
        """{response: (tolerance key, label)} of the responses with a relative error."""
        return self._named("relative_tolerances")

    def _named(self, attribute: str) -> dict[str, tuple[str, str]]:
        return {
            m.key(k): (m.key(t), f"{m.name} {label}" if m.name else label)
            for m in self.measurements
            for k, (t, label) in getattr(m.rig, attribute).items()
        }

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


def _property(path: Path, where: str, name: str, model: str) -> None:
    """Refuse a name that is no material property of ``model``."""
    if name not in CATALOGUE:
        known = [n for n, prop in CATALOGUE.items() if model in prop.models]
        raise ck.unknown(path, where, name, known, f"{model} material property")
    if model not in CATALOGUE[name].models:
        raise ck.fail(path, ck.join(where, name), f"not a property of contact model {model!r}")


def _material_value(path: Path, name: str, value: Any) -> float:
    prop = CATALOGUE[name]
    where = f"material.{name}"
    if isinstance(value, dict):
        ck.check_keys(path, where, value, _MATERIAL_TABLE_KEYS)
        if "value" not in value:
            raise ck.fail(path, f"{where}.value", 'missing; write { value = ..., unit = "..." }')
        unit = ck.string(path, f"{where}.unit", value["unit"]) if "unit" in value else None
        f = factor_to_si(unit, prop.unit, where=f"{path}: {where}.unit")
        return ck.number(path, f"{where}.value", value["value"]) * f
    return ck.number(path, where, value)


def _material(path: Path, raw: Any, model: str) -> dict[str, float]:
    """The fixed material values (SI); the contact model's defaults fill in the others."""
    fixed: dict[str, float] = {}
    for key, value in ck.table(path, "material", raw).items():
        _property(path, "material", key, model)
        fixed[key] = _material_value(path, key, value)
        try:
            check_value(key, fixed[key])
        except CalibError as exc:
            raise ck.reraise(exc, path, f"material.{key}") from None
    return fixed


def _parameter(path: Path, pname: str, spec: Any) -> Parameter:
    where = f"parameters.{pname}"
    if not isinstance(spec, dict):
        raise ck.fail(path, where, "must be a table with low, high (and unit, scale, description)")
    ck.check_keys(path, where, spec, _PARAM_KEYS)
    for k in ("low", "high"):
        if k not in spec:
            raise ck.fail(path, f"{where}.{k}", "missing")
    prop = CATALOGUE[pname]
    unit = ck.string(path, f"{where}.unit", spec["unit"]) if "unit" in spec else prop.unit
    f = factor_to_si(unit, prop.unit, where=f"{path}: {where}.unit")
    bounds = {k: ck.number(path, f"{where}.{k}", spec[k]) * f for k in ("low", "high")}
    scale = ck.choice(path, f"{where}.scale", spec.get("scale", "linear"), SCALES)
    description = ck.string(path, f"{where}.description", spec.get("description", prop.description))
    for k, v in bounds.items():
        try:
            check_value(pname, v)
        except CalibError as exc:
            raise ck.reraise(exc, path, f"{where}.{k}") from None
    try:
        return Parameter(
            pname, bounds["low"], bounds["high"], prop.unit, scale, unit, f, description
        )
    except CalibError as exc:
        raise ck.reraise(exc, path, where) from None


def _space(path: Path, raw: Any, model: str, fixed: dict[str, float]) -> ParameterSpace:
    params = []
    table = ck.table(path, "parameters", raw)
    for pname, spec in table.items():
        _property(path, "parameters", pname, model)
        if pname in fixed:
            raise ck.fail(path, f"parameters.{pname}", "is also fixed in [material]; keep one")
        target = CATALOGUE[pname].sets
        bond = next((n for n, p in CATALOGUE.items() if p.sets == pname), None)
        for other in (target, bond):
            if other is not None and (other in fixed or other in table):
                where = "[material]" if other in fixed else "[parameters]"
                raise ck.fail(
                    path,
                    f"parameters.{pname}",
                    f"{other} in {where} sets the same property; keep one",
                )
        params.append(_parameter(path, pname, spec))
    if len(params) > 11:
        raise ck.fail(
            path,
            "parameters",
            f"{len(params)} parameters; a 12-run Plackett-Burman design takes at most 11",
        )
    return ParameterSpace(tuple(params))


def numerics_table(path: Path, raw: Any) -> Numerics:
    """A ``[numerics]`` table (of an experiment or a calibrated.toml) -> Numerics; errors name
    ``path``."""
    table = ck.table(path, "numerics", raw)
    ck.check_keys(path, "numerics", table, _NUMERICS_KEYS)
    kwargs: dict[str, Any] = {}
    if "timestep_scale" in table:
        kwargs["timestep_scale"] = ck.number(
            path, "numerics.timestep_scale", table["timestep_scale"], positive=True
        )
    if "tangential_damping" in table:
        kwargs["tangential_damping"] = ck.boolean(
            path, "numerics.tangential_damping", table["tangential_damping"]
        )
    numerics = Numerics(**kwargs)
    try:
        numerics.validate()
    except CalibError as exc:
        raise ck.reraise(exc, path) from None
    return numerics


#: the reference's entry of every ``[targets]`` key (``<error's tolerance>_tolerance``)
TARGET_DOC = ck.KeyDoc("the tolerance of the {label} error, a fraction (0.05: 5 %)", "-", "(0, 10)")


def _tolerances(path: Path, raw: Any, defaults: dict[str, float]) -> dict[str, float]:
    """``[targets]``: each tolerance a fraction in (0, 10), e.g. 0.05 for 5 %, over the rig's
    defaults."""
    table = ck.table(path, "targets", raw)
    keys = {f"{k}_tolerance": k for k in defaults}
    ck.check_keys(path, "targets", table, keys)
    tolerances = dict(defaults)
    for key, value in table.items():
        v = ck.number(path, f"targets.{key}", value)
        if not 0 < v < 10:
            raise ck.fail(
                path,
                f"targets.{key}",
                f"must be a fraction in (0, 10), e.g. 0.05 for 5 %, got {value!r}",
            )
        tolerances[keys[key]] = v
    return tolerances


def _calibrated(path: Path, where: str, deck: str) -> CalibratedRig:
    rig = get_rig(deck)
    if not isinstance(rig, CalibratedRig):
        raise ck.fail(path, where, f"the {deck} rig cannot be calibrated against measurements")
    return rig


def _settings_tables(raw: dict, deck: str) -> list[str]:
    """The settings tables the top level may hold: the experiment's rig's and every
    measurement's."""
    names = {deck}
    for m in raw.get("measurements", []) if isinstance(raw.get("measurements"), list) else []:
        if isinstance(m, dict) and isinstance(m.get("rig"), str) and m["rig"] in rig_names():
            names.add(m["rig"])
    return [
        get_rig(n).settings_table for n in sorted(names) if isinstance(get_rig(n), CalibratedRig)
    ]


#: the settings every rig's table holds that describe the particles (one material: the same in all)
PARTICLE_KEYS = ("contact_model", "particle_shape", "aspect_ratio")


def measured_and_uncertainty(
    path: Path, where: str, table: dict[str, Any], rig: CalibratedRig
) -> tuple[dict[str, Any], dict[str, tuple[str, float]]]:
    """A ``[measured]`` table without its ``uncertainty`` sub-table, and that sub-table checked:
    each key a response of the rig (or a pattern of them, ``compressibility_pct_at_*``), each
    value the measured value's standard uncertainty, a coefficient of variation (a number, or
    ``{ cv = 0.05 }``) or a standard deviation in the response's unit (``{ std = 0.02 }``)."""
    table = dict(table)
    given = ck.table(path, f"{where}.uncertainty", table.pop("uncertainty", {}))
    names = rig.response_names()
    out: dict[str, tuple[str, float]] = {}
    for key, value in given.items():
        field_ = f"{where}.uncertainty.{key}"
        matched = fnmatch.filter(names, key)
        if not matched:
            raise ck.fail(
                path,
                field_,
                f"no response of the {rig.name} rig is called {key!r}; it has " + ", ".join(names),
            )
        if isinstance(value, dict):
            ck.check_keys(path, field_, value, ("cv", "std"))
            if len(value) != 1:
                raise ck.fail(path, field_, "give one of cv (a fraction) or std (its unit)")
            kind, number = next(iter(value.items()))
        else:
            kind, number = "cv", value
        number = ck.number(
            path, f"{field_}.{kind}" if isinstance(value, dict) else field_, number, positive=True
        )
        if kind == "cv" and number >= 1:
            raise ck.fail(
                path, field_, f"a coefficient of variation of {number:g} is not a fraction below 1"
            )
        for name in matched:
            out[name] = (kind, number)
    return table, out


def _measurements(path: Path, raw: dict, deck: str) -> tuple[Measurement, ...]:
    """``[[measurements]]``: each names its rig (default: ``deck``), overrides the rig's settings
    of the top-level table in its own (``[measurements.ft4]``), and holds its ``measured`` data and
    its ``targets`` (over the top-level ``[targets]``).  A measurement of another rig than the
    first's takes the first's particle settings (``PARTICLE_KEYS``) unless its table gives them."""
    if "measurements" not in raw:
        return ()
    entries = raw["measurements"]
    if (
        not isinstance(entries, list)
        or not entries
        or not all(isinstance(m, dict) for m in entries)
    ):
        raise ck.fail(
            path, "measurements", "must be an array of tables ([[measurements]]), at least one"
        )
    if "measured" in raw:
        raise ck.fail(
            path,
            "measured",
            "give the measured data in [[measurements]] or in [measured], not both",
        )
    out: list[Measurement] = []
    top_targets = ck.table(path, "targets", raw.get("targets", {}))
    known_anywhere: set[str] = set()
    first_table, first_merged = "", {}
    for i, entry in enumerate(entries, start=1):
        where = f"measurements[{i}]"
        rig_name = ck.choice(path, f"{where}.rig", entry.get("rig", deck), rig_names())
        rig = _calibrated(path, f"{where}.rig", rig_name)
        ck.check_keys(path, where, entry, (*_MEASUREMENT_KEYS, rig.settings_table))
        mname = ck.string(path, f"{where}.name", entry.get("name", f"m{i}"))
        if not _NAME.match(mname):
            raise ck.fail(
                path,
                f"{where}.name",
                f"{mname!r}: a letter, then letters, digits, _ or - (up to 32)",
            )
        if any(m.name == mname for m in out):
            raise ck.fail(path, f"{where}.name", f"{mname!r} names two measurements")
        table = rig.settings_table
        shared = ck.table(path, table, raw.get(table, {}))
        own = ck.table(path, f"{where}.{table}", entry.get(table, {}))
        merged = {**shared, **own}
        if out and table != first_table:
            # the particles are the material's: another rig's measurement takes the first one's
            merged = {**{k: first_merged[k] for k in PARTICLE_KEYS if k in first_merged}, **merged}
        if not out:
            first_table, first_merged = table, merged
        try:
            settings = rig.load_settings(path, merged)
            rig = rig.configured(settings)
            measured_table, uncertainty = measured_and_uncertainty(
                path,
                f"{where}.measured",
                ck.table(path, f"{where}.measured", entry.get("measured", {})),
                rig,
            )
            measured = rig.load_measurement(path, measured_table)
            own_targets = ck.table(path, f"{where}.targets", entry.get("targets", {}))
            # the file's [targets] holds the tolerances of every measurement: each takes its own
            known = {f"{k}_tolerance" for k in rig.default_tolerances}
            known_anywhere |= known
            shared_targets = {k: v for k, v in top_targets.items() if k in known}
            tolerances = _tolerances(
                path, {**shared_targets, **own_targets}, rig.default_tolerances
            )
        except CalibError as exc:
            raise CalibError(
                exc.detail, path=path, field=f"{where}.{exc.field}" if exc.field else where
            ) from None
        out.append(Measurement(mname, rig_name, settings, measured, tolerances, uncertainty))
    ck.check_keys(path, "targets", top_targets, sorted(known_anywhere))
    first = out[0].settings
    for m in out[1:]:
        for attr in PARTICLE_KEYS:
            if getattr(m.settings, attr, None) != getattr(first, attr, None):
                raise ck.fail(
                    path,
                    f"measurements[{out.index(m) + 1}]",
                    f"its {attr} differs from the first measurement's: the measurements are "
                    "of one material",
                )
    return tuple(out)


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

    deck = ck.choice(path, "deck", raw.get("deck", "ft4_bfe"), rig_names())
    rig = _calibrated(path, "deck", deck)
    ck.check_keys(path, "", raw, (*_TOP_KEYS, *_settings_tables(raw, deck)))
    name = ck.string(path, "name", raw.get("name", path.parent.name))
    description = ck.string(path, "description", raw.get("description", ""))
    preset = ck.choice(path, "preset", raw.get("preset", "quick"), PRESETS)
    seed = check_seed(raw.get("seed", 1), "seed", path=path)
    timeout_s = ck.number(path, "timeout_s", raw.get("timeout_s", 3600.0), positive=True)

    measurements = _measurements(path, raw, deck)
    for rig_name in [m.rig_name for m in measurements] or [deck]:
        presets = get_rig(rig_name).presets
        if presets and preset not in presets:
            raise ck.fail(
                path,
                "preset",
                f"the {rig_name} rig has no {preset!r} preset; it has {', '.join(presets)}",
            )
    if measurements:
        settings = measurements[0].settings
    else:
        settings = rig.load_settings(
            path, ck.table(path, rig.settings_table, raw.get(rig.settings_table, {}))
        )
        rig = rig.configured(settings)
    model = settings.contact_model
    fixed = _material(path, raw.get("material", {}), model)
    space = _space(path, raw.get("parameters", {}), model, fixed)
    if not measurements:  # the file's one [measured] table: the measurement without a name
        measured_table, uncertainty = measured_and_uncertainty(
            path, "measured", ck.table(path, "measured", raw.get("measured", {})), rig
        )
        measured = rig.load_measurement(path, measured_table)
        tolerances = _tolerances(path, raw.get("targets", {}), rig.default_tolerances)
        measurements = (Measurement("", deck, settings, measured, tolerances, uncertainty),)
    cal = ck.table(path, "calibration", raw.get("calibration", {}))
    ck.check_keys(path, "calibration", cal, _CALIBRATION_KEYS)
    max_runs = ck.positive_int(path, "calibration.max_runs", cal.get("max_runs", DEFAULT_MAX_RUNS))
    smallest = ck.boolean(path, "calibration.smallest_design", cal.get("smallest_design", False))
    strategy = ck.choice(path, "calibration.strategy", cal.get("strategy", "paper"), STRATEGIES)
    seeds = ck.choice(path, "calibration.seeds", cal.get("seeds", "common"), SEED_MODES)
    numerics = numerics_table(path, raw.get("numerics", {}))

    exp = Experiment(
        path.resolve(),
        name,
        description,
        preset,
        seed,
        model,
        fixed,
        space,
        timeout_s,
        measurements,
        raw,
        max_runs=max_runs,
        smallest_design=smallest,
        strategy=strategy,
        seeds=seeds,
        numerics=numerics,
    )
    # the centre of the space (the fixed values alone when there are no parameters) must be a
    # valid material; Material.build fills what neither gives with the contact model's defaults
    try:
        exp.material(exp.values_at())
    except CalibError as exc:
        raise ck.reraise(exc, path) from None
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
    radius = sphere_radius(exp.preset)
    for corner in itertools.product(*[(exp.space[n].low, exp.space[n].high) for n in names]):
        values = exp.values_at(dict(zip(names, corner, strict=True)))
        try:
            exp.material(values).at_size(radius, where="parameters")
        except CalibError as exc:
            at = ", ".join(f"{n} = {v:g}" for n, v in zip(names, corner, strict=True))
            raise CalibError(
                f"{exc.detail} (at the corner {at} of the box, preset {exp.preset})",
                path=path,
                field=exc.field,
            ) from None
