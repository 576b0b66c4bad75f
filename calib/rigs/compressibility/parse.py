"""A compressibility run directory -> its result: status, reason, the piston's height and force
held at each normal stress, and the compressibility there (% of the split volume).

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
from .deck import RAW, CompressibilityPlan, stress_key

CURVE = "compressibility.csv"
#: the held force may differ from the step's by this fraction (the servo holds it within 0.01 %)
FORCE_TOLERANCE = 0.02
GRAVITY = 9.81
#: a particle this many times faster than a fall through the vessel means the model went unstable
FREE_FALL_FACTOR = 3.0


def compressibility(touch_height: float, piston_height: float) -> float:
    """The change of the bed's volume in % of its volume at the touch: 100 (h_touch - h) / h_touch."""
    return 100.0 * (touch_height - piston_height) / touch_height


def parse(run_dir: Path, spec: dict, plan: CompressibilityPlan) -> dict:
    run_dir = Path(run_dir)
    result: dict = {"status": "ok", "reason": None, "deck": plan.summary()}
    marks = calib_lines(run_dir)

    def fail(reason: str) -> dict:
        result["status"] = "failed"
        result["reason"] = result["reason"] or reason
        return result

    per_body = spheres_per_body(plan.settings.particle_shape)
    max_settle = plan.preset.max_settle_time
    fill_checks(marks, plan.n_particles, per_body, max_settle, fail)
    split_atoms = int(marks["split_atoms"][0]) if "split_atoms" in marks else None
    final_atoms = int(marks["final_atoms"][0]) if "final_atoms" in marks else None
    if split_atoms is not None and final_atoms is not None and final_atoms != split_atoms:
        fail(f"{(split_atoms - final_atoms) // per_body} particles were lost under the piston")
    split_path = run_dir / "split.dump"
    if split_path.is_file():
        (frame,) = read_dump(split_path, strict=True)
        rho, n = bulk_density(pd.DataFrame(frame.data), plan.vessel.split_volume)
        result["bulk_density_g_ml"] = rho * 1e-3
        result["particles"] = n
    raw_path = run_dir / RAW
    # step, time, piston height, force, fastest particle
    raw = read_columns(raw_path, 5)[:, 1:] if raw_path.is_file() else np.zeros((0, 4))
    if len(raw):
        vmax = float(np.nanmax(raw[:, 3]))
        result["max_speed_m_s"] = vmax
        limit = FREE_FALL_FACTOR * math.sqrt(2 * GRAVITY * plan.vessel.height)
        if vmax > limit:
            fail(f"a particle reached {vmax:.2g} m/s under the piston: the contact model went unstable at this "
                 "time step")
    window = plan.preset.check_interval
    rows = []
    touch = None
    stresses = (plan.settings.touch_stress, *plan.settings.normal_stresses)
    for k, (stress, force) in enumerate(zip(stresses, plan.forces, strict=True)):
        mark = marks.get(f"step_{k}")
        if mark is None:
            fail(f"the deck stopped before the {stress * 1e-3:g} kPa step")
            break
        if mark[0] != "1":
            fail(f"the piston still moved at the end of the {stress * 1e-3:g} kPa step's hold "
                 f"({plan.preset.max_hold_time:g} s)")
            break
        t = float(mark[2])
        held = raw[(raw[:, 0] > t - window - 1e-12) & (raw[:, 0] <= t + 1e-12)] if len(raw) else raw
        if len(held) == 0:
            fail(f"no piston samples in the {stress * 1e-3:g} kPa step's last check")
            break
        z, f = float(held[:, 1].mean()), float(held[:, 2].mean())
        if abs(f - force) > FORCE_TOLERANCE * force:
            fail(f"the piston held {f:.4g} N at the {stress * 1e-3:g} kPa step, not {force:.4g} N: the servo oscillated "
                 "or stalled")
            break
        if touch is None:
            touch = z
            result["touch_height_mm"] = z * 1e3
            continue
        cps = compressibility(touch, z)
        rows.append({"normal_stress_kPa": stress * 1e-3, "piston_height_mm": z * 1e3, "force_N": f,
                     "compressibility_pct": cps, "time_s": t})
        result[stress_key(stress)] = cps
    if rows:
        pd.DataFrame(rows).to_csv(run_dir / CURVE, index=False, float_format="%.9g")
        result["steps_held"] = len(rows)
    return result
