"""The single-contact deck: one sphere held still (or a plane wall), another driven along z.

The driven sphere starts ``gap_fraction`` delta_max clear of contact, approaches at constant speed
to the overlap delta_max at which first loading reaches the requested peak force, and retracts at
the same speed to ``gap_fraction`` delta_max beyond separation.  ``turns`` (fractions of delta_max,
default ``(1,)``) can add turning points on the way, e.g. ``(0.7, 0.3, 1)``: load to 0.7 delta_max,
unload to 0.3 (into the adhesive branch when there is one), re-load past the first maximum to
delta_max, then pull off.  Both bodies move by prescription
(``fix move linear``; the still sphere has no integrator), gravity is off, so the contact sees
exactly the overlap history and the normal velocity of ``imposed_history``.

The time step is calib's own rule (``calib.material.timestep.stable_timestep``, derived for two
spheres of this radius).  The motion is prescribed, so no integration can go unstable here: the
step only sets how finely the overlap history is resolved (the overlap changes by about
1e-5 delta_max per step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np

from ... import __version__
from ...errors import CalibError
from ...material.contact import (
    PAIRS,
    Contact,
    contact_of,
    hertz_sjkr2_force,
    loading_force,
    overlap_at_force,
)
from ...material.properties import Material
from ...material.timestep import stable_timestep
from ..render import render, template_version

TEMPLATE = "contact.liggghts.j2"
RAW = "contact_raw.txt"
DEFAULT_OVERLAP_FRACTION = 0.02  # default peak: first-loading force at delta = 0.02 R


@dataclass(frozen=True)
class ContactSettings:
    samples_approach: int = 100  # samples written on the way in (the way out has as many per um)
    steps_per_sample: int = 1000
    gap_fraction: float = 0.1  # clearance before and after contact, in units of delta_max
    turns: tuple[float, ...] = (1.0,)  # turning overlaps / delta_max; the largest must be 1

    def validate(self) -> None:
        t = tuple(self.turns)
        if not t or max(t) != 1.0 or min(t) <= 0.0 or any(a == b for a, b in pairwise(t)):
            raise CalibError(
                "turns must be distinct positive fractions of delta_max whose "
                f"largest is 1, got {t}",
                field="turns",
            )
        if self.samples_approach < 10:
            raise CalibError(
                f"samples_approach must be at least 10, got {self.samples_approach}",
                field="samples_approach",
            )
        if self.steps_per_sample < 1:
            raise CalibError(
                f"steps_per_sample must be at least 1, got {self.steps_per_sample}",
                field="steps_per_sample",
            )
        if not 0.0 < self.gap_fraction <= 1.0:
            raise CalibError(
                f"gap_fraction must be in (0, 1], got {self.gap_fraction:g}", field="gap_fraction"
            )


@dataclass(frozen=True)
class ContactPlan:
    material: Material
    contact: Contact
    settings: ContactSettings
    peak_force: float  # N, first-loading force at delta_max (no damping)
    delta_max: float  # m
    gap: float  # m
    speed: float  # m/s, nominal; each segment's own speed hits its end overlap on a sampled step
    timestep: dict
    waypoints: tuple[float, ...]  # m: overlaps at the start, at each turn and at the end
    segment_steps: tuple[int, ...]

    @property
    def total_steps(self) -> int:
        return sum(self.segment_steps)

    @property
    def segment_speeds(self) -> tuple[float, ...]:
        """d(delta)/dt of each segment (m/s, > 0 approaching)."""
        w = self.waypoints
        return tuple(
            (b - a) / (n * self.dt)
            for (a, b), n in zip(pairwise(w), self.segment_steps, strict=True)
        )

    @property
    def pair(self) -> str:
        return self.contact.pair

    @property
    def radius(self) -> float:
        return self.contact.radius_i

    @property
    def dt(self) -> float:
        return self.timestep["timestep_s"]

    @property
    def damping_force(self) -> float:
        """|gamma_n vn| (N) at delta_max: the damping part of the force at the turning point."""
        c = self.contact
        if c.model == "eepa":
            return c.eepa_gamma_n * self.speed

        return abs(
            float(
                hertz_sjkr2_force(np.array([self.delta_max]), c, -self.speed).force[0]
                - hertz_sjkr2_force(np.array([self.delta_max]), c).force[0]
            )
        )

    def summary(self) -> dict:
        return {
            "contact_model": self.material.model,
            "pair": self.pair,
            "sphere_radius_mm": self.radius * 1e3,
            "peak_force_mN": self.peak_force * 1e3,
            "delta_max_um": self.delta_max * 1e6,
            "gap_um": self.gap * 1e6,
            "speed_mm_s": self.speed * 1e3,
            "damping_at_peak_mN": self.damping_force * 1e3,
            "turns_um": " ".join(f"{w * 1e6:.4g}" for w in self.waypoints[1:-1]),
            "total_steps": self.total_steps,
            "steps_per_sample": self.settings.steps_per_sample,
            **self.timestep,
        }


def plan_contact(
    material: Material,
    *,
    pair: str = "sphere-sphere",
    radius: float,
    peak_force: float | None = None,
    settings: ContactSettings | None = None,
) -> ContactPlan:
    """Every number of the deck: the turning overlap from the peak force (N), the speed from the
    number of steps of the approach, the step from calib's rule."""
    settings = settings or ContactSettings()
    settings.validate()
    if pair not in PAIRS:
        raise CalibError(f"pair must be one of {', '.join(PAIRS)}, got {pair!r}", field="pair")
    contact = contact_of(material, pair, radius)
    if peak_force is None:
        peak_force = loading_force(DEFAULT_OVERLAP_FRACTION * radius, contact)
        if not peak_force > 0:
            raise CalibError(
                "the default peak force (first loading at 2 % of the radius) is not repulsive "
                "for this material; give one",
                field="peak_force_mN",
            )
    elif not (math.isfinite(peak_force) and peak_force > 0):
        raise CalibError(
            f"must be a positive force, got {peak_force * 1e3:g} mN", field="peak_force_mN"
        )
    delta_max = overlap_at_force(peak_force, contact)
    ts = stable_timestep(material, radius, shape="sphere")
    gap = settings.gap_fraction * delta_max
    sps = settings.steps_per_sample
    speed = (delta_max + gap) / (settings.samples_approach * sps * ts.dt)
    waypoints = (-gap, *(f * delta_max for f in settings.turns), -gap)
    steps = tuple(
        sps * max(1, round(abs(b - a) / (speed * ts.dt * sps))) for a, b in pairwise(waypoints)
    )
    return ContactPlan(
        material,
        contact,
        settings,
        float(peak_force),
        delta_max,
        gap,
        speed,
        ts.as_dict(),
        waypoints,
        steps,
    )


def start_separation(plan: ContactPlan) -> float:
    """Centre height (m) of the driven sphere at step 0 (the still sphere or the wall at z = 0)."""
    r = plan.radius
    return (r if plan.pair == "sphere-wall" else 2.0 * r) + plan.gap


def imposed_history(plan: ContactPlan, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Overlap (m) and relative normal velocity (m/s, negative approaching) at the given steps, as
    the deck prescribes them (the force of step n is computed with the velocity of step n)."""
    steps = np.asarray(steps, dtype=float)
    ends = np.cumsum(plan.segment_steps)
    seg = np.minimum(
        np.searchsorted(ends, steps, side="left"), len(ends) - 1
    )  # step == end: that segment
    starts = ends - np.asarray(plan.segment_steps)
    w = np.asarray(plan.waypoints)
    n = np.asarray(plan.segment_steps, dtype=float)
    frac = (steps - starts[seg]) / n[seg]
    delta = w[seg] + (w[seg + 1] - w[seg]) * frac
    vn = -np.asarray(plan.segment_speeds)[seg]
    return delta, vn


def context(plan: ContactPlan, user_templates: Path | None = None) -> dict:
    r = plan.radius
    z0 = start_separation(plan)
    wall = plan.pair == "sphere-wall"
    return {
        "calib_version": __version__,
        "template_version": template_version(TEMPLATE, user_templates),
        "summary": plan.summary(),
        "material": plan.material,
        "property_lines": plan.material.property_lines(),
        "pair_model": plan.material.pair_style(),
        "model_switches": "",  # prescribed motion: nothing to integrate, LIGGGHTS defaults
        "wall": wall,
        "box": {
            "xlo": -2 * r,
            "xhi": 2 * r,
            "ylo": -2 * r,
            "yhi": 2 * r,
            "zlo": -r if wall else -2 * r,
            "zhi": z0 + 2 * r,
        },
        "skin": 0.2 * r,
        "dt": plan.dt,
        "radius": r,
        "density": plan.material["density"],
        # full precision: at 9 digits a millimetre position is off by up to 1e-12 m, which shows
        # against the closed form at the 1e-7 level
        "z_start": f"{z0:.17g}",
        # velocity of the driven sphere along z (it sits above): -d(delta)/dt
        "segments": [
            {"vz": f"{-v:.17g}", "steps": n, "to_um": w * 1e6}
            for v, n, w in zip(
                plan.segment_speeds, plan.segment_steps, plan.waypoints[1:], strict=True
            )
        ],
        "total_steps": plan.total_steps,
        "sample_every": plan.settings.steps_per_sample,
        "raw_file": RAW,
    }


def write_contact_deck(
    run_dir: Path, plan: ContactPlan, user_templates: Path | None = None
) -> Path:
    """Render ``in.liggghts`` into ``run_dir``; returns its path."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    deck = run_dir / "in.liggghts"
    deck.write_text(render(TEMPLATE, context(plan, user_templates), user_templates))
    return deck
