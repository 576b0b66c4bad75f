"""The particles every deck inserts: the shapes (sphere, bi-sphere) and their sizes, and the prime
insertion seeds LIGGGHTS requires."""

from __future__ import annotations

import math

from ..errors import CalibError

SHAPES = ("bisphere", "sphere")


def bisphere_offsets(radius: float, aspect_ratio: float) -> float:
    """Centre distance d of two equal spheres of radius r with length/width = aspect ratio."""
    return 2.0 * radius * (aspect_ratio - 1.0)


def spheres_per_body(shape: str) -> int:
    """LIGGGHTS spheres (atoms) per particle: a bi-sphere is two."""
    return 2 if shape == "bisphere" else 1


def particle_volume(shape: str, radius: float, aspect_ratio: float) -> float:
    """Solid volume (m3) of a sphere, or of a bi-sphere (two spheres minus their lens)."""
    sphere = 4.0 / 3.0 * math.pi * radius**3
    if shape == "sphere":
        return sphere
    d = bisphere_offsets(radius, aspect_ratio)
    lens = math.pi * (4 * radius + d) * (2 * radius - d) ** 2 / 12.0
    return 2 * sphere - lens


def bounding_radius(shape: str, radius: float, aspect_ratio: float) -> float:
    """Half the particle's length: its sphere radius, or a bi-sphere's radius plus half its
    offset."""
    return radius if shape == "sphere" else radius + 0.5 * bisphere_offsets(radius, aspect_ratio)


_SEED_BASE, _STREAM_STEP, _SEED_STEP = 10007, 1000, 7919
INT32_MAX = 2**31 - 1  # LIGGGHTS reads seeds as a C int
#: the largest gap between consecutive primes below 2**31 (after 1453168141; the next record gap,
#: 320, follows 2300942549 > 2**31), so the next prime at or above n < 2**31 is at most n + 292
PRIME_GAP = 292
#: streams 0..2 are the FT4 partials' (template, distribution, insert); the dosing deck gives pocket
#: k stream 4 + k (4 pockets by default: up to 7).  63 leaves room for 60 pockets and costs 7 seeds
MAX_STREAM = 63
#: the largest seed whose every stream's prime is below INT32_MAX, the prime gap kept as margin
MAX_SEED = (INT32_MAX - 1 - PRIME_GAP - _SEED_BASE - _STREAM_STEP * MAX_STREAM) // _SEED_STEP


def prime_seed(seed: int, stream: int) -> int:
    """A prime above 10000 (LIGGGHTS requires one): the first prime at or above
    10007 + 1000 stream + 7919 seed, below 2**31 - 1 for seeds up to ``MAX_SEED``.  Distinct
    per stream of one seed, and per (seed, stream) for streams 0..7 (7 * 1000 < 7919)."""
    if not 0 <= stream <= MAX_STREAM:
        raise ValueError(f"seed stream {stream} outside 0..{MAX_STREAM}")
    n = _SEED_BASE + _STREAM_STEP * stream + _SEED_STEP * seed
    while not _is_prime(n):
        n += 1
    return n


def check_particles(shape: str, aspect_ratio: float, where: str) -> None:
    """A rig's particle settings: a known shape, a bi-sphere's aspect ratio in (1, 2)."""
    if shape not in SHAPES:
        raise CalibError(
            f"particle_shape must be one of {SHAPES}, got {shape!r}",
            field=f"{where}.particle_shape",
        )
    if not 1.0 < aspect_ratio < 2.0:
        raise CalibError(
            f"aspect_ratio must be in (1, 2), got {aspect_ratio:g}", field=f"{where}.aspect_ratio"
        )


def check_seed(value: object, where: str, *, path: object | None = None) -> int:
    """An insertion seed: an integer in [0, MAX_SEED], else a CalibError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEED:
        raise CalibError(
            f"must be an integer in [0, {MAX_SEED}], got {value!r}", path=path, field=where
        )
    return value


def _is_prime(n: int) -> bool:
    if n < 2 or n % 2 == 0:
        return n == 2
    k = 3
    while k * k <= n:
        if n % k == 0:
            return False
        k += 2
    return True


def spheres(plan) -> int:
    """Spheres a deck's plan inserts (an FT4 or a dosing plan: its particles and their shape)."""
    return plan.n_particles * spheres_per_body(plan.settings.particle_shape)
