"""Parametric geometry of the dosing wheel, written as STL through trimesh.

All lengths are metres.  The wheel turns about the y axis through the origin.  Angles in the
x-z plane are measured from +x towards +z (so the top of the wheel is at 90 deg, the bottom at
270 deg).  Pieces, each its own mesh (LIGGGHTS walls are triangle surfaces acting on both sides):

``wheel``
    A closed prism of width ``wheel_width`` along y whose cross-section is a disc of radius
    ``wheel_radius`` with ``n_pockets`` sector-shaped pockets (dose units) cut into its rim:
    pocket k spans the angles ``pocket_start_deg + k 360/n +- pocket_angle_deg/2`` between the
    radii ``wheel_radius - pocket_depth`` and ``wheel_radius``, across the whole width.  A pocket
    holds V = (alpha/2) (R^2 - (R - D)^2) W (alpha in radians), closed on its two sides by the
    housing's side plates.
``housing``
    A cylinder shell of radius ``wheel_radius + radial_clearance`` spanning the wheel plus
    ``side_clearance`` on each side, open over ``opening_angle_deg`` around the top (under the
    hopper) and around the bottom (the outlet), and two flat side plates (the disc cut by the
    two opening chords), plus the outlet chute: a vertical rectangular duct of
    ``chute_length`` below the bottom opening.
``hopper``
    A truncated pyramid (open top and bottom) from the top opening's chord up by
    ``hopper_height`` to a ``hopper_top_x`` x ``hopper_top_y`` mouth, continued by vertical walls
    ``chimney_height`` high (the rainfall insertion space).
``floor``
    A horizontal rectangle ``floor_drop`` below the chute exit, ``floor_x`` x ``floor_y``; it is
    vibrated by the deck (``fix move/mesh ... wiggle``).
``outlet``
    A horizontal rectangle at the chute exit, the counting plane of ``fix massflow/mesh`` (not a
    wall).
``sink``
    A tray ``sink_drop`` below the floor, a quarter of the floor's width wider on every side, its
    rims ``floor_drop`` above the floor: a wall that catches what falls or hops off the floor
    (nothing is deleted during a run).

Defaults: a 35 mm wheel, 12 mm wide, four 30 deg pockets 6 mm deep (0.55 mL each), 0.5 mm
clearances (smaller than a particle radius, so no particle wedges into them at the default
presets), openings of 30 deg, so at the default pocket angles (55 + k 90 deg) every pocket is
closed by the housing at the start of discharge.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh

from ...errors import CalibError
from ..geometry import write_stl

MESHES = ("wheel", "housing", "hopper", "floor", "outlet", "sink")


@dataclass(frozen=True)
class DosingGeometry:
    """Dimensions of the dosing wheel rig (m, deg); see the module docstring."""

    wheel_radius: float = 0.0175
    wheel_width: float = 0.012
    n_pockets: int = 4
    pocket_angle_deg: float = 30.0
    pocket_depth: float = 0.006
    pocket_start_deg: float = 55.0
    radial_clearance: float = 0.5e-3
    side_clearance: float = 0.5e-3
    opening_angle_deg: float = 30.0
    hopper_height: float = 0.015
    hopper_top_x: float = 0.030
    hopper_top_y: float = 0.020
    chimney_height: float = 0.015
    chute_length: float = 0.005
    floor_drop: float = 0.008
    floor_x: float = 0.080
    floor_y: float = 0.060
    sink_drop: float = 0.004
    arc_segments: int = 8  # facets per 30 deg of arc

    def validate(self) -> None:
        def bad(name: str, why: str) -> CalibError:
            return CalibError(f"{name} = {getattr(self, name)!r}: {why}", field=f"dosing.{name}")

        for name in (
            "wheel_radius",
            "wheel_width",
            "pocket_depth",
            "radial_clearance",
            "side_clearance",
            "hopper_height",
            "chimney_height",
            "chute_length",
            "floor_drop",
            "sink_drop",
        ):
            if not getattr(self, name) > 0:
                raise bad(name, "must be positive")
        if self.pocket_depth >= self.wheel_radius:
            raise bad("pocket_depth", "must be less than the wheel radius")
        if self.n_pockets < 1:
            raise bad("n_pockets", "must be at least 1")
        if not 0 < self.pocket_angle_deg * self.n_pockets < 360:
            raise bad("pocket_angle_deg", "the pockets must leave land between them")
        if not 0 < self.opening_angle_deg < 90:
            raise bad("opening_angle_deg", "must be in (0, 90)")
        if self.hopper_top_x < self.opening_chord or self.hopper_top_y < self.housing_width:
            raise bad("hopper_top_x", "the hopper mouth must be at least as large as its outlet")
        if self.floor_x < 2 * self.opening_chord or self.floor_y < self.housing_width:
            raise bad("floor_x", "the floor must be wider than the outlet")

    # --- derived sizes -------------------------------------------------------------------
    @property
    def housing_radius(self) -> float:
        return self.wheel_radius + self.radial_clearance

    @property
    def housing_width(self) -> float:
        """Distance between the side plates (m)."""
        return self.wheel_width + 2 * self.side_clearance

    @property
    def half_opening(self) -> float:
        return math.radians(0.5 * self.opening_angle_deg)

    @property
    def opening_chord(self) -> float:
        """Width (x) of the top and bottom openings and of the hopper outlet and chute (m)."""
        return 2 * self.housing_radius * math.sin(self.half_opening)

    @property
    def opening_z(self) -> float:
        """Height of the top opening's chord (the bottom one is at minus this)."""
        return self.housing_radius * math.cos(self.half_opening)

    @property
    def hopper_top_z(self) -> float:
        return self.opening_z + self.hopper_height

    @property
    def top_z(self) -> float:
        return self.hopper_top_z + self.chimney_height

    @property
    def outlet_z(self) -> float:
        return -self.housing_radius - self.chute_length

    @property
    def floor_z(self) -> float:
        return self.outlet_z - self.floor_drop

    @property
    def sink_z(self) -> float:
        return self.floor_z - self.sink_drop

    @property
    def pocket_volume(self) -> float:
        """Volume of one pocket (m3): (alpha/2) (R^2 - (R-D)^2) W."""
        r, d = self.wheel_radius, self.pocket_depth
        return 0.5 * math.radians(self.pocket_angle_deg) * (r**2 - (r - d) ** 2) * self.wheel_width

    def pocket_centres_deg(self) -> np.ndarray:
        """Angle of each pocket's centre line at the start of discharge (deg, x-z plane)."""
        return (self.pocket_start_deg + np.arange(self.n_pockets) * 360.0 / self.n_pockets) % 360.0

    def land_clearance_deg(self) -> float:
        """Smallest angle between a pocket edge and an opening edge at the start (deg);
        positive when every pocket is closed by the housing."""
        half_p, half_o = 0.5 * self.pocket_angle_deg, 0.5 * self.opening_angle_deg
        worst = math.inf
        for c in self.pocket_centres_deg():
            for o in (90.0, 270.0):
                gap = abs((c - o + 180.0) % 360.0 - 180.0)
                worst = min(worst, gap - half_p - half_o)
        return worst

    def as_dict(self) -> dict:
        return asdict(self)

    def scaled(self, factor: float) -> DosingGeometry:
        """Every length times ``factor`` (angles and counts unchanged)."""
        d = self.as_dict()
        for k, v in d.items():
            if isinstance(v, float) and not k.endswith("_deg"):
                d[k] = v * factor
        return DosingGeometry(**d)


# --- mesh construction --------------------------------------------------------------------
def _arc(radius: float, a0: float, a1: float, per_rad: float) -> np.ndarray:
    n = max(1, int(math.ceil(abs(a1 - a0) * per_rad)))
    t = np.linspace(a0, a1, n + 1)
    return np.column_stack([radius * np.cos(t), radius * np.sin(t)])


def wheel_section(g: DosingGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Closed polygon (x, z) of the wheel's cross-section (counter-clockwise) and a flag per
    edge telling whether it is an arc edge (True) or a radial pocket wall (False)."""
    per_rad = g.arc_segments / math.radians(30.0)
    half = math.radians(0.5 * g.pocket_angle_deg)
    step = 2 * math.pi / g.n_pockets
    r_in = g.wheel_radius - g.pocket_depth
    pts: list[np.ndarray] = []
    arc_edge: list[bool] = []
    first = math.radians(g.pocket_start_deg)
    for k in range(g.n_pockets):
        c = first + k * step
        floor = _arc(r_in, c - half, c + half, per_rad)  # pocket floor
        rim = _arc(g.wheel_radius, c + half, c - half + step, per_rad)  # land to the next pocket
        pts.append(floor)
        arc_edge += [True] * (len(floor) - 1) + [False]  # last floor point -> first rim point
        pts.append(rim)
        arc_edge += [True] * (len(rim) - 1) + [False]  # last rim point -> next pocket floor
    return np.vstack(pts), np.array(arc_edge)


def _prism(section: np.ndarray, fan_edges: np.ndarray, y0: float, y1: float) -> trimesh.Trimesh:
    """Extrude a star-shaped (about the origin) polygon in x-z along y; caps as fans from the
    origin over the edges flagged in ``fan_edges`` (radial edges give no cap triangle)."""
    n = len(section)
    lo = np.column_stack([section[:, 0], np.full(n, y0), section[:, 1]])
    hi = np.column_stack([section[:, 0], np.full(n, y1), section[:, 1]])
    centre = np.array([[0.0, y0, 0.0], [0.0, y1, 0.0]])
    v = np.vstack([lo, hi, centre])
    i = np.arange(n)
    j = (i + 1) % n
    sides = np.vstack([np.column_stack([i, j, n + j]), np.column_stack([i, n + j, n + i])])
    e = np.flatnonzero(fan_edges)
    cap_lo = np.column_stack([np.full(len(e), 2 * n), j[e], i[e]])
    cap_hi = np.column_stack([np.full(len(e), 2 * n + 1), n + i[e], n + j[e]])
    mesh = trimesh.Trimesh(vertices=v, faces=np.vstack([sides, cap_lo, cap_hi]), process=True)
    if mesh.volume < 0:  # outward normals (the caps have T-junctions on the radial edges)
        mesh.invert()
    return mesh


def wheel_mesh(g: DosingGeometry) -> trimesh.Trimesh:
    section, arc_edge = wheel_section(g)
    return _prism(section, arc_edge, -0.5 * g.wheel_width, 0.5 * g.wheel_width)


def _quad(a, b, c, d) -> trimesh.Trimesh:
    return trimesh.Trimesh(
        vertices=np.array([a, b, c, d], dtype=float), faces=[[0, 1, 2], [0, 2, 3]], process=False
    )


def _rect_z(z: float, hx: float, hy: float) -> trimesh.Trimesh:
    return _quad((-hx, -hy, z), (hx, -hy, z), (hx, hy, z), (-hx, hy, z))


def _shell(
    radius: float, a0: float, a1: float, y0: float, y1: float, per_rad: float
) -> trimesh.Trimesh:
    arc = _arc(radius, a0, a1, per_rad)
    n = len(arc)
    v = np.vstack(
        [
            np.column_stack([arc[:, 0], np.full(n, y0), arc[:, 1]]),
            np.column_stack([arc[:, 0], np.full(n, y1), arc[:, 1]]),
        ]
    )
    i = np.arange(n - 1)
    faces = np.vstack(
        [np.column_stack([i, i + 1, n + i + 1]), np.column_stack([i, n + i + 1, n + i])]
    )
    return trimesh.Trimesh(vertices=v, faces=faces, process=False)


def housing_mesh(g: DosingGeometry) -> trimesh.Trimesh:
    per_rad = g.arc_segments / math.radians(30.0)
    rh, hw, b = g.housing_radius, 0.5 * g.housing_width, g.half_opening
    top, bottom = 0.5 * math.pi, 1.5 * math.pi
    pieces = [
        _shell(rh, top + b, bottom - b, -hw, hw, per_rad),  # left half (x < 0)
        _shell(rh, bottom + b, 2 * math.pi + top - b, -hw, hw, per_rad),  # right half (x > 0)
    ]
    # side plates: the disc cut by the two chords, a fan from the axis (star-shaped)
    left = _arc(rh, top + b, bottom - b, per_rad)
    right = _arc(rh, bottom + b, 2 * math.pi + top - b, per_rad)
    outline = np.vstack([left, right])
    n = len(outline)
    for y in (-hw, hw):
        v = np.vstack(
            [np.column_stack([outline[:, 0], np.full(n, y), outline[:, 1]]), [[0.0, y, 0.0]]]
        )
        i = np.arange(n)
        faces = np.column_stack([np.full(n, n), i, (i + 1) % n])
        pieces.append(trimesh.Trimesh(vertices=v, faces=faces, process=False))
    # outlet chute below the bottom opening
    hx, z0, z1 = 0.5 * g.opening_chord, -g.opening_z, g.outlet_z
    pieces += [
        _quad((-hx, -hw, z0), (-hx, hw, z0), (-hx, hw, z1), (-hx, -hw, z1)),
        _quad((hx, -hw, z0), (hx, hw, z0), (hx, hw, z1), (hx, -hw, z1)),
        _quad((-hx, -hw, z0), (hx, -hw, z0), (hx, -hw, z1), (-hx, -hw, z1)),
        _quad((-hx, hw, z0), (hx, hw, z0), (hx, hw, z1), (-hx, hw, z1)),
    ]
    return trimesh.util.concatenate(pieces)


def hopper_mesh(g: DosingGeometry) -> trimesh.Trimesh:
    bx, by, z0 = 0.5 * g.opening_chord, 0.5 * g.housing_width, g.opening_z
    tx, ty, z1, z2 = 0.5 * g.hopper_top_x, 0.5 * g.hopper_top_y, g.hopper_top_z, g.top_z
    low = [(-bx, -by, z0), (bx, -by, z0), (bx, by, z0), (-bx, by, z0)]
    mid = [(-tx, -ty, z1), (tx, -ty, z1), (tx, ty, z1), (-tx, ty, z1)]
    up = [(-tx, -ty, z2), (tx, -ty, z2), (tx, ty, z2), (-tx, ty, z2)]
    pieces = []
    for ring_a, ring_b in ((low, mid), (mid, up)):
        for k in range(4):
            k1 = (k + 1) % 4
            pieces.append(_quad(ring_a[k], ring_a[k1], ring_b[k1], ring_b[k]))
    return trimesh.util.concatenate(pieces)


def floor_mesh(g: DosingGeometry) -> trimesh.Trimesh:
    return _rect_z(g.floor_z, 0.5 * g.floor_x, 0.5 * g.floor_y)


def outlet_mesh(g: DosingGeometry) -> trimesh.Trimesh:
    return _rect_z(g.outlet_z, 0.75 * g.opening_chord, 0.75 * g.housing_width)


def sink_mesh(g: DosingGeometry) -> trimesh.Trimesh:
    """A tray: the rectangle ``sink_drop`` below the floor, a quarter of the floor's width wider on
    every side, with rims up to the chute's exit (``floor_drop`` above the floor), so that what
    falls, slides or hops off the vibrating floor stays in it instead of leaving the domain."""
    hx, hy = sink_half_extent(g)
    z0, z1 = g.sink_z, g.floor_z + g.floor_drop
    corners = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    parts = [_rect_z(z0, hx, hy)]
    for (xa, ya), (xb, yb) in zip(corners, corners[1:] + corners[:1], strict=True):
        parts.append(_quad((xa, ya, z0), (xb, yb, z0), (xb, yb, z1), (xa, ya, z1)))
    return trimesh.util.concatenate(parts)


def sink_half_extent(g: DosingGeometry) -> tuple[float, float]:
    margin = 0.25 * min(g.floor_x, g.floor_y)
    return 0.5 * g.floor_x + margin, 0.5 * g.floor_y + margin


def meshes(g: DosingGeometry) -> dict[str, trimesh.Trimesh]:
    g.validate()
    return {
        "wheel": wheel_mesh(g),
        "housing": housing_mesh(g),
        "hopper": hopper_mesh(g),
        "floor": floor_mesh(g),
        "outlet": outlet_mesh(g),
        "sink": sink_mesh(g),
    }


def write_meshes(g: DosingGeometry, directory: Path) -> dict[str, Path]:
    """Every mesh as ASCII STL ``directory/<name>.stl``."""
    return {
        name: write_stl(mesh, Path(directory) / f"{name}.stl") for name, mesh in meshes(g).items()
    }


def pocket_index(
    x: np.ndarray,
    z: np.ndarray,
    angle_rad: float | np.ndarray,
    g: DosingGeometry,
    *,
    direction: int = 1,
) -> np.ndarray:
    """Which pocket (0 .. n-1) each point (x, z) lies in, -1 outside every pocket.

    The wheel has turned by ``angle_rad`` (>= 0) since the start of discharge, in the sense of
    increasing x-z angle when ``direction`` is +1.  A point is in pocket k when its radius is
    between R - D and the housing radius and its angle, taken back to the start, is within
    half a pocket angle of pocket k's centre.
    """
    r = np.hypot(x, z)
    theta = np.degrees(np.arctan2(z, x) - direction * np.asarray(angle_rad))
    centres = g.pocket_centres_deg()
    rel = (theta[:, None] - centres[None, :] + 180.0) % 360.0 - 180.0
    inside = np.abs(rel) <= 0.5 * g.pocket_angle_deg
    radial = (r >= g.wheel_radius - g.pocket_depth) & (r <= g.housing_radius)
    hit = inside & radial[:, None]
    out = np.where(hit.any(axis=1), hit.argmax(axis=1), -1)
    return out


def bin_order(g: DosingGeometry) -> np.ndarray:
    """Bin number (1 = lowest .. n = highest at the start of discharge) of each pocket."""
    heights = np.sin(np.radians(g.pocket_centres_deg()))
    order = np.argsort(heights, kind="stable")
    bins = np.empty(g.n_pockets, dtype=int)
    bins[order] = np.arange(1, g.n_pockets + 1)
    return bins


def sketch(path: Path, g: DosingGeometry | None = None) -> Path:
    """A PNG of the rig drawn from the generated meshes: front view (x-z) and top view (x-y)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    g = g or DosingGeometry()
    ms = meshes(g)
    colours = {
        "wheel": "tab:blue",
        "housing": "0.3",
        "hopper": "tab:brown",
        "floor": "tab:green",
        "outlet": "tab:red",
        "sink": "0.7",
    }
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 6))
    for name, mesh in ms.items():
        edges = mesh.vertices[mesh.edges_unique] * 1e3
        # leave out the fan edges to the axis (cap triangulation, not geometry)
        edges = edges[np.all(np.hypot(edges[:, :, 0], edges[:, :, 2]) > 1e-6, axis=1)]
        for ax, (a, b) in ((ax1, (0, 2)), (ax2, (0, 1))):
            segs = edges[:, :, [a, b]]
            ax.add_collection(
                LineCollection(segs, colors=colours[name], linewidths=0.6, label=name)
            )
    bins = bin_order(g)
    for k, c in enumerate(np.radians(g.pocket_centres_deg())):
        rr = (g.wheel_radius - 0.5 * g.pocket_depth) * 1e3
        ax1.annotate(
            f"Bin {bins[k]}",
            (rr * math.cos(c), rr * math.sin(c)),
            ha="center",
            va="center",
            fontsize=8,
        )
    ax1.set_title("front view (x-z), wheel axis y")
    ax2.set_title("top view (x-y)")
    for ax in (ax1, ax2):
        ax.autoscale()
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
    ax1.set_ylabel("z (mm)")
    ax2.set_ylabel("y (mm)")
    handles, labels = ax1.get_legend_handles_labels()
    ax1.legend(handles, labels, fontsize=7, loc="upper right")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
