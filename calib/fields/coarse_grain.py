"""Coarse-grained continuum fields from particle data (paper Eqs. 2-6), SI units throughout.

Kernel.  Eq. 3 as printed is not self-consistent (its prefactor and exponent disagree), so we use a
Gaussian of standard deviation ``w`` (``w = K R``, ``K = 3`` by default, ``R`` the mean particle
radius), cut at ``cutoff * w`` (3 w by default), and *separable*: the weight of grid cell
``(a, b, c)`` for a particle at ``r_i`` is ``X_i(a) Y_i(b) Z_i(c)``, each factor a 1-D Gaussian of
the distance from the cell centre, truncated at the cut-off and outside the grid, and normalised so
that it sums to one over the cells of its axis.  Hence each particle's discrete weights sum to
exactly one and ``sum(rho) * cell_volume`` equals the mass of the particles inside the box to
rounding error: nothing is lost at the cut-off or at the grid boundary (the kernel of a particle
near the boundary is renormalised over the cells inside the grid).  The truncated 1-D Gaussians make
the product kernel cut on a cube of half-width ``cutoff * w`` rather than on a sphere.  Particles
whose centre lies outside the box are ignored; ``count_outside`` counts them (the command
reports it).
A kernel narrower than the cells still conserves: the particle then falls on its own cell.

Fields of one frame (tension-positive stress ``sigma``; ``pressure`` is compression-positive)::

    density            rho   = sum_i m_i phi_i                          (Eq. 4)  kg/m3
    momentum_density   p     = sum_i m_i v_i phi_i                      (Eq. 5)  kg/(m2 s)
    velocity           V     = p / rho, NaN where rho == 0              (Eq. 6)  m/s
    volume_fraction    nu    = sum_i V_i phi_i                                   -
    kinetic_stress     sigma_k = -sum_i m_i v'_i v'_i phi_i, v'_i = v_i - V(r)  Pa
                       (computed exactly as -(sum_i m_i v_i v_i phi_i - rho V V))
    contact_stress     sigma_c = -sum_c f_c (x) b_c psi_c               (Eq. 2)  Pa
    stress             sigma = sigma_c + sigma_k                                 Pa
    pressure           P = -tr(sigma) / 3 (positive in compression)              Pa

Contacts.  ``f_c`` is the force on body A from body B and ``b_c = r_A - r_B`` the branch vector, so
a repulsive contact gives a negative (compressive) ``sigma_c``.  In ``'line'`` mode ``psi_c`` is the
kernel integrated along the branch, by Gauss-Legendre points on the path
``r_A -> contact point -> r_B`` (one straight segment for spheres; for clumps the two segments from
the centre of mass of A to the contact point and on to the centre of mass of B, each carrying its
own part of the branch vector), which is what makes ``div sigma_c`` equal the contact force density.
In ``'point'`` mode the whole ``-f (x) b`` is put at the contact point (faster, less smooth).
Either way the sum over the grid of ``sigma_c * cell_volume`` is exactly ``-sum_c f_c (x) b_c``.

Clumps (multisphere).  ``merge_clumps`` groups the spheres by body id: the body's mass is the
sum of its spheres', placed at their mass-weighted centre, with their mass-weighted mean velocity
(the exact centre-of-mass velocity of a rigid body) and the sum of their volumes.

Speed.  The separable kernel turns deposition into dense matrix products: particles are grouped by
the (x, y) cell of their centre and each group adds ``(q X Y)^T @ Z`` to a block of the grid, so the
work is BLAS work, linear in the number of particles.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import CalibError

FIELD_UNITS = {
    "density": "kg/m3",
    "momentum_density": "kg/(m2 s)",
    "velocity": "m/s",
    "volume_fraction": "-",
    "kinetic_stress": "Pa",
    "contact_stress": "Pa",
    "stress": "Pa",
    "pressure": "Pa",
}


@dataclass(frozen=True)
class Grid:
    """A rectilinear grid of ``shape`` cells covering ``[lower, upper]`` (metres); fields live at
    cell centres."""

    lower: np.ndarray
    upper: np.ndarray
    shape: tuple[int, int, int]

    @classmethod
    def from_box(
        cls,
        box: np.ndarray | Sequence[Sequence[float]],
        *,
        spacing: float | None = None,
        cells: Sequence[int] | None = None,
    ) -> Grid:
        """Cells over ``box`` ((3, 2): lo, hi per axis), given ``cells`` per axis or a target
        ``spacing``.

        With ``spacing`` the number of cells per axis is ``round(length / spacing)`` (at least 1),
        so the grid covers the box exactly and the actual spacing differs slightly from the request.
        """
        box = np.asarray(box, dtype=np.float64)
        if box.shape != (3, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 1] <= box[:, 0]):
            raise CalibError(
                f"box must be 3 (lo, hi) pairs with hi > lo, got {box.tolist()}", field="box"
            )
        length = box[:, 1] - box[:, 0]
        if (spacing is None) == (cells is None):
            raise CalibError("give exactly one of spacing or cells", field="spacing")
        if spacing is not None:
            if not np.isfinite(spacing) or spacing <= 0:
                raise CalibError(f"spacing must be positive, got {spacing}", field="spacing")
            shape = tuple(int(max(1, round(n))) for n in length / spacing)
        else:
            shape = tuple(int(n) for n in cells)  # type: ignore[union-attr]
            if len(shape) != 3 or min(shape) < 1:
                raise CalibError(
                    f"cells must be 3 positive integers, got {list(cells)}", field="cells"
                )
        if np.prod(shape, dtype=np.float64) > 5e8:
            raise CalibError(f"grid of {shape} cells is too large", field="cells")
        return cls(box[:, 0].copy(), box[:, 1].copy(), shape)  # type: ignore[arg-type]

    @property
    def spacing(self) -> np.ndarray:
        return (self.upper - self.lower) / np.asarray(self.shape)

    @property
    def cell_volume(self) -> float:
        return float(np.prod(self.spacing))

    def centres(self, axis: int) -> np.ndarray:
        h = self.spacing[axis]
        return self.lower[axis] + (np.arange(self.shape[axis]) + 0.5) * h

    def inside(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return np.all((points >= self.lower) & (points <= self.upper), axis=1)


@dataclass(frozen=True)
class Contacts:
    """Contacts between bodies A and B: centres, contact point and the force on A from B (N).

    ``via_point`` (clumps): the line-mode branch runs centre A -> contact point -> centre B;
    otherwise it is the straight segment between the centres.
    """

    centre_a: np.ndarray
    centre_b: np.ndarray
    force: np.ndarray
    point: np.ndarray | None = None
    via_point: bool = False

    @property
    def branch(self) -> np.ndarray:
        return self.centre_a - self.centre_b

    def __len__(self) -> int:
        return len(self.force)


def kernel_width(radii: np.ndarray, width_factor: float = 3.0) -> float:
    """``w = K * mean(R)``: the standard deviation of the Gaussian kernel (m)."""
    radii = np.asarray(radii, dtype=np.float64)
    if radii.size == 0 or not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise CalibError("radii must be positive and finite", field="radius")
    if not np.isfinite(width_factor) or width_factor <= 0:
        raise CalibError(f"width factor must be positive, got {width_factor}", field="width_factor")
    return float(width_factor * radii.mean())


def count_outside(grid: Grid, positions: np.ndarray) -> int:
    """How many points lie outside the grid box (those are ignored by the coarse graining)."""
    return int(np.count_nonzero(~grid.inside(positions)))


def _axis_weights(
    x: np.ndarray, lower: float, h: float, n: int, width: float, cutoff: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """Start cell (padded index) and normalised 1-D weights of each point on one axis."""
    half = int(np.ceil(cutoff * width / h + 0.5))
    u = (x - lower) * (1.0 / h)
    i0 = np.clip(np.floor(u).astype(np.int64), 0, n - 1)
    d = (np.arange(-half, half + 1) + 0.5)[None, :] - (u - i0)[:, None]
    d *= h / width
    d *= d
    inside = d <= cutoff * cutoff
    d *= -0.5
    g = np.exp(d, out=d)
    g *= inside
    if np.any(i0 < half) or np.any(i0 >= n - half):
        index = i0[:, None] + np.arange(-half, half + 1)
        g *= (index >= 0) & (index < n)
    total = g.sum(axis=1)
    empty = total == 0.0
    if np.any(empty):
        g[empty, half] = 1.0
        total[empty] = 1.0
    g /= total[:, None]
    return i0, g, half


def _z_blocks(n_points: int, n_columns: int, nz: int, row_size: int, kz: int) -> int:
    """Number of z blocks minimising a cost model of the matrix products and the block additions.

    Each (x, y, z-block) group costs one product of ``P x row_size`` by ``P x zwidth`` and one
    addition of ``row_size x zwidth`` into the grid, ``zwidth = nz / blocks + kz - 1``; few
    points per column favour many thin blocks, dense columns favour few (less call overhead).
    """
    best, best_cost = 1, np.inf
    for blocks in range(1, nz + 1):
        if blocks > 1 and -(-nz // blocks) == -(-nz // (blocks - 1)):
            continue
        zwidth = -(-nz // blocks) + kz - 1
        groups = min(n_points, n_columns * blocks)
        cost = n_points * row_size * zwidth * 0.12e-9 + groups * (row_size * zwidth * 1e-9 + 3e-5)
        if cost < best_cost:
            best, best_cost = blocks, cost
    return best


def deposit(
    grid: Grid, points: np.ndarray, values: np.ndarray, width: float, cutoff: float = 3.0
) -> np.ndarray:
    """``sum_i values[i, f] * W_i(cell) / cell_volume`` as an ``(F, nx, ny, nz)`` array.

    ``W_i`` are the separable normalised kernel weights (they sum to one over the grid for every
    point inside the box); points outside the box are ignored.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    n_fields = values.shape[1]
    nx, ny, nz = grid.shape
    if not np.isfinite(width) or width <= 0:
        raise CalibError(f"kernel width must be positive, got {width}", field="width")
    if not np.isfinite(cutoff) or cutoff <= 0:
        raise CalibError(f"cutoff must be positive, got {cutoff}", field="cutoff")
    keep = grid.inside(points) & np.all(np.isfinite(values), axis=1)
    points, values = points[keep], values[keep]
    h = grid.spacing
    ix, wx, hx = _axis_weights(points[:, 0], grid.lower[0], h[0], nx, width, cutoff)
    iy, wy, hy = _axis_weights(points[:, 1], grid.lower[1], h[1], ny, width, cutoff)
    iz, wz, hz = _axis_weights(points[:, 2], grid.lower[2], h[2], nz, width, cutoff)
    kx, ky, kz = wx.shape[1], wy.shape[1], wz.shape[1]
    n_zblocks = _z_blocks(len(points), nx * ny, nz, kx * ky * n_fields, kz)
    bz = -(-nz // n_zblocks)
    zwidth = bz + kz - 1
    out = np.zeros((nx + 2 * hx, ny + 2 * hy, n_fields, n_zblocks * bz + kz - 1))
    if len(points):
        izb = iz // bz
        key = (ix * ny + iy) * n_zblocks + izb
        order = np.argsort(key, kind="stable")
        ix, iy, iz, izb, key = ix[order], iy[order], iz[order], izb[order], key[order]
        wx, wy, wz, values = wx[order], wy[order], wz[order], values[order]
        cuts = np.flatnonzero(np.diff(key)) + 1
        starts = np.concatenate(([0], cuts))
        stops = np.concatenate((cuts, [len(key)]))
        slab_of = ix[starts]
        slab_cuts = np.flatnonzero(np.diff(slab_of)) + 1
        slab_first = np.concatenate(([0], slab_cuts))
        slab_last = np.concatenate((slab_cuts, [len(starts)]))
        z_cols = (iz - izb * bz)[:, None] + np.arange(kz)
        for g0, g1 in zip(slab_first, slab_last, strict=True):
            r0, r1 = starts[g0], stops[g1 - 1]
            zdense = np.zeros((r1 - r0, zwidth))
            np.put_along_axis(zdense, z_cols[r0:r1], wz[r0:r1], axis=1)
            right = (values[r0:r1, :, None] * zdense[:, None, :]).reshape(
                r1 - r0, n_fields * zwidth
            )
            xy = (wx[r0:r1, :, None] * wy[r0:r1, None, :]).reshape(r1 - r0, kx * ky)
            a = ix[r0]
            for s0, s1 in zip(starts[g0:g1] - r0, stops[g0:g1] - r0, strict=True):
                b = iy[s0 + r0]
                c = izb[s0 + r0] * bz
                block = xy[s0:s1].T @ right[s0:s1]
                out[a : a + kx, b : b + ky, :, c : c + zwidth] += block.reshape(
                    kx, ky, n_fields, zwidth
                )
    out = np.moveaxis(out, 2, 0)
    return out[:, hx : hx + nx, hy : hy + ny, hz : hz + nz] * (1.0 / grid.cell_volume)


def contact_stress(
    grid: Grid, contacts: Contacts, width: float, cutoff: float = 3.0, mode: str = "line"
) -> np.ndarray:
    """Contact stress ``-sum_c f_c (x) b_c psi_c`` (Eq. 2, tension positive) as
    ``(nx, ny, nz, 3, 3)`` Pa."""
    if mode not in ("line", "point"):
        raise CalibError(
            f"contact mode must be 'line' or 'point', got {mode!r}", field="contact_mode"
        )
    force = np.asarray(contacts.force, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(contacts.centre_a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(contacts.centre_b, dtype=np.float64).reshape(-1, 3)
    if len(force) == 0:
        return np.zeros((*grid.shape, 3, 3))
    point = None if contacts.point is None else np.asarray(contacts.point, dtype=np.float64)
    if mode == "point":
        where = 0.5 * (a + b) if point is None else point
        values = -(force[:, :, None] * (a - b)[:, None, :]).reshape(-1, 9)
        fields = deposit(grid, where, values, width, cutoff)
    else:
        if contacts.via_point and point is not None:
            segments = [(a, point), (point, b)]
        else:
            segments = [(a, b)]
        longest = max(float(np.max(np.linalg.norm(s - e, axis=1))) for s, e in segments)
        n_gauss = int(np.clip(np.ceil(longest / width) + 1, 2, 16))
        nodes, weights = np.polynomial.legendre.leggauss(n_gauss)
        nodes, weights = 0.5 * (nodes + 1.0), 0.5 * weights
        all_points, all_values = [], []
        for start, end in segments:
            tensor = -(force[:, :, None] * (start - end)[:, None, :]).reshape(-1, 9)
            for s, wt in zip(nodes, weights, strict=True):
                all_points.append(start + s * (end - start))
                all_values.append(wt * tensor)
        fields = deposit(
            grid, np.concatenate(all_points), np.concatenate(all_values), width, cutoff
        )
    return np.moveaxis(fields, 0, -1).reshape(*grid.shape, 3, 3)


def _velocity(momentum: np.ndarray, density: np.ndarray) -> np.ndarray:
    velocity = np.full_like(momentum, np.nan)
    massive = density > 0
    velocity[massive] = momentum[massive] / density[massive][:, None]
    return velocity


def _pressure(stress: np.ndarray) -> np.ndarray:
    return -np.trace(stress, axis1=-2, axis2=-1) / 3.0


def coarse_grain_frame(
    grid: Grid,
    positions: np.ndarray,
    masses: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    width: float,
    cutoff: float = 3.0,
    contacts: Contacts | None = None,
    contact_mode: str = "line",
    volumes: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """All fields of one frame (see the module docstring); ``volumes`` default to ``4/3 pi R^3``.

    Scalars are ``(nx, ny, nz)``, vectors ``(nx, ny, nz, 3)``, tensors ``(nx, ny, nz, 3, 3)``.
    Without ``contacts`` there is no ``contact_stress`` and ``stress`` is the kinetic stress alone.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    masses = np.asarray(masses, dtype=np.float64).reshape(-1)
    velocities = np.asarray(velocities, dtype=np.float64).reshape(-1, 3)
    n = len(positions)
    if volumes is None:
        volumes = 4.0 / 3.0 * np.pi * np.asarray(radii, dtype=np.float64).reshape(-1) ** 3
    volumes = np.asarray(volumes, dtype=np.float64).reshape(-1)
    if not (len(masses) == len(velocities) == len(volumes) == n):
        raise CalibError("positions, masses, velocities and radii must have the same length")
    v = velocities
    second = np.stack(
        [v[:, 0] * v[:, 0], v[:, 1] * v[:, 1], v[:, 2] * v[:, 2],
         v[:, 1] * v[:, 2], v[:, 0] * v[:, 2], v[:, 0] * v[:, 1]], axis=1
    )  # fmt: skip
    values = np.column_stack([masses, masses[:, None] * v, volumes, masses[:, None] * second])
    f = deposit(grid, positions, values, width, cutoff)
    density = f[0]
    momentum = np.moveaxis(f[1:4], 0, -1)
    velocity = _velocity(momentum, density)
    vv = np.moveaxis(f[5:11], 0, -1)
    kinetic = _kinetic(vv, momentum, density)
    fields = {
        "density": density,
        "momentum_density": momentum,
        "velocity": velocity,
        "volume_fraction": f[4],
        "kinetic_stress": kinetic,
    }
    stress = kinetic.copy()
    if contacts is not None:
        fields["contact_stress"] = contact_stress(grid, contacts, width, cutoff, contact_mode)
        stress += fields["contact_stress"]
    fields["stress"] = stress
    fields["pressure"] = _pressure(stress)
    return fields


def _kinetic(vv: np.ndarray, momentum: np.ndarray, density: np.ndarray) -> np.ndarray:
    """``-(sum m v v phi - p p / rho)`` from the six components xx yy zz yz xz xy; zero where
    rho == 0."""
    sym = np.empty((*density.shape, 3, 3))
    for k, (i, j) in enumerate([(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]):
        sym[..., i, j] = vv[..., k]
        sym[..., j, i] = vv[..., k]
    massive = density > 0
    pp = np.zeros_like(sym)
    pm = momentum[massive]
    pp[massive] = pm[:, :, None] * pm[:, None, :] / density[massive][:, None, None]
    return -(sym - pp)


class FieldAverager:
    """Running time average of frame fields.

    Densities and stresses are arithmetic means over frames; the mean ``velocity`` is
    ``mean(momentum_density) / mean(density)`` (mass-weighted, NaN where the mean density is zero)
    and the mean ``pressure`` is that of the mean stress.  The kinetic stress is the mean of the
    per-frame kinetic stresses (fluctuations about each frame's coarse-grained velocity).
    """

    def __init__(self) -> None:
        self.sums: dict[str, np.ndarray] = {}
        self.count = 0

    def add(self, fields: Mapping[str, np.ndarray]) -> None:
        for name, value in fields.items():
            if name in ("velocity", "pressure"):
                continue
            if name in self.sums:
                self.sums[name] += value
            else:
                self.sums[name] = np.array(value, dtype=np.float64, copy=True)
        self.count += 1

    def result(self) -> dict[str, np.ndarray]:
        if self.count == 0:
            raise CalibError("no frames to average")
        mean = {name: total / self.count for name, total in self.sums.items()}
        out: dict[str, np.ndarray] = {}
        for name in FIELD_UNITS:
            if name == "velocity" and "momentum_density" in mean:
                out[name] = _velocity(mean["momentum_density"], mean["density"])
            elif name == "pressure" and "stress" in mean:
                out[name] = _pressure(mean["stress"])
            elif name in mean:
                out[name] = mean[name]
        return out


def time_average(frames: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Time average of a list of frame fields (see ``FieldAverager``)."""
    averager = FieldAverager()
    for fields in frames:
        averager.add(fields)
    return averager.result()


@dataclass(frozen=True)
class Clumps:
    """Rigid bodies made of spheres: per-body arrays and, per sphere, the index of its body."""

    body_id: np.ndarray
    positions: np.ndarray
    masses: np.ndarray
    velocities: np.ndarray
    volumes: np.ndarray
    body_of_sphere: np.ndarray


def merge_clumps(
    body_id: np.ndarray,
    positions: np.ndarray,
    masses: np.ndarray,
    velocities: np.ndarray,
    volumes: np.ndarray,
) -> Clumps:
    """Group spheres by body id: summed mass and volume at the mass-weighted centre and velocity."""
    body_id = np.asarray(body_id).reshape(-1)
    masses = np.asarray(masses, dtype=np.float64).reshape(-1)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    velocities = np.asarray(velocities, dtype=np.float64).reshape(-1, 3)
    volumes = np.asarray(volumes, dtype=np.float64).reshape(-1)
    unique, inverse = np.unique(body_id, return_inverse=True)
    nb = len(unique)
    mass = np.bincount(inverse, weights=masses, minlength=nb)
    if np.any(mass <= 0):
        raise CalibError("a clump has no positive mass", field="mass")
    centre = (
        np.column_stack(
            [np.bincount(inverse, weights=masses * positions[:, k], minlength=nb) for k in range(3)]
        )
        / mass[:, None]
    )
    velocity = (
        np.column_stack(
            [
                np.bincount(inverse, weights=masses * velocities[:, k], minlength=nb)
                for k in range(3)
            ]
        )
        / mass[:, None]
    )
    volume = np.bincount(inverse, weights=volumes, minlength=nb)
    return Clumps(unique, centre, mass, velocity, volume, inverse)
