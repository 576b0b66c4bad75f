"""One FT4 simulation: spec -> run directory -> ``result.json``.

:func:`ft4_spec` turns an experiment and parameter values into the run's self-contained spec
(everything that defines the run and nothing else: the hash of it names the run directory).
:func:`execute` renders the deck from the spec, runs LIGGGHTS and parses the outputs; it never
raises for a simulation that failed: the failure is the result (``status`` and ``reason``).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from . import __version__
from .decks import ft4 as ft4_deck
from .decks.geometry import blade_mesh, mesh_digest, vessel_mesh
from .decks.materials import Material
from .decks.presets import get_preset
from .decks.render import template_version
from .decks.timestep import Numerics
from .experiment import Experiment
from .results import ft4 as ft4_results
from .results.dumps import read_dump
from .runs import liggghts
from .runs.workspace import RESULT, Workspace, atomic_write_json, read_result, run_id

RAW = "ft4_raw.txt"
SPEED = "ft4_speed.txt"
RESULT_VERSION = 2  # bump when the parsed responses change meaning (it renames every run)
CURVE = "ft4.csv"
# A particle faster than this many blade tip speeds during the descent means the contact model went
# unstable: the blade moves at the tip speed, and a bed 8-25 mm deep cannot drop anything faster
# than ~0.5 m/s.  Healthy tiny descents peak at 3-5 tip speeds (EEPA) and up to 7 (hertz, bodies
# squeezed out by the blade's edge); unstable EEPA ones threw bodies at 48, out of the vessel.
MAX_SPEED_TIP_SPEEDS = 20.0


def ft4_spec(experiment: Experiment, values: dict[str, float], *, build: str, preset: str | None = None,
             template_dir: Path | None = None) -> dict:
    """The canonical spec of one FT4 run at the given parameter values (SI), made with the
    LIGGGHTS ``build`` (:func:`calib.runs.liggghts.build_id`).

    It holds what determines the result and nothing else: not the names of the calibrated
    parameters (the material holds every value), not where the templates are (their content is
    hashed; the directory goes under ``paths``, which the run id ignores)."""
    preset_name = preset or experiment.preset
    # stress Bond numbers become SI values for this preset's particles (decks/adhesion.py)
    material = experiment.material(values).at_size(get_preset(preset_name).sphere_radius,
                                                   where=f"{experiment.path}: material")
    spec = {
        "deck": "ft4_bfe",
        "result_version": RESULT_VERSION,
        "template_version": template_version(ft4_deck.TEMPLATE, template_dir),
        "liggghts": build,
        "preset": preset_name,
        "seed": experiment.seed,
        "ft4": asdict(experiment.ft4),
        "contact_model": material.model,
        "material": dict(sorted(material.values.items())),
        "numerics": experiment.numerics.as_dict(),
        "paths": {"templates": str(Path(template_dir).resolve()) if template_dir else None},
    }
    # every number the deck is built from (time step, particle count, blade, steps) is part of the
    # run's identity: a change in how calib derives them must not reuse results of the old decks
    plan = plan_from_spec(spec)
    spec["plan"] = plan.summary()
    spec["meshes"] = mesh_digest([vessel_mesh(plan.vessel), blade_mesh(plan.blade)])
    return spec


def template_dir_of(spec: dict) -> Path | None:
    """The user template directory a spec was made with (None: the packaged templates)."""
    where = (spec.get("paths") or {}).get("templates")
    return Path(where) if where else None


def plan_from_spec(spec: dict) -> ft4_deck.DeckPlan:
    settings = ft4_deck.FT4Settings(**spec["ft4"])
    material = Material.build(spec["contact_model"], spec["material"])
    return ft4_deck.plan_ft4(settings, material, get_preset(spec["preset"]), int(spec["seed"]),
                             Numerics.of(spec.get("numerics")))


def calib_lines(run_dir: Path) -> dict[str, list[str]]:
    """``CALIB key ...`` marker lines the deck prints, from the screen file."""
    out: dict[str, list[str]] = {}
    path = run_dir / liggghts.SCREEN
    if not path.is_file():
        return out
    for line in path.read_text(errors="replace").splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] == "CALIB":
            out[parts[1]] = parts[2:]
    return out


def execute(run_dir: Path, spec: dict, binary: str, *, timeout_s: float | None = None, mpi: int = 1,
            cancel=None) -> dict:
    """Render, run and parse; write ``result.json`` last (atomically) and return it."""
    run_dir = Path(run_dir)
    started = time.time()
    plan = plan_from_spec(spec)
    ft4_deck.write_ft4_deck(run_dir, plan, template_dir_of(spec))
    for stale in (RAW, SPEED, CURVE, "split.dump"):
        (run_dir / stale).unlink(missing_ok=True)
    stall = liggghts.stall_limit(ft4_deck.silent_steps(plan), ft4_deck.spheres(plan))
    outcome = liggghts.run(binary, run_dir, timeout_s=timeout_s, mpi=mpi, cancel=cancel, stall_s=stall)
    return record(run_dir, spec, outcome, parse(run_dir, spec, plan), started, mpi_ranks=mpi)


def record(run_dir: Path, spec: dict, outcome: liggghts.Outcome, result: dict, started: float, **extra) -> dict:
    """Merge the process outcome into the parsed result and write ``result.json`` last, atomically.

    A run that failed as a process is failed whatever its outputs say; its reason is the ERROR
    line (or the time-out), else the parser's own reason.
    """
    if not outcome.ok:
        result["status"] = "failed"
        result["reason"] = outcome.error or result.get("reason") or "LIGGGHTS failed"
    result.update({
        "run_id": run_id(spec),
        "wall_time_s": round(outcome.wall_time_s, 3),
        "returncode": outcome.returncode,
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(started)),
        "calib_version": __version__,
        **extra,
    })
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


def parse(run_dir: Path, spec: dict, plan: ft4_deck.DeckPlan | None = None) -> dict:
    """Read a finished run directory into its result (pure function of the files)."""
    run_dir = Path(run_dir)
    plan = plan or plan_from_spec(spec)
    summary = plan.summary()
    result: dict = {"status": "ok", "reason": None, "deck": summary}
    marks = calib_lines(run_dir)

    def fail(reason: str) -> dict:
        result["status"] = "failed"
        result["reason"] = result["reason"] or reason
        return result

    if "done" not in marks:
        fail("the deck did not reach its end")
    inserted = int(marks["inserted_atoms"][0]) if "inserted_atoms" in marks else None
    per_body = ft4_deck.spheres_per_body(plan.settings.particle_shape)
    if inserted is not None and inserted < per_body * plan.n_particles:
        fail(f"only {inserted // per_body} of {plan.n_particles} particles could be inserted")
    if "settled" in marks:
        result["settle_time_s"] = float(marks["settled"][2])
        if marks["settled"][0] != "1":
            fail(f"the bed did not settle within {plan.preset.max_settle_time:g} s")
    if "bed_top" in marks:
        top = float(marks["bed_top"][0])
        result["bed_top_mm"] = top * 1e3
        if top < plan.vessel.split:
            fail(f"the poured bed ({top * 1e3:.2f} mm) did not reach the split height "
                 f"({plan.vessel.split * 1e3:.2f} mm); raise ft4.fill_factor")
    speed_path = run_dir / SPEED
    if speed_path.is_file():
        speeds = ft4_results.read_columns(speed_path, 2)
        if len(speeds):
            vmax = float(np.nanmax(speeds[:, 1]))
            tip = plan.settings.tip_speed
            result["max_speed_m_s"] = vmax
            if vmax > MAX_SPEED_TIP_SPEEDS * tip:
                fail(f"a particle reached {vmax:.2g} m/s, {vmax / tip:.0f} times the blade's tip speed: the "
                     f"contact model went unstable at this time step")
    if "escaped_atoms" in marks:
        escaped = int(float(marks["escaped_atoms"][0]))
        result["escaped_spheres"] = escaped
        if escaped:
            fail(f"{escaped} sphere(s) ended the descent outside the vessel (pushed through its wall)")
    split_atoms = int(marks["split_atoms"][0]) if "split_atoms" in marks else None
    final_atoms = int(marks["final_atoms"][0]) if "final_atoms" in marks else None
    if split_atoms is not None and final_atoms is not None:
        result["lost_particles"] = (split_atoms - final_atoms) // per_body
        if final_atoms != split_atoms:
            fail(f"{(split_atoms - final_atoms) // per_body} particles were lost during the descent")

    split_path = run_dir / "split.dump"
    if split_path.is_file():
        (frame,) = read_dump(split_path, strict=True)
        rho, n = ft4_results.bulk_density(pd.DataFrame(frame.data), plan.vessel.split_volume)
        result["bulk_density_g_ml"] = rho * 1e-3
        result["particles"] = n
        result["solid_fraction"] = rho / plan.material["density"]
    raw_path = run_dir / RAW
    if raw_path.is_file():
        raw = ft4_results.read_raw(raw_path)
        if len(raw) >= 2:
            curve = ft4_results.curve_from_raw(raw, plan.blade.radius, plan.settings.helix_angle)
            values = curve[["torque_mNm", "force_N"]].to_numpy()
            if not np.all(np.isfinite(values)):
                fail("NaN or infinite force/torque in the outputs")
            curve.to_csv(run_dir / CURVE, index=False, float_format="%.9g")
            energy = ft4_results.bfe_from_curve(curve, plan.blade.diameter, plan.settings.helix_angle)
            result["bfe_mJ"] = energy * 1e3
            result["samples"] = len(curve)
            result["torque_max_mNm"] = float(curve["torque_mNm"].max())
            result["force_max_N"] = float(curve["force_N"].max())
            result["torque_curve"] = ft4_results.torque_at_fractions(
                curve, top=plan.start_height * 1e3, bottom=plan.stop_height * 1e3)
        else:
            fail("fewer than two samples of the blade's force and torque")
    elif result["status"] == "ok":
        fail("no force/torque output (ft4_raw.txt)")
    return result


def simulate(experiment: Experiment, values: dict[str, float], workspace: Path, binary: str, *,
             preset: str | None = None, timeout_s: float | None = None, mpi: int = 1,
             template_dir: Path | None = None, force: bool = False, progress: bool = False) -> tuple[Path, dict]:
    """Run one FT4 simulation in ``workspace`` (or reuse its finished result); with ``progress``
    a status line on stderr follows the run's stages and the blade's descent."""
    from .runs.execute import execute_spec

    spec = ft4_spec(experiment, values, build=liggghts.build_id(binary), preset=preset, template_dir=template_dir)
    ws = Workspace(workspace)
    with ws:
        run_dir = ws.prepare(spec)
        done = read_result(run_dir)
        if done is not None and not force:
            return run_dir, done
        ws.archive_result(run_dir)
        timeout = timeout_s or experiment.timeout_s
        if not progress:
            return run_dir, execute_spec(run_dir, spec, binary, timeout_s=timeout, mpi=mpi)
        from concurrent.futures import ThreadPoolExecutor

        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        plan = plan_from_spec(spec)
        samples = max(1, plan.traverse_steps // plan.output_every)
        columns = [TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[stage]}"), TimeElapsedColumn()]
        with ThreadPoolExecutor(1) as pool, Progress(*columns, console=Console(stderr=True)) as bar:
            task = bar.add_task("FT4 run", total=samples, stage="rendering")
            cancel = threading.Event()
            future = pool.submit(execute_spec, run_dir, spec, binary, timeout_s=timeout, mpi=mpi, cancel=cancel)
            try:
                while not future.done():
                    try:
                        stage, done_samples = watch(run_dir)
                    except Exception:  # a half-written output file: the display waits, the run goes on
                        stage, done_samples = "running", 0
                    bar.update(task, completed=done_samples, stage=stage)
                    time.sleep(0.5)
            except BaseException:
                cancel.set()  # Ctrl-C: stop LIGGGHTS; the run keeps no result and runs again next time
                raise
            bar.update(task, completed=samples, stage="done")
            return run_dir, future.result()


def watch(run_dir: Path) -> tuple[str, int]:
    """The stage a running FT4 deck has reached, and the force/torque samples written so far."""
    marks = calib_lines(Path(run_dir))
    raw = Path(run_dir) / RAW
    if "split_atoms" in marks:
        n = sum(1 for line in raw.open() if line[:1].isdigit()) if raw.exists() else 0
        return "blade descending", n
    if "bed_top" in marks or "settled" in marks:
        return "splitting the bed", 0
    if "inserted_atoms" in marks:
        return "settling", 0
    return "filling", 0
