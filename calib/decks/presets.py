"""Fidelity presets.  A preset scales particle size, bed height and output interval, never the
FT4 kinematics (tip speed and helix angle stay those of the experiment)."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import CalibError


@dataclass(frozen=True)
class Preset:
    name: str
    sphere_radius: float  # m, radius of each sphere of the bi-sphere (or of the sphere)
    split_height_fraction: float  # bed (split) height / the vessel's FT4 split height
    output_interval: float  # s of physical time between written samples
    settle_check_interval: float  # s between kinetic-energy checks
    max_settle_time: float  # s; a bed still moving then fails the run
    description: str


PRESETS: dict[str, Preset] = {
    "tiny": Preset("tiny", 1.25e-3, 0.40, 0.01, 0.02, 1.0,
                   "tests: ~250 bi-spheres, 8 mm bed, a whole run in well under a minute on one core"),
    "quick": Preset("quick", 1.0e-3, 0.60, 0.005, 0.02, 1.5,
                    "demo and laptops: ~900 bi-spheres, 12 mm bed, minutes on one core"),
    "paper": Preset("paper", 0.4e-3, 1.0, 0.002, 0.02, 2.0,
                    "the full vessel at the meso scale: ~22000 bi-spheres, hours on one core"),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise CalibError(f"unknown preset {name!r}; use one of {', '.join(PRESETS)}", field="preset") from None
