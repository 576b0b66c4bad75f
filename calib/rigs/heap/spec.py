"""One heap run's spec (everything that defines the run: its hash names the run directory) and
its plan."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from ...material.properties import Material
from ...material.timestep import Numerics
from ..base import run_spec
from ..geometry import mesh_digest
from . import deck
from .presets import get_preset

RESULT_VERSION = 4  # 4: the cone's heights from the centres' base; 3: the equivalent cone; 2: flanks cut at a gap


def heap_spec(experiment, values: dict[str, float], *, build: str, preset: str | None = None,
              template_dir: Path | None = None) -> dict:
    name = preset or experiment.preset
    spec = run_spec(experiment, values, deck="heap", result_version=RESULT_VERSION, template=deck.TEMPLATE,
                    settings_key="heap", settings=asdict(experiment.settings), build=build, preset=name,
                    sphere_radius=get_preset(name).sphere_radius, template_dir=template_dir)
    plan = plan_from_spec(spec)
    spec["plan"] = plan.summary()
    spec["meshes"] = mesh_digest(deck.meshes(plan).values())
    return spec


def plan_from_spec(spec: dict) -> deck.HeapPlan:
    settings = deck.HeapSettings(**spec["heap"])
    material = Material.build(spec["contact_model"], spec["material"])
    return deck.plan_heap(settings, material, get_preset(spec["preset"]), int(spec["seed"]),
                          Numerics.of(spec.get("numerics")))
