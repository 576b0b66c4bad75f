"""The dosing wheel of the paper (hopper, wheel with dose units, vibrating floor), as a rig:
parametric geometry (``geometry``), deck (``deck``), spec, parse and runs (``run``) and the
paper's analyses (``analysis``).  Its runs go through the runner and every backend like any
other."""

from __future__ import annotations

from pathlib import Path

from ...material.properties import Material
from ...material.timestep import Numerics
from ..base import Rig
from . import deck
from .run import OUTPUTS, dosing_spec, parse, plan_from_spec


class Dosing(Rig):
    name = "dosing_wheel"
    label = "dosing"
    outputs = OUTPUTS
    presets = deck.PRESETS
    observables = {
        "mass_out_g": "g",
        "mass_sink_g": "g",
        "mean_flow_rate_g_s": "g/s",
        "particles_out": "-",
    }

    def settings(
        self, preset: str, *, speed_rpm: float | None = None, time_s: float | None = None
    ) -> deck.DosingSettings:
        """The run's settings: the preset's wheel speed and dosing time unless given."""
        p = deck.get_preset(preset)
        return deck.DosingSettings(
            speed_rpm=p.speed_rpm if speed_rpm is None else speed_rpm,
            time_s=p.time_s if time_s is None else time_s,
        )

    def spec(
        self,
        settings: deck.DosingSettings,
        material: Material,
        *,
        preset: str,
        seed: int,
        numerics: Numerics,
        build: str,
        template_dir: Path | None = None,
    ) -> dict:
        return dosing_spec(
            material,
            build=build,
            speed_rpm=settings.speed_rpm,
            time_s=settings.time_s,
            preset=preset,
            seed=seed,
            settings=settings,
            template_dir=template_dir,
            numerics=numerics,
        )

    def plan_from_spec(self, spec: dict) -> deck.DosingPlan:
        return plan_from_spec(spec)

    def write(self, run_dir: Path, plan: deck.DosingPlan, template_dir: Path | None = None) -> Path:
        return deck.write_dosing_deck(run_dir, plan, template_dir)

    def silent_steps(self, plan: deck.DosingPlan) -> int:
        return deck.silent_steps(plan)

    def parse(self, run_dir: Path, spec: dict, plan=None) -> dict:
        return parse(run_dir, spec)


RIG = Dosing()
