"""One shear cell run's spec (everything that defines the run: its hash names the run directory)
and its plan."""

from __future__ import annotations

from pathlib import Path

from ...material.properties import Material
from ...material.timestep import Numerics
from ..base import run_spec
from . import deck
from .presets import get_preset

RESULT_VERSION = (
    4  # 4: a shear point is its flowing mean; 2-3: signed torque, own pre-shear, head area
)


def shear_cell_spec(
    settings,
    material: Material,
    *,
    preset: str,
    seed: int,
    numerics: Numerics,
    build: str,
    template_dir: Path | None = None,
) -> dict:
    """The canonical spec of one run of these settings and this material at ``preset`` (its hash
    names the run directory): what determines the result and nothing else."""
    return run_spec(
        material,
        deck="shear_cell",
        result_version=RESULT_VERSION,
        template=deck.TEMPLATE,
        settings_key="shear_cell",
        settings=deck.settings_dict(settings),
        build=build,
        preset=preset,
        seed=seed,
        numerics=numerics,
        sphere_radius=get_preset(preset).sphere_radius,
        template_dir=template_dir,
        plan_of=plan_from_spec,
        meshes_of=lambda plan: deck.meshes(plan).values(),
    )


def plan_from_spec(spec: dict) -> deck.ShearCellPlan:
    settings = deck.settings_from_dict(spec["shear_cell"])
    material = Material.build(spec["contact_model"], spec["material"])
    return deck.plan_shear_cell(
        settings,
        material,
        get_preset(spec["preset"]),
        int(spec["seed"]),
        Numerics.of(spec.get("numerics")),
    )
