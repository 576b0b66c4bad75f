"""One heap run's spec (everything that defines the run: its hash names the run directory) and
its plan."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from ...decks.geometry import mesh_digest
from ...decks.materials import Material
from ...decks.render import template_version
from ...decks.timestep import Numerics
from . import deck
from .presets import get_preset

RESULT_VERSION = 1


def heap_spec(experiment, values: dict[str, float], *, build: str, preset: str | None = None,
              template_dir: Path | None = None) -> dict:
    preset_name = preset or experiment.preset
    material = experiment.material(values).at_size(get_preset(preset_name).sphere_radius,
                                                   where=f"{experiment.path}: material")
    spec = {
        "deck": "heap",
        "result_version": RESULT_VERSION,
        "template_version": template_version(deck.TEMPLATE, template_dir),
        "liggghts": build,
        "preset": preset_name,
        "seed": experiment.seed,
        "heap": asdict(experiment.settings),
        "contact_model": material.model,
        "material": dict(sorted(material.values.items())),
        "numerics": experiment.numerics.as_dict(),
        "paths": {"templates": str(Path(template_dir).resolve()) if template_dir else None},
    }
    plan = plan_from_spec(spec)
    spec["plan"] = plan.summary()
    spec["meshes"] = mesh_digest(deck.meshes(plan).values())
    return spec


def plan_from_spec(spec: dict) -> deck.HeapPlan:
    settings = deck.HeapSettings(**spec["heap"])
    material = Material.build(spec["contact_model"], spec["material"])
    return deck.plan_heap(settings, material, get_preset(spec["preset"]), int(spec["seed"]),
                          Numerics.of(spec.get("numerics")))
