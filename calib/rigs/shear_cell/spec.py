"""One shear cell run's spec (everything that defines the run: its hash names the run directory)
and its plan."""

from __future__ import annotations

from pathlib import Path

from ...material.properties import Material
from ...material.timestep import Numerics
from ..base import run_spec
from ..geometry import mesh_digest
from . import deck
from .presets import get_preset

RESULT_VERSION = 4  # 4: a shear point is its flowing mean; 2-3: signed torque, own pre-shear, head area


def shear_cell_spec(experiment, values: dict[str, float], *, build: str, preset: str | None = None,
                    template_dir: Path | None = None) -> dict:
    name = preset or experiment.preset
    spec = run_spec(experiment, values, deck="shear_cell", result_version=RESULT_VERSION, template=deck.TEMPLATE,
                    settings_key="shear_cell", settings=deck.settings_dict(experiment.settings), build=build,
                    preset=name, sphere_radius=get_preset(name).sphere_radius, template_dir=template_dir)
    plan = plan_from_spec(spec)
    spec["plan"] = plan.summary()
    spec["meshes"] = mesh_digest(deck.meshes(plan).values())
    return spec


def plan_from_spec(spec: dict) -> deck.ShearCellPlan:
    settings = deck.settings_from_dict(spec["shear_cell"])
    material = Material.build(spec["contact_model"], spec["material"])
    return deck.plan_shear_cell(settings, material, get_preset(spec["preset"]), int(spec["seed"]),
                                Numerics.of(spec.get("numerics")))
