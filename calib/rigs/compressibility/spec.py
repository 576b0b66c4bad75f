"""One compressibility run's spec (everything that defines the run: its hash names the run
directory) and its plan."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from ...material.properties import Material
from ...material.timestep import Numerics
from ..base import run_spec
from . import deck
from .presets import get_preset

RESULT_VERSION = 1


def settings_dict(settings: deck.CompressibilitySettings) -> dict:
    out = asdict(settings)
    out["normal_stresses"] = list(out["normal_stresses"])
    return out


def compressibility_spec(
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
        deck="compressibility",
        result_version=RESULT_VERSION,
        template=deck.TEMPLATE,
        settings_key="compressibility",
        settings=settings_dict(settings),
        build=build,
        preset=preset,
        seed=seed,
        numerics=numerics,
        sphere_radius=get_preset(preset).sphere_radius,
        template_dir=template_dir,
        plan_of=plan_from_spec,
        meshes_of=lambda plan: deck.meshes(plan).values(),
    )


def plan_from_spec(spec: dict) -> deck.CompressibilityPlan:
    d = dict(spec["compressibility"])
    d["normal_stresses"] = tuple(d["normal_stresses"])
    settings = deck.CompressibilitySettings(**d)
    material = Material.build(spec["contact_model"], spec["material"])
    return deck.plan_compressibility(
        settings,
        material,
        get_preset(spec["preset"]),
        int(spec["seed"]),
        Numerics.of(spec.get("numerics")),
    )
