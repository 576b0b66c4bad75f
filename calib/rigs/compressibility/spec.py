"""One compressibility run's plan (every number of the deck, derived from its spec: the rig's
``spec``, in ``calib.rigs.base.CalibratedRig``)."""

from __future__ import annotations

from dataclasses import asdict

from ...material.properties import Material
from ...material.timestep import Numerics
from . import deck
from .presets import get_preset

RESULT_VERSION = 1


def settings_dict(settings: deck.CompressibilitySettings) -> dict:
    out = asdict(settings)
    out["normal_stresses"] = list(out["normal_stresses"])
    return out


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
