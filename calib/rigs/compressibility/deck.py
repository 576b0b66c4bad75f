"""The FT4 compressibility deck: settings, plan and rendering.

The test (Freeman Technology's compressibility module): the bed is split to the vessel's split
volume, then a vented piston presses it through a sequence of normal stresses, each held until the
bed stops moving; the compressibility at a stress is the change of the bed's volume in % of the
split volume.  Here: fill and settle as the FT4 BFE deck does (poured, not conditioned: the
conditioning blade is the BFE rig's), split; the piston, a disk ``PISTON_GAP`` sphere radii
narrower than the bore, starts ``piston_clearance`` above the bed's highest sphere and is driven by
LIGGGHTS' servo wall (``mesh/surface/stress/servo``, force control along z) to each stress's force
(stress x the bore's area).  A step holds when the piston moved less than one check interval
times ``hold_speed`` (or a slower speed where the servo is slow: below) over a check interval; a
step that never holds fails the run.

The bed's height is read where the piston first holds, at ``touch_stress`` (50 Pa, a tenth of the
FT4's first step): the compressibility at a stress is 100 (h_touch - h) / h_touch.  At the meso
scale the split bed's top is rough by a particle radius (whole particles below the split plane
stand up to a radius above it), so the split height is not where the piston meets the bed; the
real instrument's powder is fine enough that the two agree.  The piston's height
and force are written to ``compress_raw.txt`` (averaged over each output interval).

The servo's gain: the speed it commands is vel_max x kp x (relative force error), so kp is set per
step to G x F / vel_max; G = 0.2 (m/s)/N held the force within 0.01 % on the tiny bed at E = 5 MPa
and dt = 2e-5 s, and the piston oscillated from G = 0.8 (a stiffer bed, or a longer step, lowers
the bound), so G scales as (5 MPa / E) (2e-5 s / dt) for a Hertz bed.

An EEPA bed needs less, and not by that rule (``EEPA_GAIN``, ``EEPA_PRESSING_GAIN``).  Powder 1's
material at k2/k1 = 10, friction 0.5, dt = 5.9e-6 s, on two seeds:
- At the rule's G divided by k2/k1 (0.068) the piston chattered from 0.5 kPa up.  Its force swung
  between 0.28 and 0.94 N about 0.49 N from one sample to the next.  The speed limit clipped the
  swings unevenly, so the held force's average settled 2-6 % off the step's, and every run failed
  its hold check.
- At a fifth of that on the pressing steps (0.0136) the force held every step from 0.5 to 15 kPa
  to 0.1 %.  The touch kept 0.068: few contacts, no chatter.
- At k2/k1 = 1.5 the divided rule gives 6.7 times more, and both seeds failed (the held force 10 %
  off at 1 kPa, 3.7 % at the touch).  So k2/k1 does not set the bound the way the rule assumed, and
  the EEPA gains are the two that held, fixed (scaled only by 5 MPa / E).  They were checked on the
  tiny preset only (dt = 5.9e-6 s); another preset's step may need its own check.

A P servo that follows a bed creeping at speed v holds the force v / G short of its target.  So a
step holds only once the piston is slower than 0.5 x ``FORCE_TOLERANCE`` x G x F as well as
``hold_speed``.  That caps the error at half the tolerance the result checks.  It binds at the
touch of a slow servo: an EEPA bed at k2/k1 = 10 held its touch 2.1 % short under ``hold_speed``
alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ...errors import CalibError
from ...material.particles import check_particles
from ...material.properties import Material
from ...material.timestep import Numerics, stable_timestep
from ..base import check_count
from ..ft4.bed import bed_context, plan_bed
from ..ft4.geometry import FT4_SIZES, VesselSpec, vessel_mesh
from ..geometry import disk_mesh, write_stl
from ..render import render
from .presets import Preset

TEMPLATE = "compressibility.liggghts.j2"
RAW = "compress_raw.txt"
#: the FT4 compressibility test's normal stresses (Pa)
FT4_STRESSES = (500.0, 1000.0, 2000.0, 4000.0, 6000.0, 8000.0, 10000.0, 12000.0, 15000.0)
#: the piston's radius: the bore's less this many sphere radii (no sphere passes the gap)
PISTON_GAP = 0.5
SERVO_GAIN = 0.2  # (m/s)/N at the reference below
GAIN_REFERENCE = (5e6, 2e-5)  # Young's modulus (Pa), time step (s)
#: an EEPA bed's gains, (m/s)/N at E = 5 MPa whatever the time step and k2/k1: the touch's, and the
#: pressing steps' (both held powder 1's material at k2/k1 = 10 on two seeds, module docstring)
EEPA_GAIN = 0.068
EEPA_PRESSING_GAIN = 0.0136
#: the held force may differ from the step's by this fraction (the servo holds it within 0.01 %)
FORCE_TOLERANCE = 0.02


@dataclass(frozen=True)
class CompressibilitySettings:
    vessel_bore: float = 0.025  # m
    normal_stresses: tuple[float, ...] = FT4_STRESSES  # Pa, in the order applied
    particle_shape: str = "bisphere"
    aspect_ratio: float = 1.25
    contact_model: str = "eepa"
    fill_factor: float = 1.5
    settle_speed: float = 2e-3  # m/s
    approach_speed: float = 0.01  # m/s, the servo's speed limit (its approach)
    piston_clearance: float = 0.5e-3  # m above the highest sphere's top
    hold_speed: float = 5e-5  # m/s: a step holds when the piston moves slower
    touch_stress: float = 50.0  # Pa: the piston's first hold, where the bed's height is read

    def validate(self, where: str = "compressibility") -> None:
        if self.vessel_bore not in FT4_SIZES:
            raise CalibError(
                f"vessel_bore_mm must be 25 or 50, got {self.vessel_bore * 1e3:g}",
                field=f"{where}.vessel_bore_mm",
            )
        s = self.normal_stresses
        if (
            not s
            or any(not 0 < v <= 1e6 for v in s)
            or any(b <= a for a, b in zip(s, s[1:], strict=False))
        ):
            raise CalibError(
                "normal_stresses_kPa must be rising stresses in (0, 1000] kPa, e.g. [0.5, 1, 2, 4, "
                "6, 8, 10, 12, 15]",
                field=f"{where}.normal_stresses_kPa",
            )
        if len({stress_key(v) for v in s}) < len(s):
            raise CalibError(
                "normal_stresses_kPa: two stresses round to the same Pa",
                field=f"{where}.normal_stresses_kPa",
            )
        check_particles(self.particle_shape, self.aspect_ratio, where)
        check_servo(self, where)
        if not 0 <= self.piston_clearance <= 5e-3:
            raise CalibError(
                f"piston_clearance_mm must be in [0, 5], got {self.piston_clearance * 1e3:g}",
                field=f"{where}.piston_clearance_mm",
            )
        if not 0 < self.touch_stress < s[0]:
            raise CalibError(
                "touch_stress_kPa must be above 0 and below the first normal stress "
                f"({s[0] * 1e-3:g} kPa), got {self.touch_stress * 1e-3:g}",
                field=f"{where}.touch_stress_kPa",
            )


def check_servo(settings, where: str) -> None:
    """The settings of a servo wall that presses the bed (``approach_speed``, ``hold_speed``) and of
    the bed under it (``fill_factor``, ``settle_speed``): the compressibility's and the shear
    cell's."""
    if not 1.0 <= settings.fill_factor <= 3.0:
        raise CalibError(
            f"fill_factor must be in [1, 3], got {settings.fill_factor:g}",
            field=f"{where}.fill_factor",
        )
    if not 1e-4 <= settings.approach_speed <= 0.1:
        raise CalibError(
            f"approach_speed_mm_s must be in [0.1, 100], got {settings.approach_speed * 1e3:g}",
            field=f"{where}.approach_speed_mm_s",
        )
    if not 0 < settings.hold_speed <= 1e-2:
        raise CalibError(
            f"hold_speed_mm_s must be in (0, 10], got {settings.hold_speed * 1e3:g}",
            field=f"{where}.hold_speed_mm_s",
        )
    if not 0 < settings.settle_speed <= 0.1:
        raise CalibError(
            f"settle_speed_mm_s must be in (0, 100], got {settings.settle_speed * 1e3:g}",
            field=f"{where}.settle_speed_mm_s",
        )


def stress_key(stress: float) -> str:
    """The response of the compressibility at a normal stress (Pa):
    ``compressibility_pct_at_500Pa``."""
    return f"compressibility_pct_at_{int(round(stress))}Pa"


@dataclass(frozen=True)
class CompressibilityPlan:
    settings: CompressibilitySettings
    preset: Preset
    material: Material
    seed: int
    numerics: Numerics
    timestep: dict
    vessel: VesselSpec
    n_particles: int
    bounding_radius: float
    piston_radius: float
    forces: tuple[float, ...]  # N per step, the touch first
    gains: tuple[float, ...]  # kp per step, the touch first
    output_every: int
    check_steps: int
    hold_dz: tuple[float, ...]  # m per check interval below which a step holds, the touch first

    @property
    def dt(self) -> float:
        return self.timestep["timestep_s"]

    @property
    def settle_checks(self) -> int:
        return check_count(self.preset.max_settle_time, self.preset.check_interval)

    @property
    def area(self) -> float:
        """The bore's cross-section (m2): the stress is the piston force over it."""
        return math.pi * self.vessel.radius**2

    def summary(self) -> dict:
        return {
            "vessel_bore_mm": self.vessel.bore * 1e3,
            "split_height_mm": self.vessel.split * 1e3,
            "piston_diameter_mm": 2e3 * self.piston_radius,
            "normal_stresses_kPa": [v * 1e-3 for v in self.settings.normal_stresses],
            "piston_forces_N": [round(f, 9) for f in self.forces],
            "servo_kp": [round(k, 9) for k in self.gains],
            "hold_dz_m": [float(f"{d:.6g}") for d in self.hold_dz],
            "particle_shape": self.settings.particle_shape,
            "sphere_radius_mm": self.preset.sphere_radius * 1e3,
            "particles_inserted": self.n_particles,
            "contact_model": self.material.model,
            # every number the deck holds is in the run's identity (a changed preset renames the
            # runs)
            "output_every": self.output_every,
            "check_steps": self.check_steps,
            "hold_checks": [hold_checks(self, first=k == 0) for k in range(len(self.forces))],
            "max_settle_checks": self.settle_checks,
            **self.timestep,
            **self.material.switches(),
        }


def servo_gain(material: Material, dt: float, *, pressing: bool = False) -> float:
    """G (m/s per N) for this material and step (see the module's docstring): at the touch, or on
    the pressing steps."""
    e_ref, dt_ref = GAIN_REFERENCE
    softer = e_ref / material["youngs_modulus"]
    if material.model == "eepa":
        return (EEPA_PRESSING_GAIN if pressing else EEPA_GAIN) * softer
    return SERVO_GAIN * softer * (dt_ref / dt)


def plan_compressibility(
    settings: CompressibilitySettings,
    material: Material,
    preset: Preset,
    seed: int,
    numerics: Numerics | None = None,
) -> CompressibilityPlan:
    numerics = numerics or Numerics()
    settings.validate()
    r = preset.sphere_radius
    shape, ar = settings.particle_shape, settings.aspect_ratio
    bed = plan_bed(
        settings.vessel_bore,
        settings.fill_factor,
        preset.split_height_fraction,
        shape,
        r,
        ar,
        settings.piston_clearance,
    )
    vessel, n, bounding = bed.vessel, bed.n_particles, bed.bounding_radius
    ts = stable_timestep(material, r, shape=shape, aspect_ratio=ar, numerics=numerics)
    area = math.pi * vessel.radius**2
    forces = tuple(s * area for s in (settings.touch_stress, *settings.normal_stresses))
    step_gains = (
        servo_gain(material, ts.dt),
        *([servo_gain(material, ts.dt, pressing=True)] * len(settings.normal_stresses)),
    )
    gains = tuple(
        gk * f / settings.approach_speed for gk, f in zip(step_gains, forces, strict=True)
    )
    hold_dz = tuple(
        preset.check_interval * min(settings.hold_speed, 0.5 * FORCE_TOLERANCE * gk * f)
        for gk, f in zip(step_gains, forces, strict=True)
    )
    out_every = max(1, int(round(preset.output_interval / ts.dt)))
    check = max(1, int(round(preset.check_interval / ts.dt)))
    if settings.approach_speed >= 0.4 * r / (2 * ts.dt):
        raise CalibError(
            "approach_speed_mm_s is too fast for the time step (LIGGGHTS' servo needs it below "
            "skin / (2 dt))",
            field="compressibility.approach_speed_mm_s",
        )
    return CompressibilityPlan(
        settings,
        preset,
        material,
        seed,
        numerics,
        ts.as_dict(),
        vessel,
        n,
        bounding,
        vessel.radius - PISTON_GAP * r,
        forces,
        gains,
        out_every,
        check,
        hold_dz,
    )


def meshes(plan: CompressibilityPlan) -> dict:
    return {"vessel": vessel_mesh(plan.vessel), "piston": disk_mesh(plan.piston_radius, 48)}


def silent_steps(plan: CompressibilityPlan) -> int:
    return max(plan.output_every, plan.check_steps)


def context(plan: CompressibilityPlan, user_templates: Path | None = None) -> dict:
    s = plan.settings
    return {
        **bed_context(plan, TEMPLATE, user_templates),
        "start_offset": plan.preset.sphere_radius + s.piston_clearance,
        "steps": [
            {
                "index": k,
                "stress_kPa": st * 1e-3,
                "force": f,
                "kp": kp,
                "hold_dz": dz,
                "max_checks": hold_checks(plan, first=k == 0),
            }
            for k, (st, f, kp, dz) in enumerate(
                zip(
                    (s.touch_stress, *s.normal_stresses),
                    plan.forces,
                    plan.gains,
                    plan.hold_dz,
                    strict=True,
                )
            )
        ],
        "raw": RAW,
    }


def approach_time(clearance: float, length: float, kp: float, vel_max: float) -> float:
    """How long (s) a servo piston takes to come down ``clearance`` and two particle lengths more
    (the loose grains of the top it pushes first) before it carries its force: it moves at
    min(kp, 1) x vel_max until it touches."""
    return (clearance + 2 * length) / (min(kp, 1.0) * vel_max)


def hold_checks(plan, *, first: bool) -> int:
    """The checks a step may take to hold: the preset's hold time, and for the first step (the
    approach from above the bed) the time the servo takes to come down (a stiff material's gain,
    and so its approach, is slower)."""
    p = plan.preset
    budget = p.max_hold_time
    if first:
        budget += approach_time(
            plan.settings.piston_clearance,
            2 * plan.bounding_radius,
            plan.gains[0],
            plan.settings.approach_speed,
        )
    return check_count(budget, p.check_interval)


def write_compressibility_deck(
    run_dir: Path, plan: CompressibilityPlan, user_templates: Path | None = None
) -> Path:
    run_dir = Path(run_dir)
    for name, mesh in meshes(plan).items():
        write_stl(mesh, run_dir / "meshes" / f"{name}.stl")
    deck = run_dir / "in.liggghts"
    deck.write_text(render(TEMPLATE, context(plan, user_templates), user_templates))
    return deck
