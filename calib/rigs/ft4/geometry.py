"""Parametric geometry of the FT4 test, written as STL through trimesh.

All lengths are metres.  The vessel is an open-topped cylinder (tube plus floor) standing on
z = 0 with its axis on z.  The impeller is the FT4 twisted two-bladed blade: a thin plate across
the full blade diameter whose cross-section turns about the blade's long axis, the twist growing
linearly from zero on the axis to ``twist_deg`` at each tip, with the two halves related by a
half-turn about z (so the blade looks the same after 180 degrees).  Its mid-height sits on z = 0
at the axis, so the deck can place it with a single ``move`` offset.

FT4 sizes: the 25 mm bore vessel takes the 23.5 mm blade, the 50 mm bore vessel the 48 mm blade;
the split (conditioned) volume is 10 mL and 85 mL respectively.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from ...errors import CalibError
from ..geometry import cup_mesh

#: vessel bore (m) -> (blade diameter (m), split volume (m3))
FT4_SIZES = {
    0.025: (0.0235, 10e-6),
    0.050: (0.048, 85e-6),
}


@dataclass(frozen=True)
class VesselSpec:
    """The FT4 vessel: ``bore`` (m), the split height (m; default: the FT4 split volume over the
    bore area) and the tube height (m; default 1.6 x split, room for the overfilled bed)."""

    bore: float = 0.025
    split_height: float | None = None
    tube_height: float | None = None
    segments: int = 64

    @property
    def radius(self) -> float:
        return 0.5 * self.bore

    @property
    def split(self) -> float:
        if self.split_height is not None:
            return self.split_height
        if self.bore not in FT4_SIZES:
            raise CalibError(
                f"no FT4 split volume for a {self.bore * 1e3:g} mm vessel; give split_height"
            )
        return FT4_SIZES[self.bore][1] / (math.pi * self.radius**2)

    @property
    def height(self) -> float:
        return self.tube_height if self.tube_height is not None else 1.6 * self.split

    @property
    def split_volume(self) -> float:
        return math.pi * self.radius**2 * self.split


@dataclass(frozen=True)
class BladeSpec:
    diameter: float = 0.0235
    height_ratio: float = 0.2  # axial extent of the untwisted plate / diameter
    thickness_ratio: float = 0.04  # plate thickness / diameter
    twist_deg: float = 20.0  # turn of the section at each tip about the blade axis
    sections: int = 24  # sections along the blade (per full diameter)

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def height(self) -> float:
        return self.height_ratio * self.diameter

    @property
    def thickness(self) -> float:
        return self.thickness_ratio * self.diameter


def blade_for_vessel(bore: float, **overrides) -> BladeSpec:
    """The FT4 blade that goes with a vessel bore (23.5 mm for 25 mm, 48 mm for 50 mm)."""
    if bore not in FT4_SIZES:
        raise CalibError(
            f"no FT4 blade for a {bore * 1e3:g} mm vessel; use 25 or 50 mm", field="vessel_bore_mm"
        )
    return BladeSpec(diameter=FT4_SIZES[bore][0], **overrides)


def vessel_mesh(spec: VesselSpec) -> trimesh.Trimesh:
    """Open-topped cylinder: the tube wall and the floor, normals pointing inwards."""
    return cup_mesh(spec.radius, spec.height, spec.segments)


def blade_mesh(spec: BladeSpec) -> trimesh.Trimesh:
    """The twisted two-bladed impeller as a closed thin plate, centred on the origin.

    ``sections`` + 1 rectangular sections of thickness x height along x in [-r, r], each turned
    about the x axis by beta(x) = twist * x / r, joined into a closed prism strip.
    """
    r, h, t = spec.radius, spec.height, spec.thickness
    xs = np.linspace(-r, r, spec.sections + 1)
    corners = np.array([[-t / 2, -h / 2], [t / 2, -h / 2], [t / 2, h / 2], [-t / 2, h / 2]])
    beta = np.deg2rad(spec.twist_deg) * xs / r
    cos, sin = np.cos(beta)[:, None], np.sin(beta)[:, None]
    y = corners[None, :, 0] * cos - corners[None, :, 1] * sin
    z = corners[None, :, 0] * sin + corners[None, :, 1] * cos
    vertices = np.stack([np.repeat(xs[:, None], 4, axis=1), y, z], axis=-1).reshape(-1, 3)
    faces = []
    for s in range(spec.sections):
        a, b = 4 * s, 4 * (s + 1)
        for k in range(4):
            k1 = (k + 1) % 4
            faces += [[a + k, b + k, b + k1], [a + k, b + k1, a + k1]]
    last = 4 * spec.sections
    faces += [[0, 1, 2], [0, 2, 3], [last, last + 3, last + 2], [last, last + 2, last + 1]]
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.array(faces), process=True)
    if mesh.volume < 0:  # outward normals
        mesh.invert()
    return mesh


def twist_at_tip_deg(mesh: trimesh.Trimesh, radius: float) -> float:
    """Measured turn of the blade section at the tip (deg), from the vertices near x = +r."""
    v = mesh.vertices
    tip = v[v[:, 0] > radius * (1 - 1e-9)][:, 1:]
    tip = tip - tip.mean(axis=0)
    tip = tip[np.argsort(np.linalg.norm(tip, axis=1))[-4:]]  # the four corners of the section
    # principal direction of the tip section in the (y, z) plane: the rotated z axis
    _, _, vt = np.linalg.svd(tip, full_matrices=False)
    dy, dz = vt[0]
    if dz < 0:
        dy, dz = -dy, -dz
    return float(np.degrees(np.arctan2(-dy, dz)))
