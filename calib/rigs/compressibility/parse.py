"""A compressibility run directory -> its result: status, reason, the piston's height and force
held at each normal stress, and the compressibility there (% of the split volume).

A pure function of the files; it never raises for a run that failed (the failure is the result).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..ft4.bed import parse_bed
from .deck import FORCE_TOLERANCE, RAW, CompressibilityPlan, stress_key

CURVE = "compressibility.csv"


def compressibility(touch_height: float, piston_height: float) -> float:
    """The change of the bed's volume in % of its volume at the touch:
    100 (h_touch - h) / h_touch."""
    return 100.0 * (touch_height - piston_height) / touch_height


def parse(run_dir: Path, spec: dict, plan: CompressibilityPlan) -> dict:
    run_dir = Path(run_dir)
    # step, time, piston height, force, fastest particle
    result, marks, raw, fail = parse_bed(run_dir, plan, RAW, 5, "piston")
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
            fail(
                f"the piston still moved at the end of the {stress * 1e-3:g} kPa step's hold "
                f"({plan.preset.max_hold_time:g} s)"
            )
            break
        t = float(mark[2])
        held = raw[(raw[:, 0] > t - window - 1e-12) & (raw[:, 0] <= t + 1e-12)] if len(raw) else raw
        if len(held) == 0:
            fail(f"no piston samples in the {stress * 1e-3:g} kPa step's last check")
            break
        z, f = float(held[:, 1].mean()), float(held[:, 2].mean())
        if abs(f - force) > FORCE_TOLERANCE * force:
            fail(
                f"the piston held {f:.4g} N at the {stress * 1e-3:g} kPa step, not {force:.4g} N: "
                "the servo oscillated or stalled"
            )
            break
        if touch is None:
            touch = z
            result["touch_height_mm"] = z * 1e3
            continue
        cps = compressibility(touch, z)
        rows.append(
            {
                "normal_stress_kPa": stress * 1e-3,
                "piston_height_mm": z * 1e3,
                "force_N": f,
                "compressibility_pct": cps,
                "time_s": t,
            }
        )
        result[stress_key(stress)] = cps
    if rows:
        pd.DataFrame(rows).to_csv(run_dir / CURVE, index=False, float_format="%.9g")
        result["steps_held"] = len(rows)
    return result
