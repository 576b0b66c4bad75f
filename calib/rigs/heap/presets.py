"""The heap rig's presets: the particle size every calibration rig shares at a preset
(``calib.rigs.presets``) and the cylinder's bore, which sets how many particles make the heap."""

from __future__ import annotations

from dataclasses import dataclass

from ...errors import CalibError
from ..presets import SPHERE_RADIUS


@dataclass(frozen=True)
class Preset:
    name: str
    sphere_radius: float  # m
    bore: float  # m, the lifted cylinder's inner diameter
    output_interval: float  # s between written samples (fastest particle)
    settle_check_interval: float  # s between kinetic-energy checks
    max_settle_time: float  # s; a fill still moving then fails the run
    max_collapse_time: float  # s after the lift; a heap still moving then fails the run
    description: str


PRESETS: dict[str, Preset] = {
    "tiny": Preset(
        "tiny",
        SPHERE_RADIUS["tiny"],
        0.016,
        0.01,
        0.02,
        1.0,
        1.5,
        "tests and twins: a 16 mm cylinder, ~310 bi-spheres, a hertz run in 30-40 s",
    ),
    "quick": Preset(
        "quick",
        SPHERE_RADIUS["quick"],
        0.024,
        0.01,
        0.02,
        1.5,
        2.0,
        "demo: a 24 mm cylinder, ~1040 bi-spheres, minutes on one core",
    ),
    "paper": Preset(
        "paper",
        SPHERE_RADIUS["paper"],
        0.032,
        0.005,
        0.02,
        2.0,
        3.0,
        "the paper's particle size: a 32 mm cylinder, ~38600 bi-spheres, hours on one core",
    ),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise CalibError(
            f"unknown preset {name!r}; use one of {', '.join(PRESETS)}", field="preset"
        ) from None
