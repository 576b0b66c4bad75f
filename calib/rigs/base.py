"""What every rig shares: the rig interface (the registry is in ``calib.rigs``), a run's
outputs merged into ``result.json`` (written last, atomically), the deck's ``CALIB`` marker lines.

A rig is one instrument or test (the FT4 BFE test, the dosing wheel).  The core (runs, designs,
response models, the calibration loop, reports) knows a rig only through ``Rig`` and
``get_rig``; no module outside ``calib.rigs`` imports a rig's package.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .. import __version__
from .. import checks as ck
from ..errors import CalibError
from ..fields.dumps import read_dump
from ..material.catalogue import CONTACT_MODELS
from ..material.particles import SHAPES, spheres
from ..material.properties import Material
from ..material.timestep import Numerics
from ..runs import liggghts
from ..runs.spec import run_id
from ..runs.workspace import RESULT, atomic_write_json
from .geometry import mesh_digest
from .render import template_version


def template_dir_of(spec: dict) -> Path | None:
    """The user template directory a spec was made with (None: the packaged templates)."""
    where = (spec.get("paths") or {}).get("templates")
    return Path(where) if where else None


def calib_lines(run_dir: Path) -> dict[str, list[str]]:
    """``CALIB key ...`` marker lines the deck prints, from the screen file.  A last line without
    its newline is one LIGGGHTS did not finish (a killed run): it is left out, so that a marker
    cut to its key, or to part of its values, is no marker."""
    out: dict[str, list[str]] = {}
    path = run_dir / liggghts.SCREEN
    if not path.is_file():
        return out
    text = path.read_text(errors="replace")
    for line in text[: text.rfind("\n") + 1].splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] == "CALIB":
            out[parts[1]] = parts[2:]
    return out


def single_frame(path: Path, fail) -> dict | None:
    """The columns of the one frame of a dump a deck writes once (``split.dump``, ``heap.dump``),
    or None, the run failed (``fail(reason)``), when LIGGGHTS did not finish it: an empty file, a
    frame cut short by a killed run."""
    try:
        frames = read_dump(path, strict=True)
    except CalibError as exc:
        fail(f"{path.name} is unreadable: {exc.detail}")
        return None
    if len(frames) != 1:
        fail(f"{path.name} holds {len(frames)} frames, not the one the deck writes")
        return None
    return frames[0].data


def record(
    run_dir: Path, spec: dict, outcome: liggghts.Outcome, result: dict, started: float, **extra
) -> dict:
    """Merge the process outcome into the parsed result and write ``result.json`` last, atomically.

    A run that failed as a process is failed whatever its outputs say; its reason is the ERROR
    line (or the time-out), else the parser's own reason.
    """
    if not outcome.ok:
        result["status"] = "failed"
        result["reason"] = outcome.error or result.get("reason") or "LIGGGHTS failed"
    result.update(
        {
            "run_id": run_id(spec),
            "wall_time_s": round(outcome.wall_time_s, 3),
            "returncode": outcome.returncode,
            "started_at": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(started)),
            "calib_version": __version__,
            **extra,
        }
    )
    atomic_write_json(Path(run_dir) / RESULT, _finite_or_none(result))
    return result


def _finite_or_none(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        elif isinstance(v, dict):
            out[k] = _finite_or_none(v)
        else:
            out[k] = v
    return out


def run_spec(
    material: Material,
    *,
    deck: str,
    result_version: int,
    template: str,
    settings_key: str,
    settings: dict,
    build: str,
    preset: str,
    seed: int,
    numerics: Numerics,
    sphere_radius: float,
    template_dir: Path | None,
    plan_of: Callable[[dict], object],
    meshes_of: Callable[[object], Iterable],
    extra: dict | None = None,
    where: str = "material",
) -> dict:
    """A rig's run spec: the rig, its versions, the LIGGGHTS build, the preset and seed, the rig's
    settings (under ``settings_key``), the material at the preset's particle size (stress Bond
    numbers become SI values there), the numerics, ``extra`` and, ignored by the run id, where the
    templates are; then every number the deck is built from (``plan_of(spec).summary()``) and its
    meshes' digest, so that a change in how calib derives them never reuses results of old decks."""
    material = material.at_size(sphere_radius, where=where)
    spec = {
        "deck": deck,
        "result_version": result_version,
        "template_version": template_version(template, template_dir),
        "liggghts": build,
        "preset": preset,
        "seed": seed,
        settings_key: settings,
        **(extra or {}),
        "contact_model": material.model,
        "material": dict(sorted(material.values.items())),
        "numerics": numerics.as_dict(),
        "paths": {"templates": str(Path(template_dir).resolve()) if template_dir else None},
    }
    plan = plan_of(spec)
    spec["plan"] = plan.summary()
    spec["meshes"] = mesh_digest(meshes_of(plan))
    return spec


def finite(v) -> bool:
    """A finite number (not a bool, not None)."""
    return (
        v is not None
        and isinstance(v, (int, float))
        and not isinstance(v, bool)
        and math.isfinite(v)
    )


def column(responses, key: str, rows: int) -> np.ndarray:
    """A response's values over the rows (NaN where not finite, all NaN where absent)."""
    v = responses.get(key)
    if v is None:
        return np.full(rows, np.nan)
    v = np.asarray(v, dtype=float)
    return np.where(np.isfinite(v), v, np.nan)


def relative_error(responses, key: str, targets, rows: int) -> np.ndarray:
    """|sim - target| / |target| per row (NaN without a non-zero target or a finite response)."""
    target = targets.get(key)
    if target is None or target == 0:
        return np.full(rows, np.nan)
    return np.abs(column(responses, key, rows) - target) / abs(target)


def curve_nrmse(responses, keys, targets, rows: int) -> np.ndarray:
    """The RMS over a curve's points of (sim - target) over the RMS of the targets, per row, on the
    points that have a target (NaN where a point's response is not finite, or none has one)."""
    keys = [k for k in keys if k in targets]
    if not keys:
        return np.full(rows, np.nan)
    sim = np.column_stack([column(responses, k, rows) for k in keys])
    ref = np.array([targets[k] for k in keys], dtype=float)
    scale = max(np.sqrt(np.mean(ref**2)), 1e-30)
    return np.sqrt(np.mean((sim - ref) ** 2, axis=1)) / scale


def check_count(seconds: float, interval: float) -> int:
    """How many checks every ``interval`` (s) a deck makes in ``seconds`` (at least one)."""
    return max(1, int(math.ceil(seconds / interval)))


def fill_checks(
    marks: dict[str, list[str]], n_particles: int, per_body: int, max_settle_time: float, fail
) -> None:
    """The checks every filled deck's parse makes: the deck reached its end, every particle was
    inserted, the fill settled (``fail(reason)`` for each that did not)."""
    if "done" not in marks:
        fail("the deck did not reach its end")
    inserted = int(marks["inserted_atoms"][0]) if "inserted_atoms" in marks else None
    if inserted is not None and inserted < per_body * n_particles:
        fail(f"only {inserted // per_body} of {n_particles} particles could be inserted")
    if "settled" in marks and marks["settled"][0] != "1":
        fail(f"the fill did not settle within {max_settle_time:g} s")


#: the reference's entry of the particle keys of every calibration rig's settings table
PARTICLE_DOCS = {
    "particle_shape": ck.KeyDoc("the particles' shape", allowed=", ".join(SHAPES)),
    "aspect_ratio": ck.KeyDoc("a bi-sphere's length over its width", allowed="(1, 2)"),
    "contact_model": ck.KeyDoc("the contact model", allowed=", ".join(CONTACT_MODELS)),
}


def load_settings_table(path: Path, name: str, raw, keys: dict, cls, *, list_hint: str = ""):
    """A rig's settings table of an experiment file (``[heap]``), checked: ``keys`` maps each TOML
    key to (the settings' attribute, its kind): ``None`` a string, ``bool``, ``int`` (positive),
    ``("list", factor)`` a list of positive numbers each times factor, or a number's factor to SI.
    The settings validate themselves; the contact model must be one calib knows.  Every mistake is
    one ``calib.errors.CalibError`` naming the file and the field."""

    table = ck.table(path, name, raw)
    ck.check_keys(path, name, table, keys)
    kwargs = {}
    for key, value in table.items():
        attr, kind = keys[key]
        where = f"{name}.{key}"
        if kind is None:
            kwargs[attr] = ck.string(path, where, value)
        elif kind is bool:
            kwargs[attr] = ck.boolean(path, where, value)
        elif kind is int:
            kwargs[attr] = ck.positive_int(path, where, value)
        elif isinstance(kind, tuple):
            if not isinstance(value, list) or not value:
                raise ck.fail(path, where, f"must be a list of {list_hint}, got {value!r}")
            kwargs[attr] = tuple(
                ck.number(path, f"{where}[{i}]", v, positive=True) * kind[1]
                for i, v in enumerate(value, 1)
            )
        else:
            kwargs[attr] = ck.number(path, where, value) * kind
    settings = cls(**kwargs)
    try:
        settings.validate()
    except CalibError as exc:
        raise ck.reraise(exc, path) from None
    if settings.contact_model not in CONTACT_MODELS:
        raise ck.fail(
            path,
            f"{name}.contact_model",
            f"must be one of {', '.join(CONTACT_MODELS)}, got {settings.contact_model!r}",
        )
    return settings


class Rig:
    """One instrument or test, as the core sees it.

    Running (every rig):

    - ``name``: the rig's name, ``spec["deck"]`` of its runs (part of every run id);
    - ``outputs``: the files a run of it writes (removed before a run is started again);
    - ``observables``: ``{response name: unit}`` of what a run measures;
    - ``presets``: ``{name: preset}``, its table of the fidelity presets (particle size, bed,
      outputs);
    - ``plan_from_spec(spec)``: every derived number of a run (``plan.summary()`` is in the spec and
      so in the run id);
    - ``write(run_dir, plan, template_dir)``: the rendered deck and its meshes;
    - ``silent_steps(plan)``: the most steps the deck runs without printing (for the stall watch);
    - ``parse(run_dir, spec, plan=None)``: the run directory -> its result (status, reason,
      observables); a pure function of the files that never raises: a failure is a result;
    - ``progress_total(plan)``, ``watch(run_dir)``: optional, a finer status line of one run;
    - ``describe(result)``: optional, the lines ``calib simulate`` prints of a result.

    ``execute`` (render, run LIGGGHTS, parse, write ``result.json`` last) is the same for every
    rig.  A rig calibrated against measurements (``CalibratedRig``) gives more.
    """

    name: str = ""
    label: str = ""  # how a person names it (progress lines); the name when empty
    outputs: tuple[str, ...] = ()
    observables: dict[str, str] = {}
    #: ``{preset name: what it means for this rig's deck}``: the presets a user can choose (empty:
    #: the rig takes any of calib's preset names, calib.rigs.presets)
    presets: dict = {}

    def spec(
        self,
        settings,
        material: Material,
        *,
        preset: str,
        seed: int,
        numerics: Numerics,
        build: str,
        template_dir: Path | None = None,
    ) -> dict:
        raise NotImplementedError

    def plan_from_spec(self, spec: dict):
        raise NotImplementedError

    def write(self, run_dir: Path, plan, template_dir: Path | None = None) -> Path:
        raise NotImplementedError

    def silent_steps(self, plan) -> int:
        raise NotImplementedError

    def parse(self, run_dir: Path, spec: dict, plan=None) -> dict:
        raise NotImplementedError

    def spheres(self, plan) -> int:
        """The spheres a run inserts (the stall watch scales with it): its particles times the
        spheres per particle of its shape."""
        return spheres(plan)

    def configured(self, settings) -> Rig:
        """The rig as the experiment's settings make it (what it measures may depend on them): this
        one unless the rig says otherwise."""
        return self

    def describe(self, result: dict) -> list[str]:
        """Lines ``calib simulate`` prints of a result (its status and wall time come anyway)."""
        return []

    def progress_total(self, plan) -> int:
        """How many steps of progress ``watch`` counts to (one: no finer progress)."""
        return 1

    def watch(self, run_dir: Path) -> tuple[str, int]:
        """The stage a running deck has reached and the progress made, from its files so far."""
        return "running", 0

    def execute(
        self,
        run_dir: Path,
        spec: dict,
        binary: str,
        *,
        timeout_s: float | None = None,
        mpi: int = 1,
        cancel=None,
    ) -> dict:
        """Render, run and parse one run; ``result.json`` last (see ``calib.runner.execute``)."""
        run_dir = Path(run_dir)
        started = time.time()
        plan = self.plan_from_spec(spec)
        self.write(run_dir, plan, template_dir_of(spec))
        for pattern in self.outputs:
            for stale in run_dir.glob(pattern):
                stale.unlink(missing_ok=True)
        stall = liggghts.stall_limit(self.silent_steps(plan), self.spheres(plan))
        outcome = liggghts.run(
            binary, run_dir, timeout_s=timeout_s, mpi=mpi, cancel=cancel, stall_s=stall
        )
        return record(
            run_dir, spec, outcome, self.parse(run_dir, spec, plan), started, mpi_ranks=mpi
        )


class CalibratedRig(Rig):
    """A rig whose runs are compared with measured data: the calibration loop's side of a rig.

    - ``settings_table``: the experiment file's table of the rig's settings (``[ft4]``);
    - ``load_settings(path, table)`` and ``load_measurement(path, table)``: that table and the
      ``[measured]`` one, checked (every mistake one ``calib.errors.CalibError``);
    - ``settings_keys``, ``measured_keys``: the keys those tables accept; ``settings_docs``,
      ``measured_docs``: what the reference says of each (meaning, unit, values allowed);
    - ``targets(measured, settings, preset)``: the measured numbers, keyed like the responses;
    - ``response_names()``, ``responses(result)``: the numbers a response model is fitted to;
    - ``errors(responses, targets)``: each error (a fraction), keyed like ``error_tolerances``,
      which maps an error to its tolerance key in ``[targets]`` and a label;
    - ``residual_terms(targets, tolerances, known)``: (response, target, scale) per residual the
      loop minimises, the scale being the tolerance in response units;
    - ``relative_tolerances``: ``{response: (tolerance key, label)}`` of the responses whose error
      is relative (the loop compares their run-to-run scatter with the tolerance);
    - ``fingerprint(settings)``: the rig's settings, for the calibration's fingerprint;
    - ``twin_measurement(run_dir, result, out_dir)``: a run as a twin experiment's ``[measured]``
      table (files it names written to ``out_dir``); ``twin_curves``: the run's CSV files it
      reads (a twin of K replicates averages these row by row);
    - ``simulated_targets(measured)``: the targets that are themselves one simulation;
    - ``plot_calibration(root, history, best_dir, measured, targets, tol)``: the rig's plots of
      a calibration (the best run over the measured data).
    """

    settings_table: str = ""  # also the key of the settings in a run's spec
    #: what a run's parsed result means (bump it when that changes: it renames every run) and the
    #: deck's template
    result_version: int = 1
    template: str = ""
    default_tolerances: dict[str, float] = {}
    error_tolerances: dict[str, tuple[str, str]] = {}
    #: the responses history.csv and the plots show (the others are modelled only)
    main_responses: tuple[str, ...] = ()
    #: the responses the screening's effect plots show
    plotted_responses: tuple[str, ...] = ()
    #: the CSV files of a run that ``twin_measurement`` reads (curves of the rig's prescribed
    #: programme, the same rows in every replicate)
    twin_curves: tuple[str, ...] = ()
    relative_tolerances: dict[str, tuple[str, str]] = {}
    #: the settings table's keys as ``load_settings_table`` reads them (TOML key -> the
    #: settings' attribute and its kind), and the reference's entry of each
    #: (``docs/reference/experiment-file.md``; ``tests/unit/test_docs.py`` checks every key has one)
    settings_keys: dict[str, tuple] = {}
    settings_docs: dict[str, ck.KeyDoc] = {}
    #: the keys the ``[measured]`` table accepts, and the reference's entry of each
    measured_keys: tuple[str, ...] = ()
    measured_docs: dict[str, ck.KeyDoc] = {}
    #: a settings table that switches on every optional measurement of the rig: the references of
    #: the observables and of ``[targets]`` list what ``configured`` adds with it
    full_settings: dict = {}

    def load_settings(self, path: Path, table: dict):
        raise NotImplementedError

    def load_measurement(self, path: Path, table: dict):
        raise NotImplementedError

    def targets(self, measured, settings, preset: str) -> dict[str, float]:
        raise NotImplementedError

    def response_names(self) -> list[str]:
        """What a response model is fitted to: every observable (a rig may model fewer)."""
        return list(self.observables)

    def responses(self, result: dict | None) -> dict:
        """status, reason, wall time and every response of one run (NaN where it failed or is
        missing)."""
        import numpy as np

        row: dict = {name: np.nan for name in self.response_names()}
        if result is None:
            row.update(status="missing", reason="not run")
            return row
        row["status"] = result.get("status", "failed")
        row["reason"] = result.get("reason") or ""
        row["wall_time_s"] = result.get("wall_time_s", np.nan)
        if row["status"] == "ok":
            row.update(self.responses_of(result))
        return row

    def responses_of(self, result: dict) -> dict[str, float]:
        raise NotImplementedError

    def errors(self, responses, targets) -> dict[str, float]:
        """Each error of one run's responses against the targets (a fraction; NaN where a
        response or its target is missing): ``errors_table`` on one row."""
        rows = {k: np.array([float(v) if finite(v) else np.nan]) for k, v in responses.items()}
        return {k: float(v[0]) for k, v in self.errors_table(rows, targets, 1).items()}

    def errors_table(self, responses, targets, rows: int) -> dict[str, np.ndarray]:
        """Each error of ``rows`` rows of responses at once (``{response: array}``; a response
        absent or not finite in a row gives that row's errors that need it NaN)."""
        raise NotImplementedError

    def residual_terms(self, targets, tolerances, known) -> list[tuple[str, float, float]]:
        raise NotImplementedError

    def spec(
        self,
        settings,
        material: Material,
        *,
        preset: str,
        seed: int,
        numerics: Numerics,
        build: str,
        template_dir: Path | None = None,
    ) -> dict:
        """One run's spec (its hash names the run directory): what determines the result and
        nothing else: not the names of the calibrated parameters (the material holds every
        value), not where the templates are (their content is hashed)."""
        return run_spec(
            material,
            deck=self.name,
            result_version=self.result_version,
            template=self.template,
            settings_key=self.settings_table,
            settings=self.settings_dict(settings),
            build=build,
            preset=preset,
            seed=seed,
            numerics=numerics,
            sphere_radius=self.preset(preset).sphere_radius,
            template_dir=template_dir,
            plan_of=self.plan_from_spec,
            meshes_of=self.meshes,
        )

    def preset(self, name: str):
        """The rig's preset ``name``."""
        if name not in self.presets:
            raise CalibError(
                f"the {self.name} rig has no {name!r} preset; it has {', '.join(self.presets)}",
                field="preset",
            )
        return self.presets[name]

    def settings_dict(self, settings) -> dict:
        """The settings as the spec holds them (JSON)."""
        return asdict(settings)

    def meshes(self, plan) -> Iterable:
        """The meshes a run's deck reads (their digest is part of the run's identity)."""
        raise NotImplementedError

    def fingerprint(self, settings) -> dict:
        """The rig's settings, for the calibration's fingerprint."""
        return self.settings_dict(settings)

    def twin_measurement(
        self, run_dir: Path, result: dict, out_dir: Path, name: str = "measured"
    ) -> dict:
        """The run as a twin's measured table; files it names go to ``out_dir``, named after
        ``name``."""
        raise NotImplementedError

    def simulated_targets(self, measured) -> set[str]:
        """The targets that are themselves a simulation (they carry its run-to-run scatter)."""
        return set()

    def default_uncertainty(self, measured) -> dict[str, float]:
        """Each measured target's standard uncertainty (a coefficient of variation) when
        ``[measured.uncertainty]`` gives none: the rig's documented assumption for a real
        instrument's value (none for a simulated target, whose scatter is the runs')."""
        return {}

    def plot_calibration(
        self, root: Path, history, best_dir: Path, measured, targets: dict, tol: dict
    ) -> None:
        raise NotImplementedError
