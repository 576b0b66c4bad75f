"""First estimates of the parameter values from the screening response model (paper, section 2.2).

The coded point x in [-1, +1]^k is chosen by bounded least squares so that the model's predictions
match the measured responses::

    residual_r(x) = weight_r * (prediction_r(x) - target_r) / scale_r

``scale_r`` defaults to |target_r|, so residuals are relative errors.  Written to ``estimate.toml``
in the parameters' display units.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomlkit
import tomlkit.items
from scipy.optimize import least_squares

from ..errors import CalibError
from ..parameters import ParameterSpace
from ..runs.workspace import atomic_write_text
from .response import CODED_PREFIX, LinearResponseModel

BOUND_TOL = 1e-6
"""A coded value within this of -1 or +1 counts as at the bound."""

TOLERANCE = 1e-12


@dataclass(frozen=True)
class Estimate:
    """Result of ``first_estimate``.

    ``coded`` follows the order of the parameter space; ``values`` are SI; ``predicted`` holds
    every response of the model at the estimate; ``residuals`` are (predicted - target) / scale
    for the responses that were matched (relative errors with the default scales).
    """

    coded: np.ndarray
    values: dict[str, float]
    predicted: dict[str, float]
    residuals: dict[str, float]
    success: bool
    cost: float
    at_bounds: list[str]
    targets: dict[str, float] = field(default_factory=dict)
    scales: dict[str, float] = field(default_factory=dict)
    ignored_targets: list[str] = field(default_factory=list)
    message: str = ""


def _feature_order(model: object, space: ParameterSpace) -> np.ndarray:
    """Index into the space's coded vector for each model feature."""
    names = list(getattr(model, "parameter_names_", None) or [])
    if not names:
        raw = [str(n) for n in getattr(model, "feature_names_in_", [])]
        names = [n[len(CODED_PREFIX) :] if n.startswith(CODED_PREFIX) else n for n in raw]
    k = len(space)
    if sorted(names) == sorted(space.names):
        return np.array([space.names.index(n) for n in names])
    if len(names) == k and all(re.fullmatch(r"x\d+", n) for n in names):
        return np.arange(k)
    raise CalibError(
        f"the response model's parameters {names} do not match the parameter space {space.names}"
    )


def _finite_dict(
    values: Mapping[str, float] | None, what: str, positive: bool | None
) -> dict[str, float]:
    """Validated floats: any finite (``positive=None``), > 0 (True) or >= 0 (False)."""
    out: dict[str, float] = {}
    for key, val in (values or {}).items():
        try:
            v = float(val)
        except (TypeError, ValueError) as exc:
            raise CalibError(f"{what} must be a number, got {val!r}", field=key) from exc
        bad_sign = (positive is True and v <= 0) or (positive is False and v < 0)
        if not math.isfinite(v) or bad_sign:
            rule = {None: "a", True: "a positive", False: "a non-negative"}[positive]
            raise CalibError(f"{what} must be {rule} finite number, got {val!r}", field=key)
        out[key] = v
    return out


def _default_scale(model: object, r: int, target: float) -> float:
    """|target|, or for a (near) zero target the half-range of the modelled response (else 1)."""
    coef = getattr(model, "coef_", None)
    half_range = float(np.sum(np.abs(coef[r]))) if coef is not None else 0.0
    intercept = getattr(model, "intercept_", None)
    magnitude = half_range + (abs(float(intercept[r])) if intercept is not None else 0.0)
    if abs(target) > 1e-9 * magnitude and target != 0.0:
        return abs(target)
    return half_range if half_range > 0 else 1.0


def first_estimate(
    model: LinearResponseModel,
    space: ParameterSpace,
    targets: Mapping[str, float],
    *,
    scales: Mapping[str, float] | None = None,
    weights: Mapping[str, float] | None = None,
    x0: Sequence[float] | np.ndarray | None = None,
    n_starts: int = 8,
    seed: int = 0,
) -> Estimate:
    """Coded point in [-1, +1]^k whose predictions best match ``targets`` (bounded least squares).

    Only responses named both by the model and in ``targets`` are used.  The search starts from
    ``x0`` (coded, space order; default the centre) and from ``n_starts`` points drawn with
    ``default_rng(seed)``; the lowest cost wins, and among equal costs the point nearest ``x0``.
    """
    response_names = list(model.response_names_)
    target_values = _finite_dict(targets, "target", positive=None)
    used = [r for r in response_names if r in target_values]
    ignored = [r for r in targets if r not in response_names]
    if not used:
        raise CalibError(
            f"no target matches a modelled response: targets {sorted(targets)}, "
            f"responses {response_names}"
        )
    scale_in = _finite_dict(scales, "scale", positive=True)
    weight_in = _finite_dict(weights, "weight", positive=False)
    idx = np.array([response_names.index(r) for r in used])
    t = np.array([float(target_values[r]) for r in used])
    s = np.array(
        [
            scale_in.get(r, _default_scale(model, i, tv))
            for r, i, tv in zip(used, idx, t, strict=True)
        ]
    )
    w = np.array([weight_in.get(r, 1.0) for r in used])

    src = _feature_order(model, space)
    k = len(space)

    def predict(x: np.ndarray) -> np.ndarray:
        return np.asarray(model.predict(x[src].reshape(1, -1)), dtype=float)[0]

    def residual(x: np.ndarray) -> np.ndarray:
        return w * (predict(x)[idx] - t) / s

    jac: object = "2-point"
    if isinstance(model, LinearResponseModel):
        j_const = (w / s)[:, None] * np.asarray(model.coef_)[idx][:, np.argsort(src)]

        def jac(x: np.ndarray) -> np.ndarray:
            return j_const

    start = np.zeros(k) if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
    if start.shape != (k,) or not np.all(np.isfinite(start)):
        raise CalibError(f"x0 must be {k} finite coded values")
    start = np.clip(start, -1.0, 1.0)
    rng = np.random.default_rng(seed)
    starts = [start, *rng.uniform(-1.0, 1.0, size=(max(int(n_starts), 0), k))]

    best = None
    for x_start in starts:
        res = least_squares(
            residual,
            x_start,
            jac=jac,
            bounds=(-np.ones(k), np.ones(k)),
            method="trf",
            ftol=TOLERANCE,
            xtol=TOLERANCE,
            gtol=TOLERANCE,
        )
        distance = float(np.linalg.norm(res.x - start))
        if best is None:
            best = (res, distance)
            continue
        cost_best = best[0].cost
        tie = abs(res.cost - cost_best) <= 1e-9 * max(cost_best, 1e-300) + 1e-24
        if (not tie and res.cost < cost_best) or (tie and distance < best[1]):
            best = (res, distance)
    res = best[0]
    x = np.clip(res.x, -1.0, 1.0)
    x = np.where(np.abs(np.abs(x) - 1.0) <= BOUND_TOL, np.sign(x), x)
    physical = space.to_physical(x.reshape(1, -1))[0]
    pred = predict(x)
    at_bounds = [
        p.name
        for j, p in enumerate(space)
        if abs(x[j]) >= 1.0 - BOUND_TOL or (res.active_mask[j] != 0)
    ]
    return Estimate(
        coded=x,
        values=space.as_dict(physical),
        predicted={r: float(pred[i]) for i, r in enumerate(response_names)},
        residuals={
            r: float((pred[i] - tv) / sv) for r, i, tv, sv in zip(used, idx, t, s, strict=True)
        },
        success=bool(res.success),
        cost=float(0.5 * np.sum(residual(x) ** 2)),
        at_bounds=at_bounds,
        targets={r: float(tv) for r, tv in zip(used, t, strict=True)},
        scales={r: float(sv) for r, sv in zip(used, s, strict=True)},
        ignored_targets=ignored,
        message=str(res.message),
    )


def _toml_number(value: object) -> object:
    """A plain Python bool/int/float/str (numpy scalars unwrapped) for tomlkit."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value)  # written by repr: round-trips exactly; nan and inf as TOML nan/inf
    if isinstance(value, str):
        return value
    if isinstance(value, list | tuple):
        return [_toml_number(v) for v in value]
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _toml_table(items: Mapping[str, object], comment: str = "") -> tomlkit.items.Table:
    table = tomlkit.table()
    if comment:
        table.comment(comment)
    for key, value in items.items():
        table.add(key, _toml_number(value))
    return table


def estimate_toml(estimate: Estimate, space: ParameterSpace) -> str:
    """Text of ``estimate.toml``: values in display units, a units table, the predictions.

    Floats are written exactly (shortest repr); a non-finite value is written as TOML
    ``nan``/``inf``.
    """
    values = {p.name: estimate.values[p.name] / p.display_factor for p in space}
    units = {p.name: p.display_unit or p.unit for p in space}
    coded = {p.name: float(estimate.coded[j]) for j, p in enumerate(space)}
    doc = tomlkit.document()
    doc.add(
        tomlkit.comment(
            "First estimate of the parameters from the Plackett-Burman linear response model."
        )
    )
    doc.add(tomlkit.nl())
    tables = {
        "estimate": _toml_table(
            {
                "success": estimate.success,
                "cost": estimate.cost,
                "at_bounds": list(estimate.at_bounds),
            }
        ),
        "parameters": _toml_table(values, "in the units of [units]"),
        "units": _toml_table(units),
        "coded": _toml_table(coded, "-1 = lower bound, +1 = upper bound"),
        "targets": _toml_table(estimate.targets),
        "predicted": _toml_table(estimate.predicted),
        "residuals": _toml_table(estimate.residuals, "(predicted - target) / scale"),
    }
    for name, table in tables.items():
        doc.add(name, table)
    return tomlkit.dumps(doc)


def write_estimate_toml(
    path: str | os.PathLike[str], estimate: Estimate, space: ParameterSpace
) -> Path:
    """Write ``estimate.toml`` atomically (temporary file in the same directory, then replace)."""
    path = Path(path)
    text = estimate_toml(estimate, space)
    atomic_write_text(path, text)
    return path
