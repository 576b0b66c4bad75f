"""A shear cell run directory -> its result: status, reason, each stage's normal and shear stress,
the shear points' failure stresses and the yield locus (cohesion, angle of internal friction,
unconfined yield strength, major principal stress, flow function coefficient).

A pure function of the files; it never raises for a run that failed (the failure is the result).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..ft4.bed import parse_bed
from . import analysis
from .deck import PRESHEAR_KEY, RAW, ShearCellPlan, point_key

STAGES = "shear_stages.csv"
#: the held force may differ from the stage's by this fraction
FORCE_TOLERANCE = 0.05
#: the steady shear stress of a pre-shear: the mean over the last part of its turn
STEADY_PART = 1.0 / 3.0
#: a shear point's peak is that of the shear stress averaged over this long (s)
PEAK_WINDOW = 0.01


def parse(run_dir: Path, spec: dict, plan: ShearCellPlan) -> dict:
    run_dir = Path(run_dir)
    # step, time, head height, normal force, torque, fastest particle
    result, marks, raw, fail = parse_bed(run_dir, plan, RAW, 6, "head")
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
