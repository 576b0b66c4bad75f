"""The FT4 rotational shear cell deck: settings, plan, head geometry and rendering.

The test (Freeman Technology's shear cell module, evaluated as ASTM D7891 does): a head of radial
blades under a flat plate sinks into the split bed under the pre-shear normal stress and turns
until the shear stress is steady (pre-shear); then, at a lower normal stress, it turns until the
bed fails (the peak of the shear stress: a shear point); each shear point follows its own
pre-shear.  The shear points give the yield locus (``.analysis``).

Here: fill, settle and split as the compressibility rig does; the head is LIGGGHTS' servo wall
(``mesh/surface/stress/servo``: force control along z, the compressibility rig's pressing gain).
The servo cannot also turn (LIGGGHTS refuses a moving-mesh fix on a servo mesh), so the *vessel*
turns under the head at ``rim_speed`` instead: the same relative motion, at speeds where the
bed's rotation inertia is negligible (centripetal acceleration at the rim ``rim_speed^2 / R``,
about 0.003 g at 20 mm/s).  The torque on the head is the shear torque; with the stress uniform
over the head's face, tau = 3 T / (2 pi R^3).  Each stage: set the normal force, hold it until
the head stops (``hold_speed``), turn through the stage's angle, then turn back until the torque
falls to a tenth (the shear relieved before the normal stress changes: without it a shear point's
"peak" was the torque left over from the pre-shear).  The head's height, force
and torque are written to ``shear_raw.txt``, averaged over each output interval.

The shear rate is a setting.  The FT4 turns its head slowly (a few degrees a minute), far too
slowly for a DEM run; the plan reports the inertial number I = gamma_dot d / sqrt(sigma / rho_p)
of each stage (the shear band taken as 5 particle lengths), and a stage above ``MAX_INERTIAL``
is refused: the bed would shear as a rapid flow, not quasi-statically.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh

from ...errors import CalibError
from ...material.particles import bounding_radius, check_particles
from ...material.properties import Material
from ...material.timestep import Numerics, stable_timestep
from ..base import check_count
from ..compressibility.deck import PISTON_GAP, approach_time, check_servo, servo_gain
from ..ft4.bed import bed_context, plan_bed
from ..ft4.geometry import FT4_SIZES, VesselSpec, vessel_mesh
from ..geometry import write_stl
from ..render import THIRD_TYPE_SMOOTH, render, third_wall_type_lines
from .presets import Preset

TEMPLATE = "shear_cell.liggghts.j2"
RAW = "shear_raw.txt"
PROFILE_DUMP = "shear_velocity.dump"
#: the shear band's thickness assumed for the inertial number, in particle lengths
BAND_LENGTHS = 5.0
#: the largest inertial number a stage may shear at (quasi-static below about 1e-2)
MAX_INERTIAL = 0.02
#: after each stage the vessel turns back until the torque falls to a tenth, at most this far (deg),
#: in chunks of this many output intervals: the FT4 relieves the shear before it changes the stress
RELIEF_DEG = 10.0
RELIEF_CHUNK = 1
#: the head's vanes sink this many particle lengths into the bed (docs/rigs/shear-cell.md): enough
#: to hold a layer of powder between them, so that the head grips whatever its surface friction
VANE_HEIGHT_LENGTHS = 2.0
#: the vanes' spacing at the head's rim, in particle lengths (at half the radius, half that): the
#: gap between two vanes must take powder, not one particle wedged in it
VANE_GAP_LENGTHS = 4.0
#: the FT4 shear heads' vane count, the most a derived head gets
FT4_VANES = 18
#: the floor's vanes, in particle lengths: they keep the bed from slipping on the vessel's floor
FLOOR_VANE_LENGTHS = 1.0
#: the velocity dump: frames over the second half of the consolidation's turn
PROFILE_FRAMES = 8
#: the vanes enter the bed while the vessel turns: through the head's fall onto the bed and this
#: many degrees more.  Pushed straight down at wall friction 0.6 the tiny bed jammed under the
#: vanes' edges with them 3 mm short of their depth and crept on past the hold's budget
ENTRY_DEG = 20.0


@dataclass(frozen=True)
class ShearCellSettings:
    vessel_bore: float = 0.025  # m
    preshear_stress: float = 3000.0  # Pa
    shear_stresses: tuple[float, ...] = (
        2000.0,
        1750.0,
        1500.0,
        1250.0,
        1000.0,
    )  # Pa, each below the pre-shear
    particle_shape: str = "bisphere"
    aspect_ratio: float = 1.25
    contact_model: str = "eepa"
    fill_factor: float = 1.5
    settle_speed: float = 2e-3  # m/s
    rim_speed: float = 0.02  # m/s, the vessel's rim under the head
    # measured on the tiny bed at 3 kPa: the consolidation's shear stress rose over its first
    # 45 deg, a later pre-shear's over 6 deg; a relieved shear point rose over 3-5 deg, then stuck
    # and slipped
    consolidation_angle_deg: float = 60.0  # the first pre-shear's turn
    preshear_angle_deg: float = 20.0  # each later pre-shear's turn
    shear_angle_deg: float = 15.0  # each shear point's turn
    blades: int | None = None  # None: the most vanes (up to the FT4's 18) VANE_GAP_LENGTHS apart
    blade_height: float | None = None  # m; None: VANE_HEIGHT_LENGTHS particle lengths
    floor_blade_height: float | None = None  # m; None: FLOOR_VANE_LENGTHS particle lengths; 0: none
    # the vessel's wall and flat floor take the wall friction (True) or are frictionless (False);
    # the head and both sets of vanes always take it
    vessel_friction: bool = False
    approach_speed: float = 0.01  # m/s, the servo's speed limit
    hold_speed: float = 5e-5  # m/s: a stress holds when the head moves slower

    def validate(self, where: str = "shear_cell") -> None:
        if self.vessel_bore not in FT4_SIZES:
            raise CalibError(
                f"vessel_bore_mm must be 25 or 50, got {self.vessel_bore * 1e3:g}",
                field=f"{where}.vessel_bore_mm",
            )
        if not 0 < self.preshear_stress <= 1e6:
            raise CalibError(
                f"preshear_stress_kPa must be in (0, 1000], got {self.preshear_stress * 1e-3:g}",
                field=f"{where}.preshear_stress_kPa",
            )
        s = self.shear_stresses
        if len(s) < 2 or any(not 0 < v < self.preshear_stress for v in s):
            raise CalibError(
                "shear_stresses_kPa needs two normal stresses or more, each above 0 and below the "
                f"pre-shear's {self.preshear_stress * 1e-3:g} kPa",
                field=f"{where}.shear_stresses_kPa",
            )
        if len({round(v) for v in s}) < len(s):
            raise CalibError(
                "shear_stresses_kPa: two stresses round to the same Pa",
                field=f"{where}.shear_stresses_kPa",
            )
        check_particles(self.particle_shape, self.aspect_ratio, where)
        if not 1e-4 <= self.rim_speed <= 0.2:
            raise CalibError(
                f"rim_speed_mm_s must be in [0.1, 200], got {self.rim_speed * 1e3:g}",
                field=f"{where}.rim_speed_mm_s",
            )
        for name in ("consolidation_angle_deg", "preshear_angle_deg", "shear_angle_deg"):
            if not 1.0 <= getattr(self, name) <= 360.0:
                raise CalibError(
                    f"{name} must be in [1, 360], got {getattr(self, name):g}",
                    field=f"{where}.{name}",
                )
        if self.blades is not None and not 4 <= self.blades <= 36:
            raise CalibError(
                f"blades must be in [4, 36], got {self.blades}", field=f"{where}.blades"
            )
        check_servo(self, where)
        if self.blade_height is not None and not 0 < self.blade_height <= 10e-3:
            raise CalibError(
                f"blade_height_mm must be in (0, 10], got {self.blade_height * 1e3:g}",
                field=f"{where}.blade_height_mm",
            )
        if self.floor_blade_height is not None and not 0 <= self.floor_blade_height <= 5e-3:
            raise CalibError(
                f"floor_blade_height_mm must be in [0, 5], got {self.floor_blade_height * 1e3:g}",
                field=f"{where}.floor_blade_height_mm",
            )


def settings_dict(settings: ShearCellSettings) -> dict:
    out = asdict(settings)
    out["shear_stresses"] = list(out["shear_stresses"])
    return out


def settings_from_dict(d: dict) -> ShearCellSettings:
    d = dict(d)
    d["shear_stresses"] = tuple(d["shear_stresses"])
    return ShearCellSettings(**d)


def point_key(stress: float) -> str:
    """The response of a shear point's shear stress (kPa; the mean once the bed flows) at a normal
    stress (Pa)."""
    return f"shear_stress_kPa_at_{int(round(stress))}Pa"


PRESHEAR_KEY = "preshear_shear_stress_kPa"


@dataclass(frozen=True)
class Stage:
    """One stage of the test: ``kind`` "preshear" or "shear", its normal stress (Pa) and force (N),
    the servo's kp, the turn (rad) and its steps."""

    label: str
    kind: str
    stress: float
    force: float
    kp: float
    angle: float
    steps: int
    inertial: float


@dataclass(frozen=True)
class ShearCellPlan:
    settings: ShearCellSettings
    preset: Preset
    material: Material
    seed: int
    numerics: Numerics
    timestep: dict
    vessel: VesselSpec
    n_particles: int
    bounding_radius: float
    head_radius: float
    blades: int
    blade_height: float
    floor_blade_height: float
    stages: tuple[Stage, ...]
    omega: float  # rad/s of the vessel
    output_every: int
    check_steps: int

    @property
    def dt(self) -> float:
        return self.timestep["timestep_s"]

    @property
    def settle_checks(self) -> int:
        return check_count(self.preset.max_settle_time, self.preset.check_interval)

    @property
    def area(self) -> float:
        """The head's face (m2): the normal stress is the head's force over it, the shear stress its
        torque over the same face."""
        return math.pi * self.head_radius**2

    def shear_stress(self, torque: float) -> float:
        """tau (Pa) from the head's torque (N m): the stress uniform over the head's face."""
        return 3.0 * torque / (2.0 * math.pi * self.head_radius**3)

    def summary(self) -> dict:
        return {
            "vessel_bore_mm": self.vessel.bore * 1e3,
            "split_height_mm": self.vessel.split * 1e3,
            "head_diameter_mm": 2e3 * self.head_radius,
            "blades": self.blades,
            "blade_height_mm": self.blade_height * 1e3,
            "floor_blade_height_mm": self.floor_blade_height * 1e3,
            "vessel_friction": self.settings.vessel_friction,
            "profile_frames": PROFILE_FRAMES,
            "rim_speed_mm_s": self.settings.rim_speed * 1e3,
            # every number the deck holds is in the run's identity: the relief's too
            "relief_max_deg": RELIEF_DEG,
            "relief_chunk_steps": RELIEF_CHUNK * self.output_every,
            "entry_steps": entry_steps(self),
            "stages": [
                f"{s.label}: {s.stress * 1e-3:g} kPa, {math.degrees(s.angle):g} deg, "
                f"{s.steps} steps, kp {s.kp:.6g}, I {s.inertial:.2g}"
                for s in self.stages
            ],
            "particle_shape": self.settings.particle_shape,
            "sphere_radius_mm": self.preset.sphere_radius * 1e3,
            "particles_inserted": self.n_particles,
            "contact_model": self.material.model,
            # every number the deck holds is in the run's identity (a changed preset renames the
            # runs)
            "output_every": self.output_every,
            "check_steps": self.check_steps,
            "hold_checks": [_hold_checks(self, k, st) for k, st in enumerate(self.stages, 1)],
            "max_settle_checks": self.settle_checks,
            **self.timestep,
            **self.material.switches(),
        }


def plan_shear_cell(
    settings: ShearCellSettings,
    material: Material,
    preset: Preset,
    seed: int,
    numerics: Numerics | None = None,
) -> ShearCellPlan:
    numerics = numerics or Numerics()
    settings.validate()
    r = preset.sphere_radius
    shape, ar = settings.particle_shape, settings.aspect_ratio
    bounding = bounding_radius(shape, r, ar)
    length = 2 * bounding
    blade_h = (
        settings.blade_height if settings.blade_height is not None else VANE_HEIGHT_LENGTHS * length
    )
    floor_h = (
        settings.floor_blade_height
        if settings.floor_blade_height is not None
        else FLOOR_VANE_LENGTHS * length
    )
    bed = plan_bed(
        settings.vessel_bore,
        settings.fill_factor,
        preset.split_height_fraction,
        shape,
        r,
        ar,
        blade_h,
    )
    vessel, n = bed.vessel, bed.n_particles
    ts = stable_timestep(material, r, shape=shape, aspect_ratio=ar, numerics=numerics)
    head_radius = vessel.radius - PISTON_GAP * r
    blades = settings.blades if settings.blades is not None else vane_count(head_radius, length)
    omega = settings.rim_speed / vessel.radius
    g = servo_gain(
        material, ts.dt, pressing=True
    )  # every stage presses (1-9 kPa); EEPA: not yet run
    area = math.pi * head_radius**2
    gamma_dot = settings.rim_speed / (BAND_LENGTHS * length)

    def stage(label, kind, stress, angle_deg):
        angle = math.radians(angle_deg)
        inertial = gamma_dot * length / math.sqrt(stress / material["density"])
        if inertial > MAX_INERTIAL:
            raise CalibError(
                f"the {label} stage would shear at an inertial number of {inertial:.2g} (above "
                f"{MAX_INERTIAL:g}: a rapid flow, not a quasi-static shear); lower rim_speed_mm_s",
                field="shear_cell.rim_speed_mm_s",
            )
        force = stress * area
        return Stage(
            label,
            kind,
            stress,
            force,
            g * force / settings.approach_speed,
            angle,
            int(math.ceil(angle / omega / ts.dt)),
            inertial,
        )

    stages = [
        stage(
            "consolidation", "preshear", settings.preshear_stress, settings.consolidation_angle_deg
        )
    ]
    for k, s in enumerate(settings.shear_stresses, 1):
        if k > 1:
            stages.append(
                stage(
                    f"pre-shear {k}",
                    "preshear",
                    settings.preshear_stress,
                    settings.preshear_angle_deg,
                )
            )
        stages.append(stage(f"shear {k}", "shear", s, settings.shear_angle_deg))
    out_every = max(1, int(round(preset.output_interval / ts.dt)))
    check = max(1, int(round(preset.check_interval / ts.dt)))
    return ShearCellPlan(
        settings,
        preset,
        material,
        seed,
        numerics,
        ts.as_dict(),
        vessel,
        n,
        bounding,
        head_radius,
        blades,
        blade_h,
        floor_h,
        tuple(stages),
        omega,
        out_every,
        check,
    )


def vane_count(radius: float, particle_length: float) -> int:
    """The most vanes whose gap at the rim is VANE_GAP_LENGTHS particle lengths, 4 to FT4_VANES."""
    n = int(2 * math.pi * radius / (VANE_GAP_LENGTHS * particle_length))
    return max(4, min(FT4_VANES, n))


def floor_mesh(radius: float, blades: int, height: float) -> trimesh.Trimesh:
    """The vessel floor's radial vanes, from a fifth of the radius to the wall, ``height`` high on
    the floor (z = 0), half a pitch turned from the head's."""
    vertices, faces = [], []
    for k in range(blades):
        a = 2 * math.pi * (k + 0.5) / blades
        c, s = math.cos(a), math.sin(a)
        vertices.append(
            np.array(
                [
                    [0.2 * radius * c, 0.2 * radius * s, 0.0],
                    [radius * c, radius * s, 0.0],
                    [radius * c, radius * s, height],
                    [0.2 * radius * c, 0.2 * radius * s, height],
                ]
            )
        )
        b = 4 * k
        faces.append(np.array([[b, b + 1, b + 2], [b, b + 2, b + 3]]))
    return trimesh.Trimesh(vertices=np.vstack(vertices), faces=np.vstack(faces), process=False)


def head_mesh(
    radius: float, blades: int, blade_height: float, segments: int = 48
) -> trimesh.Trimesh:
    """The shear head: a flat disk at z = 0 and ``blades`` radial vertical blades below it, from a
    fifth of the radius to the rim (its reference point at the disk's centre)."""
    theta = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    vertices = [
        np.column_stack([radius * np.cos(theta), radius * np.sin(theta), np.zeros(segments)]),
        np.array([[0.0, 0.0, 0.0]]),
    ]
    i = np.arange(segments)
    faces = [np.column_stack([np.full(segments, segments), (i + 1) % segments, i])]
    base = segments + 1
    inner = 0.2 * radius
    for k in range(blades):
        a = 2 * math.pi * k / blades
        c, s = math.cos(a), math.sin(a)
        quad = np.array(
            [
                [inner * c, inner * s, 0.0],
                [radius * c, radius * s, 0.0],
                [radius * c, radius * s, -blade_height],
                [inner * c, inner * s, -blade_height],
            ]
        )
        vertices.append(quad)
        faces.append(np.array([[base, base + 1, base + 2], [base, base + 2, base + 3]]))
        base += 4
    return trimesh.Trimesh(vertices=np.vstack(vertices), faces=np.vstack(faces), process=False)


def meshes(plan: ShearCellPlan) -> dict:
    out = {
        "vessel": vessel_mesh(plan.vessel),
        "head": head_mesh(plan.head_radius, plan.blades, plan.blade_height),
    }
    if plan.floor_blade_height > 0:
        # inside the wall's polygon: the vanes' outer edges must not cut the wall's faces
        out["floor"] = floor_mesh(0.99 * plan.vessel.radius, plan.blades, plan.floor_blade_height)
    return out


def entry_steps(plan: ShearCellPlan) -> int:
    """The steps of the vanes' entry: the head's fall from its start onto the bed at the servo's
    speed limit, then ENTRY_DEG of turn."""
    fall = (plan.preset.sphere_radius + 0.5e-3 + plan.blade_height) / plan.settings.approach_speed
    return int(math.ceil((fall + math.radians(ENTRY_DEG) / plan.omega) / plan.dt))


def relief_steps(plan: ShearCellPlan) -> int:
    return RELIEF_CHUNK * plan.output_every


def silent_steps(plan: ShearCellPlan) -> int:
    return max(plan.output_every, plan.check_steps)


def frictionless_vessel_lines(lines: list[str]) -> list[str]:
    """The material's property lines for three atom types: 1 the powder, 2 the walls that take the
    wall friction (the head, the vanes), 3 the vessel, as type 2 but without sliding or rolling
    friction."""
    return third_wall_type_lines(lines, THIRD_TYPE_SMOOTH)


def context(plan: ShearCellPlan, user_templates: Path | None = None) -> dict:
    bed = bed_context(plan, TEMPLATE, user_templates)
    frictionless = not plan.settings.vessel_friction
    if frictionless:
        bed["property_lines"] = frictionless_vessel_lines(bed["property_lines"])
    return {
        **bed,
        "atom_types": 3 if frictionless else 2,
        "vessel_type": 3 if frictionless else 2,
        "start_offset": plan.preset.sphere_radius + 0.5e-3 + plan.blade_height,
        "period": 2 * math.pi / plan.omega,
        "stages": [
            {
                "index": k,
                "label": st.label,
                "kind": st.kind,
                "stress_kPa": st.stress * 1e-3,
                "force": st.force,
                "kp": st.kp,
                "steps": st.steps,
                "angle_deg": math.degrees(st.angle),
                "max_checks": _hold_checks(plan, k, st),
            }
            for k, st in enumerate(plan.stages, 1)
        ],
        "relief_deg": RELIEF_DEG,
        "relief_steps": relief_steps(plan),
        "relief_chunks": max(
            1, int(math.ceil(math.radians(RELIEF_DEG) / plan.omega / plan.dt / relief_steps(plan)))
        ),
        "raw": RAW,
        "floor": plan.floor_blade_height > 0,
        "entry_steps": entry_steps(plan),
        "profile_dump": PROFILE_DUMP,
        "profile_every": max(1, plan.stages[0].steps // (2 * PROFILE_FRAMES)),
    }


def _hold_checks(plan: ShearCellPlan, k: int, stage: Stage) -> int:
    """A stage's hold budget in checks; the first also waits for the head to come down."""
    budget = plan.preset.max_hold_time
    if k == 1:
        budget += approach_time(
            0.5e-3 + plan.blade_height,
            2 * plan.bounding_radius,
            stage.kp,
            plan.settings.approach_speed,
        )
    return check_count(budget, plan.preset.check_interval)


def write_shear_cell_deck(
    run_dir: Path, plan: ShearCellPlan, user_templates: Path | None = None
) -> Path:
    run_dir = Path(run_dir)
    for name, mesh in meshes(plan).items():
        write_stl(mesh, run_dir / "meshes" / f"{name}.stl")
    deck = run_dir / "in.liggghts"
    deck.write_text(render(TEMPLATE, context(plan, user_templates), user_templates))
    return deck
