"""Run one single-contact deck and lay calib's closed form over what LIGGGHTS computed.

Outputs in the run directory: the deck and LIGGGHTS' files, ``contact.csv`` (one row per sample:
step, time_s, overlap_um, normal_velocity_mm_s, force_mN, closed_form_mN, branch),
``contact.png`` and ``result.json``.  The deviation is max |F_LIGGGHTS - F_closed form| over
all samples divided by the requested peak force.  A failed simulation is data (status
``failed`` and a reason), never an exception; only bad input raises CalibError.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import CalibError
from ...material.contact import ContactForces, normal_force
from ...material.properties import Material
from ..presets import sphere_radius
from .deck import (
    RAW,
    ContactPlan,
    ContactSettings,
    imposed_history,
    plan_contact,
)

DEFAULT_RADIUS = sphere_radius("tiny")  # m, when neither a radius nor a preset is given
CSV, PNG = "contact.csv", "contact.png"


def read_raw(path: Path) -> np.ndarray:
    """``contact_raw.txt`` -> array of (step, delta_m, vn_m_s, fn_N) rows."""
    data = np.loadtxt(path, comments="#", ndmin=2)
    if data.shape[1] != 4:
        raise ValueError(f"{path.name}: expected 4 columns, found {data.shape[1]}")
    return data


def closed_form(plan: ContactPlan) -> tuple[np.ndarray, np.ndarray, ContactForces]:
    """The closed form at every step of the imposed history (steps 1..N, as LIGGGHTS steps
    it: re-loading from the EEPA adhesive branch depends on the overlap of the step before)."""
    steps = np.arange(1, plan.total_steps + 1)
    delta, vn = imposed_history(plan, steps)
    return steps, delta, normal_force(delta, plan.contact, vn)


def compare(
    plan: ContactPlan, raw: np.ndarray, closed: ContactForces | None = None
) -> pd.DataFrame:
    """The samples beside the closed form at the imposed history of the same steps."""
    if closed is None:
        closed = closed_form(plan)[2]
    steps = raw[:, 0]
    delta, _ = imposed_history(plan, steps)
    at = steps.astype(int) - 1
    return pd.DataFrame(
        {
            "step": steps.astype(int),
            "time_s": steps * plan.dt,
            "overlap_um": raw[:, 1] * 1e6,
            "normal_velocity_mm_s": raw[:, 2] * 1e3,
            "force_mN": raw[:, 3] * 1e3,
            "closed_form_mN": closed.force[at] * 1e3,
            "branch": closed.branch[at],
            "imposed_overlap_um": delta * 1e6,
        }
    )


def contact_spec(
    material: Material,
    *,
    pair: str = "sphere-sphere",
    peak_force_N: float | None = None,
    radius_m: float | None = None,
    settings: ContactSettings | None = None,
) -> dict:
    """The spec of one contact run: the material at the sphere size, the pair, the peak force and
    the deck's settings (its plan is checked here, so bad input stops before any run)."""
    radius = DEFAULT_RADIUS if radius_m is None else radius_m
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise CalibError(f"must be a positive length, got {radius!r} m", field="radius_mm")
    material = material.at_size(radius)
    settings = settings or ContactSettings()
    plan = plan_contact(
        material, pair=pair, radius=radius, peak_force=peak_force_N, settings=settings
    )
    return {
        "deck": "contact",
        "contact_model": material.model,
        "material": dict(sorted(material.values.items())),
        "pair": pair,
        "radius_m": float(radius),
        "peak_force_N": float(plan.peak_force),
        "settings": {**asdict(settings), "turns": list(settings.turns)},
    }


def plan_from_spec(spec: dict) -> ContactPlan:
    settings = ContactSettings(**{**spec["settings"], "turns": tuple(spec["settings"]["turns"])})
    return plan_contact(
        Material.build(spec["contact_model"], spec["material"]),
        pair=spec["pair"],
        radius=spec["radius_m"],
        peak_force=spec["peak_force_N"],
        settings=settings,
    )


def parse(run_dir: Path, plan: ContactPlan) -> dict:
    """The run's samples against the closed form: the deviation (fraction of the peak force), and
    ``contact.csv`` and ``contact.png`` written beside them; never raises."""
    run_dir = Path(run_dir)
    result: dict = {"status": "failed", "reason": None, "out_dir": str(run_dir), **plan.summary()}
    expected = plan.total_steps // plan.settings.steps_per_sample
    try:
        raw = read_raw(run_dir / RAW)
    except (OSError, ValueError) as exc:
        result["reason"] = f"cannot read {RAW}: {exc}"
        return result
    if len(raw) != expected:
        result["reason"] = f"{RAW} has {len(raw)} samples, expected {expected}"
        return result
    _, delta_all, closed = closed_form(plan)
    table = compare(plan, raw, closed)
    kinematic = float(np.max(np.abs(table.overlap_um - table.imposed_overlap_um))) * 1e-6
    if kinematic > 1e-6 * plan.delta_max:
        result["reason"] = (
            f"the recorded overlap departs from the imposed one by {kinematic * 1e6:.3g} um "
            f"(delta_max {plan.delta_max * 1e6:.3g} um)"
        )
        return result
    diff = np.abs(table.force_mN - table.closed_form_mN).to_numpy() * 1e-3
    worst = int(np.argmax(diff))
    table.drop(columns="imposed_overlap_um").to_csv(run_dir / CSV, index=False, float_format="%.9g")
    plot(plan, table, delta_all, closed, run_dir / PNG)
    result.update(
        {
            "status": "ok",
            "max_deviation": float(diff[worst] / plan.peak_force),
            "max_deviation_pct": float(100.0 * diff[worst] / plan.peak_force),
            "worst_overlap_um": float(table.overlap_um.iloc[worst]),
            "worst_branch": str(table.branch.iloc[worst]),
            "samples": len(table),
            "min_force_mN": float(table.force_mN.min()),
            "max_force_mN": float(table.force_mN.max()),
            "csv": str(run_dir / CSV),
            "png": str(run_dir / PNG),
        }
    )
    return result


BRANCH_COLOURS = {
    "loading": "tab:blue",
    "unloading": "tab:orange",
    "adhesive": "tab:red",
    "unloaded": "tab:green",
    "contact": "tab:blue",
    "separated": "tab:gray",
}


def plot(
    plan: ContactPlan, table: pd.DataFrame, delta: np.ndarray, closed: ContactForces, path: Path
) -> None:
    """Force against overlap: LIGGGHTS samples as points, the closed form (every step's
    ``delta`` and ``closed``, thinned to ten points per sample) as a line per branch."""
    from matplotlib.figure import Figure

    every = max(1, plan.settings.steps_per_sample // 10)
    delta = delta[every - 1 :: every]
    closed = ContactForces(closed.force[every - 1 :: every], closed.branch[every - 1 :: every])
    fig = Figure(figsize=(7, 4.5), dpi=120)
    ax = fig.subplots()
    x, y = delta * 1e6, closed.force * 1e3
    for name, colour in BRANCH_COLOURS.items():
        mask = closed.branch == name
        if not mask.any():
            continue
        # extend each run of the branch by one point so the line has no gaps at branch changes
        shown = mask | np.concatenate([[False], mask[:-1]])
        ax.plot(
            np.where(shown, x, np.nan),
            np.where(shown, y, np.nan),
            color=colour,
            lw=1.8,
            label=f"closed form: {name}",
        )
    ax.plot(
        table.overlap_um,
        table.force_mN,
        "o",
        ms=3.5,
        mfc="none",
        mec="black",
        mew=0.8,
        label="LIGGGHTS",
    )
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("overlap δ (µm)")
    ax.set_ylabel("normal force (mN)")
    m = plan.material
    ax.set_title(
        f"{m.model}, {plan.pair}, R = {plan.radius * 1e3:g} mm, "
        f"peak {plan.peak_force * 1e3:.3g} mN",
        fontsize=10,
    )
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
