"""A run's identity: the hash of its canonical spec.

What determines a run's result (rig, template content, preset and plan, material, seed, LIGGGHTS
build; floats normalised to 12 significant digits) names its directory, and nothing else: where the
run finds things on this machine (a user template directory) goes under the spec's ``paths`` key,
which ``spec.json`` keeps but the id ignores.  So the same physics asked twice, by any experiment,
is one run.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any


def normalise(value: Any) -> Any:
    """Canonical form for hashing: floats to 12 significant digits, dict keys sorted."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot hash a non-finite value {value!r}")
        v = float(f"{value:.12g}")
        return 0.0 if v == 0 else v
    if isinstance(value, dict):
        return {str(k): normalise(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [normalise(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return normalise(value.item())
    raise TypeError(f"cannot put {type(value).__name__} into a run spec")


IDENTITY_EXCLUDED = ("paths",)


def identity(spec: dict) -> dict:
    """The part of a spec that names the run (everything but where things are on this machine)."""
    return {k: v for k, v in spec.items() if k not in IDENTITY_EXCLUDED}


def canonical_json(spec: dict) -> str:
    return json.dumps(normalise(identity(spec)), sort_keys=True, separators=(",", ":"))


def run_id(spec: dict) -> str:
    return hashlib.sha256(canonical_json(spec).encode()).hexdigest()[:16]
