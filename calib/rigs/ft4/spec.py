"""One FT4 run's spec and plan, and the files it writes.

:func:`ft4_spec` turns the FT4 settings and a material into the run's self-contained spec
(everything that defines the run and nothing else: the hash of it names the run directory);
:func:`plan_from_spec` derives every number of the deck from it.
"""

from __future__ import annotations

from pathlib import Path

from ...material.properties import Material
from ...material.timestep import Numerics
from ..base import run_spec
from . import deck as ft4_deck
from .geometry import blade_mesh, vessel_mesh
from .presets import get_preset

RAW = ft4_deck.RAW
SPEED = ft4_deck.SPEED
TRAVERSES = "ft4_traverses.csv"  # every traverse's curve, of a cycle
RESULT_VERSION = 2  # bump when the parsed responses change meaning (it renames every run)
CURVE = "ft4.csv"


def ft4_spec(
    settings,
    material: Material,
    *,
    preset: str,
    seed: int,
    numerics: Numerics,
    build: str,
    template_dir: Path | None = None,
) -> dict:
    """The canonical spec of one FT4 run of these settings and this material at ``preset``, made
    with the LIGGGHTS ``build`` (:func:`calib.runs.liggghts.build_id`).

    It holds what determines the result and nothing else: not the names of the calibrated
    parameters (the material holds every value), not where the templates are (their content is
    hashed; the directory goes under ``paths``, which the run id ignores).  Stress Bond numbers
    become SI values for this preset's particles (:mod:`calib.material.adhesion`)."""
    return run_spec(
        material,
        deck="ft4_bfe",
        result_version=RESULT_VERSION,
        template=ft4_deck.TEMPLATE,
        settings_key="ft4",
        settings=ft4_deck.settings_dict(settings),
        build=build,
        preset=preset,
        seed=seed,
        numerics=numerics,
        sphere_radius=get_preset(preset).sphere_radius,
        template_dir=template_dir,
        plan_of=plan_from_spec,
        meshes_of=lambda plan: [vessel_mesh(plan.vessel), blade_mesh(plan.blade)],
    )


def plan_from_spec(spec: dict) -> ft4_deck.DeckPlan:
    settings = ft4_deck.settings_from_dict(spec["ft4"])
    material = Material.build(spec["contact_model"], spec["material"])
    return ft4_deck.plan_ft4(
        settings,
        material,
        get_preset(spec["preset"]),
        int(spec["seed"]),
        Numerics.of(spec.get("numerics")),
    )
