"""One dosing-wheel simulation: spec -> run directory -> ``result.json``; and the analyses of
finished runs (``analyse_run``, ``compare_runs``).  A failed simulation is data
(``status``/``reason`` in ``result.json``), never an exception.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import CalibError
from ...fields.dumps import read_dump
from ...material.particles import spheres_per_body
from ...material.properties import Material
from ...material.timestep import Numerics
from ...runs import liggghts
from ...runs.spec import normalise
from ...runs.workspace import SPEC
from ..base import calib_lines, run_spec
from . import analysis
from .analysis import RAW, read_raw
from .deck import TEMPLATE, DosingSettings, get_preset, plan_dosing, sink_level
from .geometry import DosingGeometry, meshes

RESULT_VERSION = 1  # bump when the parsed results change meaning (it renames every run)
OUTPUTS = (RAW, "particles.dump", "contacts_pp.dump", "contacts_pw.dump", "final.dump")
_INSERTED = re.compile(
    r"^INFO: Particle insertion \S+: inserted (\d+) particle templates \(mass ([0-9.eE+-]+)\)", re.M
)


def dosing_spec(
    material: Material,
    *,
    build: str,
    speed_rpm: float,
    time_s: float,
    preset: str,
    seed: int = 1,
    settings: DosingSettings | None = None,
    geometry: DosingGeometry | None = None,
    template_dir: Path | None = None,
    numerics: Numerics | None = None,
) -> dict:
    """The canonical spec of one dosing run (its hash names the run directory)."""
    base = settings or DosingSettings()
    s = DosingSettings(**{**asdict(base), "speed_rpm": float(speed_rpm), "time_s": float(time_s)})
    s.validate()
    # a stress Bond number becomes its SI value at the size the run's particles have
    radius = s.radius(get_preset(preset))
    return run_spec(
        material,
        deck="dosing_wheel",
        result_version=RESULT_VERSION,
        template=TEMPLATE,
        settings_key="dosing",
        settings=s.as_spec(),
        build=build,
        preset=preset,
        seed=int(seed),
        numerics=numerics or Numerics(),
        sphere_radius=radius,
        template_dir=template_dir,
        plan_of=plan_from_spec,
        meshes_of=lambda plan: meshes(plan.geometry).values(),
        extra={"geometry": geometry.as_dict() if geometry else None},
    )


def plan_from_spec(spec: dict):
    material = Material.build(spec["contact_model"], spec["material"])
    geometry = DosingGeometry(**spec["geometry"]) if spec.get("geometry") else None
    return plan_dosing(
        DosingSettings(**spec["dosing"]),
        material,
        get_preset(spec["preset"]),
        int(spec["seed"]),
        geometry,
        Numerics.of(spec.get("numerics")),
    )


#: a discharge fails when a particle moved faster than this many times the fastest speed a body can
#: reach in the deck (free fall from the top of the hopper's chimney to the sink, plus the rim
#: speed)
SPEED_MARGIN = 1.5


def max_speed(plan) -> float:
    """The fastest particle speed (m/s) a healthy discharge may show."""
    g = plan.geometry
    fall = math.sqrt(2.0 * 9.81 * (g.top_z - g.sink_z))
    rim = 2.0 * math.pi * g.wheel_radius * plan.settings.speed_rpm / 60.0
    return SPEED_MARGIN * (fall + rim)


def parse(run_dir: Path, spec: dict) -> dict:
    """Read a finished dosing run directory into its result (a pure function of the files)."""
    run_dir = Path(run_dir)
    plan = plan_from_spec(spec)
    per_body = spheres_per_body(plan.settings.particle_shape)
    result: dict = {"status": "ok", "reason": None, "deck": plan.summary()}

    def fail(reason: str) -> None:
        result["status"] = "failed"
        result["reason"] = result["reason"] or reason

    marks = calib_lines(run_dir)
    screen = run_dir / liggghts.SCREEN
    text = screen.read_text(errors="replace") if screen.is_file() else ""
    inserted = [(int(n), float(m)) for n, m in _INSERTED.findall(text)]
    if "done" not in marks:
        fail("the deck did not reach its end")
    n_ins = sum(n for n, _ in inserted)
    m_ins = sum(m for _, m in inserted)
    result["particles_planned"] = plan.n_particles
    result["particles_inserted"] = n_ins
    result["mass_inserted_g"] = m_ins * 1e3
    if inserted and n_ins < 0.9 * plan.n_particles:
        fail(f"only {n_ins} of {plan.n_particles} particles could be inserted")
    if "settled" in marks:
        result["settle_time_s"] = float(marks["settled"][2])
        result["settled"] = marks["settled"][0] == "1"
    if "outlet" in marks:
        result["mass_out_g"] = float(marks["outlet"][0]) * 1e3
        result["particles_out"] = float(marks["outlet"][1])
    final = run_dir / "final.dump"
    if final.is_file() and "done" in marks:
        frames = read_dump(final)
        if frames:
            # nothing is deleted (the sink is a catch plate): every body inserted is in the final
            # dump unless it left the domain, and the sink holds those below the floor
            b = analysis.bodies(frames[-1].data)
            on_sink = b["z"] < sink_level(plan)
            result["particles_final"] = int(len(b["mass"]))
            result["particles_sink"] = int(on_sink.sum())
            result["mass_sink_g"] = float(b["mass"][on_sink].sum()) * 1e3
            result["mass_in_system_g"] = float(b["mass"][~on_sink].sum()) * 1e3
            if n_ins:
                result["lost_particles"] = n_ins - result["particles_final"]
                balance = result["mass_in_system_g"] + result["mass_sink_g"]
                result["mass_balance_error"] = (balance - result["mass_inserted_g"]) / result[
                    "mass_inserted_g"
                ]
                if result["lost_particles"] != 0:
                    fail(f"{result['lost_particles']} particles left the domain")
    raw = run_dir / RAW
    if raw.is_file():
        df = read_raw(raw)
        result["samples"] = int(len(df))
        if len(df) >= 2:
            flow = analysis.outlet_flow(df, plan.preset.output_interval)
            result["mean_flow_rate_g_s"] = float(flow["flow_rate_g_s"].mean())
            vals = df.drop(columns=["time_s"]).to_numpy()
            if not np.all(np.isfinite(vals)):
                fail("NaN or infinite values in the outputs")
        if "max_particle_speed_m_s" in df and len(df):
            fastest, limit = float(df["max_particle_speed_m_s"].max()), max_speed(plan)
            result["max_speed_m_s"] = fastest
            if fastest > limit:
                fail(
                    f"a particle reached {fastest:.2g} m/s, {fastest / limit * SPEED_MARGIN:.1f} "
                    f"times the fastest a body can move here ({limit / SPEED_MARGIN:.2g} m/s: "
                    "free fall from the top of the hopper to the sink, plus the wheel's rim): "
                    "the contact model went unstable at this time step"
                )
    elif result["status"] == "ok":
        fail("no dosing_raw.txt output")
    result["particles_per_body"] = per_body
    return result


def load_spec(run_dir: Path) -> dict:
    path = Path(run_dir) / SPEC
    try:
        spec = json.loads(path.read_text())
    except FileNotFoundError:
        raise CalibError("not a run directory (no spec.json)", path=run_dir) from None
    if spec.get("deck") != "dosing_wheel":
        raise CalibError(
            f"not a dosing-wheel run (deck {spec.get('deck')!r})", path=path, field="deck"
        )
    return spec


def _same(a, b) -> bool:
    """Two stored plans (or values of one) alike up to the spec's 12 significant digits: a plan
    derived again from a spec's rounded material can differ from the stored one in the last."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=0.0)
    return a == b


def analyse_run(run_dir: Path) -> dict:
    """Run the paper's four analyses on a finished run; CSVs and PNGs go to ``run_dir/analysis``."""
    run_dir = Path(run_dir)
    spec = load_spec(run_dir)
    plan = plan_from_spec(spec)
    stored = spec.get("plan")
    derived = normalise(plan.summary())  # spec.json holds the spec in its hashed form
    if stored is not None and not _same(stored, derived):
        changed = sorted(
            k for k in set(stored) | set(derived) if not _same(stored.get(k), derived.get(k))
        )
        raise CalibError(
            f"this run was planned by another calib version ({', '.join(changed)} differ from what "
            "this one derives, e.g. the time step); analyse it with the version that ran it",
            path=run_dir / SPEC,
        )
    marks = calib_lines(run_dir)
    if "discharge_start_step" not in marks:
        raise CalibError(
            "the run never reached its discharge (no CALIB discharge_start_step)", path=run_dir
        )
    start_step = int(marks["discharge_start_step"][0])
    return analysis.analyse_directory(run_dir, plan, start_step, run_dir / "analysis")


def compare_runs(
    run_a: Path, run_b: Path, out_dir: Path, labels: tuple[str | None, str | None] = (None, None)
) -> pd.DataFrame:
    """Side-by-side summary of two analysed runs and overlaid plots in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sa, sb = analyse_run(run_a), analyse_run(run_b)
    return analysis.compare(Path(run_a), Path(run_b), sa, sb, out_dir, labels)
