"""The angle-of-repose deck: settings, plan and rendering.

The test (a lifted-cylinder heap, as in the poured-heap methods of ISO 4324 and ASTM C1444, with a
cylinder instead of a funnel): an open tube of bore ``bore`` stands on a flat plate and is filled
to ``fill_ratio`` bores by random rainfall; the bed settles; the tube rises at ``lift_speed``
until its lower edge is clear of the bed's top by two particle lengths; the powder slumps into a
heap, which settles.  The plate's rim (two particle lengths high, ``plate_ratio`` cylinder radii
out) keeps the particles that roll away in the domain; a heap whose toe reaches it has spread
over the whole plate, and the run fails rather than report a base-limited angle.  The final heap
is written to ``heap.dump``; the angle is fitted to its silhouette (``.analysis``).

A ``slot`` preset makes the same test quasi-2D: a slab ``slot_width`` thick, periodic along y (no
side walls), the tube replaced by two parallel gates ``bore`` apart and the round plate by a strip
with a rim at ``plate_ratio`` half-gaps on each side; the heap is a ridge.  The particles rain in
with y bounded (``insert/pack`` refuses a periodic region), and the box turns periodic along y
before the bed settles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ... import __version__
from ...errors import CalibError
from ...material.particles import bounding_radius, check_particles, particle_volume
from ...material.properties import Material
from ...material.timestep import Numerics, stable_timestep
from ..base import check_count
from ..geometry import cup_mesh, write_stl
from ..render import (
    THIRD_TYPE_ROUGH,
    partials_context,
    render,
    template_version,
    third_wall_type_lines,
)
from .presets import Preset

TEMPLATE = "heap.liggghts.j2"
PACKING_GUESS = 0.55
INSERT_VOLUME_FRACTION = 0.2
#: the plate's rim, in particle lengths
RIM_LENGTHS = 2.0
#: the plate's surfaces (``HeapSettings.plate_friction``)
PLATE_FRICTIONS = ("rough", "wall")
#: the tube rises until its lower edge is this many particle lengths above the bed's top
LIFT_CLEARANCE_LENGTHS = 2.0


@dataclass(frozen=True)
class HeapSettings:
    particle_shape: str = "bisphere"
    aspect_ratio: float = 1.25
    contact_model: str = "eepa"
    lift_speed: float = 0.01  # m/s
    fill_ratio: float = 1.0  # settled fill height / bore (a guess: the count uses PACKING_GUESS)
    plate_ratio: float = 5.0  # plate radius / cylinder radius
    settle_speed: float = (
        2e-3  # m/s, rms speed under which the bed (and the heap) counts as settled
    )
    #: what the plate's surface is to the powder: "rough" (a sliding friction of 1: the heap's
    #: base sticks, so its angle is the powder's, whatever the calibrated wall friction) or "wall"
    #: (the wall friction: a plate the base can slide on)
    plate_friction: str = "rough"

    def validate(self, where: str = "heap") -> None:
        check_particles(self.particle_shape, self.aspect_ratio, where)
        if not 1e-3 <= self.lift_speed <= 1.0:
            raise CalibError(
                f"lift_speed_mm_s must be in [1, 1000], got {self.lift_speed * 1e3:g}",
                field=f"{where}.lift_speed_mm_s",
            )
        if not 0.3 <= self.fill_ratio <= 4.0:
            raise CalibError(
                f"fill_ratio must be in [0.3, 4], got {self.fill_ratio:g}",
                field=f"{where}.fill_ratio",
            )
        if not 1.5 <= self.plate_ratio <= 10.0:
            raise CalibError(
                f"plate_ratio must be in [1.5, 10], got {self.plate_ratio:g}",
                field=f"{where}.plate_ratio",
            )
        if self.plate_friction not in PLATE_FRICTIONS:
            raise CalibError(
                f"plate_friction must be one of {', '.join(PLATE_FRICTIONS)}, "
                f"got {self.plate_friction!r}",
                field=f"{where}.plate_friction",
            )
        if not 0 < self.settle_speed <= 0.1:
            raise CalibError(
                f"settle_speed_mm_s must be in (0, 100], got {self.settle_speed * 1e3:g}",
                field=f"{where}.settle_speed_mm_s",
            )


@dataclass(frozen=True)
class HeapPlan:
    settings: HeapSettings
    preset: Preset
    material: Material
    seed: int
    numerics: Numerics
    timestep: dict
    n_particles: int
    bounding_radius: float
    radius: float  # m, the cylinder's (slot: half the gap between the gates)
    tube_height: float
    plate_radius: float  # m (slot: the strip's half-length)
    rim_height: float
    fill_top: float  # m, the insertion region's top
    lift_clearance: float
    output_every: int
    check_steps: int

    @property
    def slot(self) -> bool:
        return self.preset.geometry == "slot"

    @property
    def dt(self) -> float:
        return self.timestep["timestep_s"]

    @property
    def settle_checks(self) -> int:
        return check_count(self.preset.max_settle_time, self.preset.settle_check_interval)

    @property
    def collapse_checks(self) -> int:
        return check_count(self.preset.max_collapse_time, self.preset.settle_check_interval)

    def summary(self) -> dict:
        slot = (
            {"geometry": "slot", "slot_width_mm": self.preset.slot_width * 1e3} if self.slot else {}
        )
        return {
            **slot,
            "bore_mm": 2e3 * self.radius,
            "fill_ratio": self.settings.fill_ratio,
            "plate_radius_mm": self.plate_radius * 1e3,
            "lift_speed_mm_s": self.settings.lift_speed * 1e3,
            "particle_shape": self.settings.particle_shape,
            "sphere_radius_mm": self.preset.sphere_radius * 1e3,
            "particles_inserted": self.n_particles,
            "contact_model": self.material.model,
            # every number the deck holds is in the run's identity (a changed preset renames the
            # runs)
            "output_every": self.output_every,
            "check_steps": self.check_steps,
            "max_settle_checks": self.settle_checks,
            "max_collapse_checks": self.collapse_checks,
            "lift_clearance_mm": self.lift_clearance * 1e3,
            "tube_height_mm": self.tube_height * 1e3,
            **self.timestep,
            **self.material.switches(),
        }


def plan_heap(
    settings: HeapSettings,
    material: Material,
    preset: Preset,
    seed: int,
    numerics: Numerics | None = None,
) -> HeapPlan:
    numerics = numerics or Numerics()
    settings.validate()
    r = preset.sphere_radius
    shape, ar = settings.particle_shape, settings.aspect_ratio
    radius = 0.5 * preset.bore
    bounding = bounding_radius(shape, r, ar)
    length = 2 * bounding
    if radius < 3 * length:
        raise CalibError(
            f"the {preset.name} preset's cylinder ({preset.bore * 1e3:g} mm) is narrower than six "
            f"particle lengths ({length * 1e3:.2g} mm)",
            field="preset",
        )
    v_particle = particle_volume(shape, r, ar)
    if preset.geometry == "slot":
        if preset.slot_width < 3 * length:
            raise CalibError(
                f"the {preset.name} preset's slot ({preset.slot_width * 1e3:g} mm) is thinner than "
                f"three particle lengths ({length * 1e3:.2g} mm)",
                field="preset",
            )
        # the gap's cross-section times the slab's thickness
        section = preset.bore * preset.slot_width
        fill_section = 2 * (radius - 1.05 * bounding) * (preset.slot_width - 2.1 * bounding)
        fill_volume = INSERT_VOLUME_FRACTION * fill_section
    else:
        section = math.pi * radius**2
        fill_volume = INSERT_VOLUME_FRACTION * math.pi * (radius - 1.05 * bounding) ** 2
    n = int(math.ceil(PACKING_GUESS * section * settings.fill_ratio * preset.bore / v_particle))
    fill_top = 1.05 * bounding + n * v_particle / fill_volume
    ts = stable_timestep(material, r, shape=shape, aspect_ratio=ar, numerics=numerics)
    out_every = max(1, int(round(preset.output_interval / ts.dt)))
    check = max(1, int(round(preset.settle_check_interval / ts.dt)))
    return HeapPlan(
        settings,
        preset,
        material,
        seed,
        numerics,
        ts.as_dict(),
        n,
        bounding,
        radius,
        fill_top + length,
        settings.plate_ratio * radius,
        RIM_LENGTHS * length,
        fill_top,
        LIFT_CLEARANCE_LENGTHS * length,
        out_every,
        check,
    )


def _rectangle(corner, u, v) -> trimesh.Trimesh:
    """The rectangle spanned by ``u`` and ``v`` from ``corner``, two triangles."""
    c, u, v = (np.asarray(a, dtype=float) for a in (corner, u, v))
    return trimesh.Trimesh(
        vertices=np.array([c, c + u, c + u + v, c + v]), faces=[[0, 1, 2], [0, 2, 3]], process=False
    )


def slot_meshes(plan: HeapPlan) -> dict:
    """``{name: mesh}`` of a slot: the strip with a rim at each end and the two gates, each spanning
    the slab's periodic thickness exactly."""
    half, w = plan.plate_radius, plan.preset.slot_width
    a, rim, high = plan.radius, plan.rim_height, plan.tube_height
    ylo = -0.5 * w
    plate = [
        _rectangle([-half, ylo, 0], [2 * half, 0, 0], [0, w, 0]),
        _rectangle([half, ylo, 0], [0, w, 0], [0, 0, rim]),
        _rectangle([-half, ylo, 0], [0, 0, rim], [0, w, 0]),
    ]
    gates = [
        _rectangle([a, ylo, 0], [0, w, 0], [0, 0, high]),
        _rectangle([-a, ylo, 0], [0, 0, high], [0, w, 0]),
    ]
    return {"plate": trimesh.util.concatenate(plate), "tube": trimesh.util.concatenate(gates)}


def meshes(plan: HeapPlan) -> dict:
    """``{name: mesh}``: the plate with its rim (a shallow cup) and the open tube on it (a slot:
    ``slot_meshes``)."""
    if plan.slot:
        return slot_meshes(plan)
    return {
        "plate": cup_mesh(plan.plate_radius, plan.rim_height, 96),
        "tube": cup_mesh(plan.radius, plan.tube_height, 48, floor=False),
    }


def silent_steps(plan: HeapPlan) -> int:
    return max(plan.output_every, plan.check_steps)


def context(plan: HeapPlan, user_templates: Path | None = None) -> dict:
    s, p, m = plan.settings, plan.preset, plan.material
    r = p.sphere_radius
    margin = 2 * plan.bounding_radius
    mass = plan.n_particles * particle_volume(s.particle_shape, r, s.aspect_ratio) * m["density"]
    # the tube rises at most the insertion region's height (the bed's top is below it)
    top = plan.tube_height + plan.fill_top + plan.lift_clearance
    y_half = 0.5 * p.slot_width if plan.slot else plan.plate_radius + margin
    materials = partials_context(
        m,
        shape=s.particle_shape,
        sphere_radius=r,
        aspect_ratio=s.aspect_ratio,
        seed=plan.seed,
        n_particles=plan.n_particles,
        numerics=plan.numerics,
    )
    rough = s.plate_friction == "rough"
    if rough:  # the plate is atom type 3: a sliding friction of 1, the wall's rolling friction
        materials["property_lines"] = third_wall_type_lines(
            materials["property_lines"], THIRD_TYPE_ROUGH
        )
    return {
        "calib_version": __version__,
        "template_version": template_version(TEMPLATE, user_templates),
        "summary": plan.summary(),
        "box": {
            "xlo": -plan.plate_radius - margin,
            "xhi": plan.plate_radius + margin,
            "ylo": -y_half,
            "yhi": y_half,
            "zlo": -margin,
            "zhi": top + margin,
        },
        "skin": 0.4 * r,
        "dt": plan.dt,
        **materials,
        "atom_types": 3 if rough else 2,
        "plate_type": 3 if rough else 2,
        "slot": plan.slot,
        "fill": {
            "radius": plan.radius - 1.05 * plan.bounding_radius,
            "y_half": 0.5 * p.slot_width - 1.05 * plan.bounding_radius,
            "zlo": 1.05 * plan.bounding_radius,
            "zhi": plan.fill_top,
        },
        "check_steps": plan.check_steps,
        "max_checks": plan.settle_checks,
        "max_collapse_checks": plan.collapse_checks,
        "ke_threshold": 0.5 * mass * s.settle_speed**2,
        "lift_speed": s.lift_speed,
        "lift_clearance": plan.lift_clearance,
        "output_every": plan.output_every,
        "thermo_every": silent_steps(plan),
    }


def write_heap_deck(run_dir: Path, plan: HeapPlan, user_templates: Path | None = None) -> Path:
    run_dir = Path(run_dir)
    for name, mesh in meshes(plan).items():
        write_stl(mesh, run_dir / "meshes" / f"{name}.stl")
    deck = run_dir / "in.liggghts"
    deck.write_text(render(TEMPLATE, context(plan, user_templates), user_templates))
    return deck
