"""The dosing-wheel deck: presets, the plan (every number the template needs) and rendering.

Stages of ``templates/dosing_wheel.liggghts.j2``:

1. fill: particles placed at random without overlap (``fix insert/pack``) in the hopper's
   chimney (rainfall) and in each pocket (so every dose unit holds powder at the start of
   discharge, as in the paper's Figure 7), the wheel at rest;
2. settle until the kinetic energy falls below ``settle_speed^2 / 2`` per unit mass
   (``partials/settle.j2``);
3. discharge: the wheel turns at ``speed_rpm`` for ``time_s`` (in the sense of increasing x-z
   angle, i.e. about -y), the floor vibrates (``wiggle`` in z), the outlet plane counts the
   mass that leaves (``fix massflow/mesh``), the sink below the floor catches what falls off it
   (a wall: nothing is deleted, so the final dump accounts for every body).  Dumps every output
   interval: particles, particle-particle contacts, particle-wall contacts, and a line of
   wheel/floor forces and outlet/sink mass.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from ... import __version__
from ...errors import CalibError
from ...material.particles import (
    SHAPES,
    bisphere_offsets,
    particle_volume,
    prime_seed,
    spheres_per_body,
)
from ...material.properties import Material
from ...material.timestep import Numerics, stable_timestep
from ..render import partials_context, render, template_version
from .geometry import MESHES, DosingGeometry, sink_half_extent, write_meshes

TEMPLATE = "dosing_wheel.liggghts.j2"
POCKET_FILL_FRACTION = 0.22  # solid fraction placed in each pocket by insert/pack
INSERT_VOLUME_FRACTION = 0.18  # solid fraction of the rainfall space in the chimney
MESH_IDS = {"wheel": 0, "housing": 1, "hopper": 2, "floor": 3, "sink": 4}  # order in fix wall/gran


@dataclass(frozen=True)
class DosingPreset:
    name: str
    sphere_radius: float  # m
    n_particles: int  # bodies inserted in total (hopper + pockets)
    geometry_scale: float  # lengths of the default geometry times this
    time_s: float  # default physical time of rotation
    speed_rpm: float  # default wheel speed
    output_interval: float  # s between dumps
    max_settle_time: float  # s
    description: str


PRESETS: dict[str, DosingPreset] = {
    "tiny": DosingPreset(
        "tiny",
        1.0e-3,
        300,
        1.0,
        1.0,
        60.0,
        0.02,
        0.6,
        "tests: 300 bi-spheres of 2 mm, 1 s at 60 rpm, well under a minute on one core",
    ),
    # quick turns once: a pocket holds ~380 bodies, so two turns (4 s) emptied the hopper (99.8 % of
    # the powder dosed); one turn doses about half of it and the hopper still feeds the last pocket
    "quick": DosingPreset(
        "quick",
        0.7e-3,
        3000,
        1.5,
        2.0,
        30.0,
        0.05,
        1.0,
        "demo: 3000 bi-spheres, a 52 mm wheel, one turn (2 s at 30 rpm), "
        "~10 min on one core (Hertz)",
    ),
    "paper": DosingPreset(
        "paper",
        0.5e-3,
        120000,
        5.0,
        22.0,
        10.0,
        0.1,
        2.0,
        "the paper: 1.2e5 bi-spheres, a 175 mm wheel, 22 s (a GPU-scale run; days on one core)",
    ),
}


def get_preset(name: str) -> DosingPreset:
    try:
        return PRESETS[name]
    except KeyError:
        raise CalibError(
            f"unknown dosing preset {name!r}; use one of {', '.join(PRESETS)}", field="preset"
        ) from None


@dataclass(frozen=True)
class DosingSettings:
    """What a user chooses for a dosing run (SI; rpm and s where named so)."""

    speed_rpm: float = 60.0
    time_s: float = 1.0
    particle_shape: str = "bisphere"
    aspect_ratio: float = 1.25
    vibration_amplitude: float = 0.2e-3  # m, floor wiggle in z
    vibration_frequency: float = 50.0  # Hz
    settle_speed: float = 5e-3  # m/s rms under which the bed counts as settled
    #: m, each sphere's radius; None: the preset's.  Another size keeps the preset's wheel and the
    #: powder's volume (the bodies scale with the cube of the size ratio), so that a material runs
    #: at the particle size it was calibrated at
    sphere_radius: float | None = None

    def validate(self) -> None:
        if not 0 < self.speed_rpm <= 600:
            raise CalibError(
                f"speed_rpm must be in (0, 600], got {self.speed_rpm:g}", field="speed_rpm"
            )
        if not 0 < self.time_s <= 1000:
            raise CalibError(f"time_s must be in (0, 1000], got {self.time_s:g}", field="time_s")
        if self.particle_shape not in SHAPES:
            raise CalibError(f"particle_shape must be one of {SHAPES}", field="particle_shape")
        if not 1.0 < self.aspect_ratio < 2.0:
            raise CalibError(
                f"aspect_ratio must be in (1, 2), got {self.aspect_ratio:g}", field="aspect_ratio"
            )
        if self.vibration_amplitude < 0 or self.vibration_frequency <= 0:
            raise CalibError(
                "vibration amplitude must be >= 0 and frequency > 0", field="vibration"
            )
        if self.sphere_radius is not None and not 1e-5 <= self.sphere_radius <= 1e-2:
            raise CalibError(
                f"must be in [0.01, 10] mm, got {self.sphere_radius * 1e3:g}",
                field="sphere_radius_mm",
            )

    def radius(self, preset: DosingPreset) -> float:
        """Each sphere's radius (m) in a run at ``preset``."""
        return preset.sphere_radius if self.sphere_radius is None else self.sphere_radius

    def bodies(self, preset: DosingPreset) -> int:
        """The bodies a run at ``preset`` inserts: the preset's, scaled to its powder volume."""
        return int(round(preset.n_particles * (preset.sphere_radius / self.radius(preset)) ** 3))

    def as_spec(self) -> dict:
        """The settings as a spec holds them; the preset's own size is left out, so that a run at
        it keeps the id it had before sizes could be chosen."""
        out = asdict(self)
        if out["sphere_radius"] is None:
            del out["sphere_radius"]
        return out


@dataclass(frozen=True)
class DosingPlan:
    settings: DosingSettings
    preset: DosingPreset
    material: Material
    geometry: DosingGeometry
    seed: int
    timestep: dict
    bounding_radius: float
    particle_volume: float
    n_per_pocket: int
    n_hopper: int
    rotate_steps: int
    output_every: int
    numerics: Numerics = Numerics()

    @property
    def n_particles(self) -> int:
        return self.n_hopper + self.n_per_pocket * self.geometry.n_pockets

    @property
    def sphere_radius(self) -> float:
        """Each sphere's radius (m)."""
        return self.settings.radius(self.preset)

    @property
    def period(self) -> float:
        return 60.0 / self.settings.speed_rpm

    def summary(self) -> dict:
        g = self.geometry
        return {
            "wheel_diameter_mm": 2e3 * g.wheel_radius,
            "wheel_width_mm": 1e3 * g.wheel_width,
            "n_pockets": g.n_pockets,
            "pocket_volume_ml": g.pocket_volume * 1e6,
            "speed_rpm": self.settings.speed_rpm,
            "rotation_time_s": self.settings.time_s,
            "particle_shape": self.settings.particle_shape,
            "sphere_radius_mm": self.sphere_radius * 1e3,
            "particles_planned": self.n_particles,
            "particles_per_pocket": self.n_per_pocket,
            "contact_model": self.material.model,
            "rotate_steps": self.rotate_steps,
            **self.timestep,
            # a deck that needs LIGGGHTS' soft_particles or hard_particles switch differs from one
            # that does not
            **self.material.switches(),
        }


def plan_dosing(
    settings: DosingSettings,
    material: Material,
    preset: DosingPreset,
    seed: int,
    geometry: DosingGeometry | None = None,
    numerics: Numerics | None = None,
) -> DosingPlan:
    settings.validate()
    numerics = numerics or Numerics()
    g = geometry or DosingGeometry().scaled(preset.geometry_scale)
    g.validate()
    r = settings.radius(preset)
    shape = settings.particle_shape
    v_p = particle_volume(shape, r, settings.aspect_ratio)
    bounding = r if shape == "sphere" else r + 0.5 * bisphere_offsets(r, settings.aspect_ratio)
    if 2 * bounding > g.pocket_depth or 2 * bounding > 0.5 * g.opening_chord:
        raise CalibError(
            f"particles of {2e3 * bounding:.2f} mm are too large for pockets "
            f"{g.pocket_depth * 1e3:.2f} mm deep and a {g.opening_chord * 1e3:.2f} mm outlet",
            field="preset",
        )
    n_pocket = int(POCKET_FILL_FRACTION * g.pocket_volume / v_p)
    n_bodies = settings.bodies(preset)
    n_hopper = n_bodies - n_pocket * g.n_pockets
    if n_hopper < 0:
        raise CalibError(
            f"preset {preset.name}: {n_bodies} particles do not fill the pockets",
            field="preset",
        )
    room = (g.hopper_top_x - 2 * bounding) * (g.hopper_top_y - 2 * bounding)
    chimney = max(g.chimney_height, n_hopper * v_p / (INSERT_VOLUME_FRACTION * room) + 2 * bounding)
    g = replace(g, chimney_height=chimney)
    ts = stable_timestep(
        material, r, shape=shape, aspect_ratio=settings.aspect_ratio, numerics=numerics
    )
    vib_period = 1.0 / settings.vibration_frequency
    dt = ts.dt
    if dt > vib_period / 50:
        raise CalibError(
            f"vibration at {settings.vibration_frequency:g} Hz is too fast for the "
            f"timestep {dt:g} s",
            field="vibration_frequency_hz",
        )
    rotate_steps = int(math.ceil(settings.time_s / dt))
    out_every = max(1, int(round(preset.output_interval / dt)))
    return DosingPlan(
        settings,
        preset,
        material,
        g,
        seed,
        ts.as_dict(),
        bounding,
        v_p,
        n_pocket,
        n_hopper,
        rotate_steps,
        out_every,
        numerics,
    )


def _pocket_regions(g: DosingGeometry, seed: int) -> list[dict]:
    out = []
    half = 0.5 * math.radians(g.pocket_angle_deg)
    for k, c in enumerate(g.pocket_centres_deg()):
        c = math.radians(c)
        a1, a2 = c - half, c + half
        out.append(
            {
                "seed": prime_seed(seed, 4 + k),
                # planes through the axis; the normal points into the wedge
                "n1": (-math.sin(a1), 0.0, math.cos(a1)),
                "n2": (math.sin(a2), 0.0, -math.cos(a2)),
            }
        )
    return out


def context(plan: DosingPlan, user_templates: Path | None = None) -> dict:
    s, p, g, m = plan.settings, plan.preset, plan.geometry, plan.material
    dt = plan.timestep["timestep_s"]
    r = plan.sphere_radius
    margin = 4 * plan.bounding_radius
    sx, sy = sink_half_extent(g)
    check_every = settle_check_steps(plan)
    total_mass = plan.n_particles * plan.particle_volume * m["density"]
    return {
        "calib_version": __version__,
        "template_version": template_version(TEMPLATE, user_templates),
        "summary": plan.summary(),
        "box": {
            "xlo": -sx - margin,
            "xhi": sx + margin,
            "ylo": -sy - margin,
            "yhi": sy + margin,
            "zlo": g.sink_z - margin,
            "zhi": g.top_z + margin,
        },
        "skin": 0.4 * r,
        "dt": dt,
        **partials_context(
            m,
            shape=s.particle_shape,
            sphere_radius=r,
            aspect_ratio=s.aspect_ratio,
            seed=plan.seed,
            n_particles=plan.n_particles,
            numerics=plan.numerics,
        ),
        "n_hopper": plan.n_hopper,
        "n_per_pocket": plan.n_per_pocket,
        "mesh_files": {name: f"meshes/{name}.stl" for name in MESHES},
        "chimney": {
            "hx": 0.5 * g.hopper_top_x,
            "hy": 0.5 * g.hopper_top_y,
            "zlo": g.hopper_top_z,
            "zhi": g.top_z,
        },
        "pocket": {
            "r_in": g.wheel_radius - g.pocket_depth,
            "r_out": g.wheel_radius,
            "hw": 0.5 * g.wheel_width,
        },
        "pockets": _pocket_regions(g, plan.seed),
        "check_steps": check_every,
        "max_checks": max(1, int(math.ceil(p.max_settle_time / (check_every * dt)))),
        "ke_threshold": 0.5 * total_mass * s.settle_speed**2,
        "period": plan.period,
        "vib_amplitude": s.vibration_amplitude,
        "vib_period": 1.0 / s.vibration_frequency,
        "rotate_steps": plan.rotate_steps,
        "output_every": plan.output_every,
        "thermo_every": plan.output_every,
        "floor_z": g.floor_z,
        "top_z": g.top_z,
        "sink_level": sink_level(plan),
        "spheres_per_body": spheres_per_body(s.particle_shape),
    }


SETTLE_CHECK_S = 0.02  # s of physical time between the settle loop's kinetic-energy checks


def settle_check_steps(plan: DosingPlan) -> int:
    return max(1, int(round(SETTLE_CHECK_S / plan.timestep["timestep_s"])))


def silent_steps(plan: DosingPlan) -> int:
    """The most steps the deck runs without writing anything (its thermo interval, a settle
    check)."""
    return max(plan.output_every, settle_check_steps(plan))


def sink_level(plan: DosingPlan) -> float:
    """Height under which a body's centre is on the sink: below the floor's lowest position."""
    return plan.geometry.floor_z - plan.settings.vibration_amplitude - plan.bounding_radius


def write_dosing_deck(run_dir: Path, plan: DosingPlan, user_templates: Path | None = None) -> Path:
    run_dir = Path(run_dir)
    write_meshes(plan.geometry, run_dir / "meshes")
    deck = run_dir / "in.liggghts"
    deck.write_text(render(TEMPLATE, context(plan, user_templates), user_templates))
    return deck


def settings_dict(settings: DosingSettings) -> dict:
    return asdict(settings)
