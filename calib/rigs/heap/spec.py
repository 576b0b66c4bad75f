"""One heap run's plan (every number of the deck, derived from its spec: the rig's ``spec``,
in ``calib.rigs.base.CalibratedRig``)."""

from __future__ import annotations

from ...material.properties import Material
from ...material.timestep import Numerics
from . import deck
from .presets import get_preset

# 5: a slot's ridge (its flanks' fit); 4: the cone's heights from the centres' base; 3: the
# equivalent cone; 2: flanks cut at a gap
RESULT_VERSION = 5


def plan_from_spec(spec: dict) -> deck.HeapPlan:
    # a spec stored before the plate's surface was a setting is of a plate with the wall friction
    settings = deck.HeapSettings(**{"plate_friction": "wall", **spec["heap"]})
    material = Material.build(spec["contact_model"], spec["material"])
    return deck.plan_heap(
        settings,
        material,
        get_preset(spec["preset"]),
        int(spec["seed"]),
        Numerics.of(spec.get("numerics")),
    )
