"""Calibration parameters: coded levels (-1 .. +1) to physical values and back.

A ``Parameter`` maps the coded interval [-1, +1] onto its physical bounds, linearly or on a
log scale (the geometric mean is coded 0).  Values inside the code are SI; the unit named in the
experiment file is converted once on the way in (see ``calib.config.units``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import CalibError

SCALES = ("linear", "log")


@dataclass(frozen=True)
class Parameter:
    """One calibrated quantity.

    ``low`` and ``high`` are SI values; ``unit`` is the SI unit they are in (for labels), and
    ``display_unit`` with ``display_factor`` the unit the user wrote (value_display =
    value_SI / display_factor).
    """

    name: str
    low: float
    high: float
    unit: str = "-"
    scale: str = "linear"
    display_unit: str | None = None
    display_factor: float = 1.0
    description: str = ""

    def __post_init__(self) -> None:
        if self.scale not in SCALES:
            raise CalibError(f"scale must be one of {SCALES}, got {self.scale!r}", field=self.name)
        if not (np.isfinite(self.low) and np.isfinite(self.high)):
            raise CalibError("bounds must be finite numbers", field=self.name)
        if not self.high > self.low:
            raise CalibError(
                f"upper bound {self.high:g} must be greater than lower bound {self.low:g}",
                field=self.name,
            )
        if self.scale == "log" and self.low <= 0:
            raise CalibError("a log-scale parameter needs a positive lower bound", field=self.name)

    @property
    def label(self) -> str:
        """Column label with the display unit, e.g. ``surface_energy_J_m2``."""
        unit = self.display_unit or self.unit
        if unit in ("-", "", None):
            return self.name
        return f"{self.name}_{unit_slug(unit)}"

    def to_physical(self, coded: float | np.ndarray) -> np.ndarray | float:
        c = np.asarray(coded, dtype=float)
        if self.scale == "linear":
            out = self.low + (c + 1.0) * 0.5 * (self.high - self.low)
        else:
            lo, hi = np.log(self.low), np.log(self.high)
            out = np.exp(lo + (c + 1.0) * 0.5 * (hi - lo))
        return float(out) if out.ndim == 0 else out

    def to_coded(self, value: float | np.ndarray) -> np.ndarray | float:
        v = np.asarray(value, dtype=float)
        if self.scale == "linear":
            out = 2.0 * (v - self.low) / (self.high - self.low) - 1.0
        else:
            lo, hi = np.log(self.low), np.log(self.high)
            out = 2.0 * (np.log(v) - lo) / (hi - lo) - 1.0
        return float(out) if out.ndim == 0 else out

    def contains(self, value: float, rtol: float = 1e-9) -> bool:
        span = self.high - self.low
        return self.low - rtol * span <= value <= self.high + rtol * span


def unit_slug(unit: str) -> str:
    """``J/m2`` -> ``J_m2``, ``g/mL`` -> ``g_mL``: a unit safe inside a column name."""
    return unit.replace("/", "_").replace(" ", "").replace("^", "").replace("*", "")


@dataclass(frozen=True)
class ParameterSpace:
    """An ordered set of parameters; rows of coded arrays follow ``names``."""

    parameters: tuple[Parameter, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        names = [p.name for p in self.parameters]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise CalibError(f"parameter(s) defined twice: {', '.join(sorted(dup))}")

    def __len__(self) -> int:
        return len(self.parameters)

    def __iter__(self):
        return iter(self.parameters)

    def __getitem__(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def to_physical(self, coded: np.ndarray) -> np.ndarray:
        """(n, k) coded array -> (n, k) SI array; (n, 0) for a space without parameters."""
        c = np.atleast_2d(np.asarray(coded, dtype=float))
        if not self.parameters:
            return np.empty((c.shape[0], 0))
        return np.column_stack([p.to_physical(c[:, j]) for j, p in enumerate(self.parameters)])

    def to_coded(self, physical: np.ndarray) -> np.ndarray:
        """(n, k) SI array -> (n, k) coded array; (n, 0) for a space without parameters."""
        v = np.atleast_2d(np.asarray(physical, dtype=float))
        if not self.parameters:
            return np.empty((v.shape[0], 0))
        return np.column_stack([p.to_coded(v[:, j]) for j, p in enumerate(self.parameters)])

    def as_dict(self, physical_row: Sequence[float]) -> dict[str, float]:
        return {p.name: float(v) for p, v in zip(self.parameters, physical_row, strict=True)}

    def from_dict(self, values: Mapping[str, float]) -> np.ndarray:
        return np.array([float(values[p.name]) for p in self.parameters])

    def center(self) -> dict[str, float]:
        return self.as_dict(self.to_physical(np.zeros((1, len(self))))[0])

    def subset(self, names: Iterable[str]) -> ParameterSpace:
        wanted = list(names)
        return ParameterSpace(tuple(self[n] for n in wanted))
