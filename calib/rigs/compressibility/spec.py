"""One compressibility run's spec (everything that defines the run: its hash names the run
directory) and its plan."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from ...material.properties import Material
from ...material.timestep import Numerics
from ..base import run_spec
from ..geometry import mesh_digest
from . import deck
from .presets import get_preset

RESULT_VERSION = 1


def settings_dict(settings: deck.CompressibilitySettings) -> dict:
    out = asdict(settings)
    out["normal_stresses"] = list(out["normal_stresses"])
    return out


def compressibility_spec(experiment, values: dict[str, float], *, build: str, preset: str | None = None,
                         template_dir: Path | None = None) -> dict:
    name = preset or experiment.preset
    spec = run_spec(experiment, values, deck="compressibility", result_version=RESULT_VERSION,
                    template=deck.TEMPLATE, settings_key="compressibility",
                    settings=settings_dict(experiment.settings), build=build, preset=name,
                    sphere_radius=get_preset(name).sphere_radius, template_dir=template_dir)
    plan = plan_from_spec(spec)
    spec["plan"] = plan.summary()
    spec["meshes"] = mesh_digest(deck.meshes(plan).values())
    return spec


def plan_from_spec(spec: dict) -> deck.CompressibilityPlan:
    d = dict(spec["compressibility"])
    d["normal_stresses"] = tuple(d["normal_stresses"])
    settings = deck.CompressibilitySettings(**d)
    material = Material.build(spec["contact_model"], spec["material"])
    return deck.plan_compressibility(settings, material, get_preset(spec["preset"]), int(spec["seed"]),
                                     Numerics.of(spec.get("numerics")))
