"""Reader throughput and coarse-graining times on paper-sized data (single core).

Run: ``python benchmarks/coarse_grain.py``.  BLAS is pinned to one thread before numpy loads.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from calib.fields.coarse_grain import Contacts, Grid, coarse_grain_frame, contact_stress, deposit  # noqa: E402
from calib.fields.dumps import read_dump  # noqa: E402

RADIUS = 0.8e-3
BOX_SIDE = 0.075  # 1.2e5 spheres of 0.8 mm at a volume fraction of ~0.6


def _bed(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.random((n, 3)) * BOX_SIDE, np.full(n, 5.4e-6), rng.normal(0, 0.1, (n, 3))


def _write_dump(path: Path, n: int, frames: int) -> None:
    with open(path, "w") as fh:
        for k in range(frames):
            pos, mass, vel = _bed(n, k)
            fh.write(
                f"ITEM: TIMESTEP\n{1000 * k}\nITEM: NUMBER OF ATOMS\n{n}\n"
                f"ITEM: BOX BOUNDS ff ff ff\n0 {BOX_SIDE}\n0 {BOX_SIDE}\n0 {BOX_SIDE}\n"
                "ITEM: ATOMS id type x y z vx vy vz radius mass \n"
            )
            data = np.column_stack(
                [np.arange(1, n + 1), np.ones(n), pos, vel, np.full(n, RADIUS), mass]
            )
            np.savetxt(fh, data, fmt="%d %d %g %g %g %g %g %g %g %g ")


def _best(fn, repeat: int = 2) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _reference_density(
    grid: Grid, pos: np.ndarray, mass: np.ndarray, width: float, cutoff: float
) -> np.ndarray:
    """Straightforward per-grid-point Gaussian sum over the particles within the cut-off."""
    xs, ys, zs = (grid.centres(k) for k in range(3))
    out = np.zeros(grid.shape)
    norm = 1.0 / ((2 * np.pi) ** 1.5 * width**3)
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            for k, z in enumerate(zs):
                d2 = (pos[:, 0] - x) ** 2 + (pos[:, 1] - y) ** 2 + (pos[:, 2] - z) ** 2
                near = d2 < (cutoff * width) ** 2
                out[i, j, k] = norm * np.sum(mass[near] * np.exp(-0.5 * d2[near] / width**2))
    return out


def main() -> None:
    n_paper, n_frames = 120_000, 5
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "paper.dump"
        _write_dump(path, n_paper, n_frames)
        size = path.stat().st_size
        seconds = _best(lambda: read_dump(path), 3)
        print(f"reader: {n_frames} frames x {n_paper} particles, {size / 1e6:.1f} MB in "
              f"{seconds:.3f} s = {size / 1e6 / seconds:.0f} MB/s")  # fmt: skip

    grid = Grid.from_box([[0, BOX_SIDE]] * 3, cells=(50, 50, 50))
    width, cutoff = 3 * RADIUS, 3.0
    pos, mass, vel = _bed(n_paper)
    values = np.column_stack([mass, mass[:, None] * vel])
    t = _best(lambda: deposit(grid, pos, values, width, cutoff))
    print(f"density+momentum+velocity, {n_paper} particles, 50^3 grid, w = 3R: {t:.2f} s")
    radii = np.full(n_paper, RADIUS)
    t = _best(lambda: coarse_grain_frame(grid, pos, mass, vel, radii, width, cutoff))
    print(f"all particle fields (+volume fraction, kinetic stress), {n_paper} particles: {t:.2f} s")

    rng = np.random.default_rng(1)
    n_contacts = 300_000
    i = rng.integers(0, n_paper, n_contacts)
    direction = rng.normal(size=(n_contacts, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    a = pos[i]
    b = a + 2 * RADIUS * direction
    contacts = Contacts(a, b, rng.normal(size=(n_contacts, 3)) * 1e-3, 0.5 * (a + b))
    for mode in ("point", "line"):
        t = _best(lambda mode=mode: contact_stress(grid, contacts, width, cutoff, mode), 1)
        print(f"contact stress, {n_contacts} contacts, mode {mode}: {t:.2f} s")

    print("scaling (density+momentum, 50^3 grid):")
    per_particle = []
    for n in (10_000, 30_000, 100_000, 300_000):
        p, m, v = _bed(n, 2)
        t = _best(
            lambda p=p, m=m, v=v: deposit(
                grid, p, np.column_stack([m, m[:, None] * v]), width, cutoff
            )
        )
        per_particle.append(t / n)
        print(f"  {n:>7d} particles: {t:.3f} s ({t / n * 1e6:.2f} us/particle)")

    sub = Grid.from_box([[0, BOX_SIDE]] * 3, cells=(50, 50, 50))
    t0 = time.perf_counter()
    xs = sub.centres(0)
    count = 0
    norm = 1.0 / ((2 * np.pi) ** 1.5 * width**3)
    for x in xs[:5]:
        for y in sub.centres(1)[:10]:
            for z in sub.centres(2)[:5]:
                d2 = (pos[:, 0] - x) ** 2 + (pos[:, 1] - y) ** 2 + (pos[:, 2] - z) ** 2
                near = d2 < (cutoff * width) ** 2
                _ = norm * np.sum(mass[near] * np.exp(-0.5 * d2[near] / width**2))
                count += 1
    per_point = (time.perf_counter() - t0) / count
    reference = per_point * np.prod(grid.shape)
    ours = _best(lambda: deposit(grid, pos, mass[:, None], width, cutoff))
    print(f"reference per-grid-point loop (density only): {per_point * 1e3:.2f} ms/point timed on "
          f"{count} of {np.prod(grid.shape)} points, extrapolated to the 50^3 grid: "
          f"{reference:.0f} s; ours (density only) {ours:.2f} s; "
          f"speed-up {reference / ours:.0f}x")  # fmt: skip
    small = Grid.from_box([[0, 0.02]] * 3, cells=(8, 8, 8))
    p_small = pos[np.all(pos < 0.02, axis=1)]
    m_small = np.full(len(p_small), 5.4e-6)
    ref = _reference_density(small, p_small, m_small, width, cutoff)
    mine = deposit(small, p_small, m_small[:, None], width, cutoff)[0]
    print("check on an 8^3 sub-grid: total mass reference "
          f"{ref.sum() * small.cell_volume / m_small.sum():.3f}"
          " of the particles (the continuous truncated kernel loses mass at the cut-off and the "
          f"grid edge), ours {mine.sum() * small.cell_volume / m_small.sum():.6f}")  # fmt: skip


if __name__ == "__main__":
    main()
