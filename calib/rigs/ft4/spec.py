"""One FT4 run's plan (every number of the deck, derived from its spec: the rig's ``spec``, in
``calib.rigs.base.CalibratedRig``) and the files it writes."""

from __future__ import annotations

from ...material.properties import Material
from ...material.timestep import Numerics
from . import deck as ft4_deck
from .presets import get_preset

RAW = ft4_deck.RAW
SPEED = ft4_deck.SPEED
TRAVERSES = "ft4_traverses.csv"  # every traverse's curve, of a cycle
RESULT_VERSION = 2  # bump when the parsed responses change meaning (it renames every run)
CURVE = "ft4.csv"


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
