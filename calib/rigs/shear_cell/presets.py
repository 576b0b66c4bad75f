"""The shear cell rig's presets: the compressibility rig's (the same FT4 vessel, bed and checks)."""

from __future__ import annotations

from ..compressibility.presets import PRESETS, Preset, get_preset

__all__ = ["PRESETS", "Preset", "get_preset"]
