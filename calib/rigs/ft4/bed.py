"""The FT4 vessel's poured and split bed as the decks that press it share it (the compressibility
test's piston, the shear cell's head): how many particles fill it and how tall the vessel is, the
template variables of its fill, settle and split, and the checks a run of it passes (every particle
inserted, settled, none lost under the pressing wall, nothing thrown out, the split's density).

The BFE deck fills and splits the same way, with its own numbers (its blade, its conditioning).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ... import __version__
from ...material.particles import bounding_radius, particle_volume, spheres_per_body
from ..base import calib_lines, fill_checks, single_frame
from ..render import partials_context, template_version
from .analysis import bulk_density, read_columns
from .geometry import VesselSpec

PACKING_GUESS = 0.55  # the solid fraction the fill's count assumes
INSERT_VOLUME_FRACTION = 0.2  # of the vessel's air space the particles are placed in
GRAVITY = 9.81
#: a particle this many times faster than a fall through the vessel means the model went unstable
FREE_FALL_FACTOR = 3.0


@dataclass(frozen=True)
class Bed:
    vessel: VesselSpec  # split height and tube height set
    n_particles: int
    bounding_radius: float  # m, half a particle's length


def plan_bed(
    bore: float,
    fill_factor: float,
    split_fraction: float,
    shape: str,
    sphere_radius: float,
    aspect_ratio: float,
    headroom: float,
) -> Bed:
    """The bed: ``fill_factor`` times the particles that fill the split at PACKING_GUESS, placed in
    a fifth of the air space; the tube tall enough for that and for ``headroom`` (m) over the split
    plus four half-lengths (the pressing wall's start)."""
    full = VesselSpec(bore=bore)
    split = full.split * split_fraction
    v_particle = particle_volume(shape, sphere_radius, aspect_ratio)
    n = int(math.ceil(fill_factor * PACKING_GUESS * math.pi * full.radius**2 * split / v_particle))
    bounding = bounding_radius(shape, sphere_radius, aspect_ratio)
    fill_height = (
        n * v_particle / (INSERT_VOLUME_FRACTION * math.pi * (full.radius - bounding) ** 2)
    )
    tube = max(fill_height + 2 * bounding, split + 4 * bounding + headroom)
    return Bed(VesselSpec(bore=bore, split_height=split, tube_height=tube), n, bounding)


def bed_context(plan, template: str, user_templates: Path | None) -> dict:
    """The template variables every pressed-bed deck shares (``plan``: settings with the particles
    and the settle speed, preset with the check interval and settle time, material, seed, numerics,
    vessel, n_particles, bounding_radius, dt, check_steps, output_every, summary())."""
    s, p, m, v = plan.settings, plan.preset, plan.material, plan.vessel
    r = p.sphere_radius
    margin = 2 * plan.bounding_radius
    mass = plan.n_particles * particle_volume(s.particle_shape, r, s.aspect_ratio) * m["density"]
    return {
        "calib_version": __version__,
        "template_version": template_version(template, user_templates),
        "summary": plan.summary(),
        "box": {
            "xlo": -v.radius - margin,
            "xhi": v.radius + margin,
            "ylo": -v.radius - margin,
            "yhi": v.radius + margin,
            "zlo": -margin,
            "zhi": v.height + margin,
        },
        "skin": 0.4 * r,
        "dt": plan.dt,
        **partials_context(
            m,
            shape=s.particle_shape,
            sphere_radius=r,
            aspect_ratio=s.aspect_ratio,
            seed=plan.seed,
            n_particles=plan.n_particles,
            numerics=plan.numerics,
        ),
        "fill": {
            "radius": v.radius - 1.05 * plan.bounding_radius,
            "zlo": 1.05 * plan.bounding_radius,
            "zhi": v.height - 1.05 * plan.bounding_radius,
        },
        "check_steps": plan.check_steps,
        "max_checks": plan.settle_checks,
        "ke_threshold": 0.5 * mass * s.settle_speed**2,
        "split_height": v.split,
        "approach_speed": s.approach_speed,
        "hold_dz": s.hold_speed * p.check_interval,
        "output_every": plan.output_every,
        "thermo_every": max(plan.output_every, plan.check_steps),
    }


def parse_bed(
    run_dir: Path, plan, raw_file: str, columns: int, wall: str
) -> tuple[dict, dict, np.ndarray, object]:
    """The checks of a pressed-bed run's fill, split and stability: (result so far, the CALIB marks,
    the averaged raw rows without their step column, ``fail(reason)``).  The raw file's last column
    is the fastest particle's speed."""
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
        fail(f"{(split_atoms - final_atoms) // per_body} particles were lost under the {wall}")
    split_path = Path(run_dir) / "split.dump"
    split = single_frame(split_path, fail) if split_path.is_file() else None
    if split is not None:
        rho, n = bulk_density(pd.DataFrame(split), plan.vessel.split_volume)
        result["bulk_density_g_ml"] = rho * 1e-3
        result["particles"] = n
    raw_path = Path(run_dir) / raw_file
    # the step column first (fix ave/time), dropped
    raw = (
        read_columns(raw_path, columns)[:, 1:] if raw_path.is_file() else np.zeros((0, columns - 1))
    )
    if len(raw):
        vmax = float(np.nanmax(raw[:, -1]))
        result["max_speed_m_s"] = vmax
        if vmax > FREE_FALL_FACTOR * math.sqrt(2 * GRAVITY * plan.vessel.height):
            fail(
                f"a particle reached {vmax:.2g} m/s under the {wall}: the contact model went "
                "unstable at this time step"
            )
    return result, marks, raw, fail
