"""A shear cell run directory -> its result: status, reason, each stage's normal and shear stress,
the shear points' failure stresses and the yield locus (cohesion, angle of internal friction,
unconfined yield strength, major principal stress, flow function coefficient).

A pure function of the files; it never raises for a run that failed (the failure is the result).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from ...decks.particles import spheres_per_body
from ...results.dumps import read_dump
from ..base import calib_lines, fill_checks
from ..ft4.analysis import bulk_density, read_columns
from . import analysis
from .deck import PRESHEAR_KEY, RAW, ShearCellPlan, point_key

STAGES = "shear_stages.csv"
#: the held force may differ from the stage's by this fraction
FORCE_TOLERANCE = 0.05
#: the steady shear stress of a pre-shear: the mean over the last part of its turn
STEADY_PART = 1.0 / 3.0
#: a shear point's peak is that of the shear stress averaged over this long (s)
PEAK_WINDOW = 0.01
GRAVITY = 9.81
FREE_FALL_FACTOR = 3.0


def parse(run_dir: Path, spec: dict, plan: ShearCellPlan) -> dict:
    run_dir = Path(run_dir)
    result: dict = {"status": "ok", "reason": None, "deck": plan.summary()}
    marks = calib_lines(run_dir)

    def fail(reason: str) -> dict:
        result["status"] = "failed"
        result["reason"] = result["reason"] or reason
        return result

    per_body = spheres_per_body(plan.settings.particle_shape)
    fill_checks(marks, plan.n_particles, per_body, plan.preset.max_settle_time, fail)
    split_atoms = int(marks["split_atoms"][0]) if "split_atoms" in marks else None
    final_atoms = int(marks["final_atoms"][0]) if "final_atoms" in marks else None
    if split_atoms is not None and final_atoms is not None and final_atoms != split_atoms:
        fail(f"{(split_atoms - final_atoms) // per_body} particles were lost under the head")
    split_path = run_dir / "split.dump"
    if split_path.is_file():
        (frame,) = read_dump(split_path, strict=True)
        rho, n = bulk_density(pd.DataFrame(frame.data), plan.vessel.split_volume)
        result["bulk_density_g_ml"] = rho * 1e-3
        result["particles"] = n
    raw_path = run_dir / RAW
    # step, time, head height, normal force, torque, fastest particle
    raw = read_columns(raw_path, 6)[:, 1:] if raw_path.is_file() else np.zeros((0, 5))
    if len(raw):
        vmax = float(np.nanmax(raw[:, 4]))
        result["max_speed_m_s"] = vmax
        if vmax > FREE_FALL_FACTOR * math.sqrt(2 * GRAVITY * plan.vessel.height):
            fail(f"a particle reached {vmax:.2g} m/s under the head: the contact model went unstable at this time step")
    rows = []
    for k, stage in enumerate(plan.stages, 1):
        hold, start = marks.get(f"hold_{k}"), marks.get(f"stage_{k}")
        if hold is not None and hold[0] != "1":
            fail(f"the head still moved at the end of the {stage.label} stage's hold at {stage.stress * 1e-3:g} kPa")
            break
        if start is None or f"stage_end_{k}" not in marks:
            fail(f"the deck stopped in or before the {stage.label} stage")
            break
        t0, t1 = float(start[1]), float(marks[f"stage_end_{k}"][1])
        window = raw[(raw[:, 0] > t0) & (raw[:, 0] <= t1 + 1e-9)] if len(raw) else raw
        if len(window) < 3:
            fail(f"too few head samples in the {stage.label} stage")
            break
        force = float(window[:, 2].mean())
        if abs(force - stage.force) > FORCE_TOLERANCE * stage.force:
            fail(f"the head held {force:.4g} N in the {stage.label} stage, not {stage.force:.4g} N: the servo "
                 "oscillated or stalled")
            break
        tau = np.array([plan.shear_stress(abs(t)) for t in window[:, 3]])
        if stage.kind == "shear":
            # the peak of the stress smoothed over PEAK_WINDOW: one sample's spike is not the bed failing
            n = max(1, int(round(PEAK_WINDOW / (plan.output_every * plan.dt))))
            value = float(pd.Series(tau).rolling(n, min_periods=n).mean().max())
        else:
            value = float(tau[int(len(tau) * (1 - STEADY_PART)):].mean())
        rows.append({"stage": stage.label, "kind": stage.kind, "normal_stress_kPa": force / plan.area * 1e-3,
                     "shear_stress_kPa": value * 1e-3, "head_height_mm": float(window[-1, 1]) * 1e3,
                     "start_s": t0, "end_s": t1})
    if rows:
        pd.DataFrame(rows).to_csv(run_dir / STAGES, index=False, float_format="%.9g")
    if result["status"] != "ok" or len(rows) < len(plan.stages):
        return result
    shear = [r for r in rows if r["kind"] == "shear"]
    pre = [r for r in rows if r["kind"] == "preshear"]
    points = [(r["normal_stress_kPa"] * 1e3, r["shear_stress_kPa"] * 1e3) for r in shear]
    for stress, r in zip(plan.settings.shear_stresses, shear, strict=True):
        result[point_key(stress)] = r["shear_stress_kPa"]
    tau_pre = float(np.mean([r["shear_stress_kPa"] for r in pre])) * 1e3
    sigma_pre = float(np.mean([r["normal_stress_kPa"] for r in pre])) * 1e3
    result[PRESHEAR_KEY] = tau_pre * 1e-3
    locus = analysis.evaluate(points, (sigma_pre, tau_pre))
    result["cohesion_kPa"] = locus["cohesion"] * 1e-3
    result["internal_friction_angle_deg"] = locus["phi_deg"]
    result["unconfined_yield_strength_kPa"] = locus["uys"] * 1e-3
    result["major_principal_stress_kPa"] = locus["mps"] * 1e-3
    result["flow_function_coefficient"] = locus["ffc"]
    # the pre-shears repeat one consolidation: their spread says how reproducible it was
    result["preshear_spread_pct"] = 100 * float(np.ptp([r["shear_stress_kPa"] for r in pre])) / max(tau_pre * 1e-3, 1e-30)
    return result
