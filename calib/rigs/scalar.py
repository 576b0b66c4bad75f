"""What a calibrated rig of single numbers shares: observables each compared with its measured
value by a relative error (the heap's angle of repose), and curves of numbers at fixed abscissae
compared by a normalised RMS error (the compressibility at each normal stress).

A rig built on ``ScalarRig`` declares its ``Scalar`` and ``CurveSet`` tables and
gives what only it knows (settings, deck, parse, measured-table reading); the calibration-facing
methods (targets, errors, residual terms, twin tables, the fingerprint's form) are these.  The FT4
keeps its own: its curve is a file with its own Eq. 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import checks as ck
from ..errors import CalibError
from .base import CalibratedRig, curve_nrmse, finite, relative_error


@dataclass(frozen=True)
class Scalar:
    """One measured number: ``unit``, its tolerance key (``<key>_tolerance`` in ``[targets]``), the
    default relative tolerance, its label, and the range a measured value must lie in."""

    unit: str
    tolerance: str
    default: float
    label: str
    plausible: tuple[float, float]

    @property
    def error(self) -> str:
        return f"{self.tolerance}_error"


@dataclass(frozen=True)
class CurveSet:
    """Numbers at fixed abscissae (one response each, ``keys``), compared as one NRMSE error."""

    keys: tuple[str, ...]
    unit: str
    tolerance: str  # also the error's name
    default: float
    label: str


def _point_label(curve: CurveSet, key: str) -> str:
    """How a person names one point of a curve: "compressibility curve at 15000Pa"."""
    if "_at_" in key:
        return f"{curve.label.split(' NRMSE')[0]} at {key.rsplit('_at_', 1)[-1]}"
    return key.replace("_", " ")


@dataclass(frozen=True)
class Measured:
    """A scalar rig's measured data: the numbers given (keyed like the responses) and their
    source."""

    values: dict = field(default_factory=dict)
    source: str = ""

    @property
    def curve_kind(self) -> str:
        """ "twin target" when the numbers are a simulation's (``source`` starts with "twin"), else
        "measured"."""
        return "twin target" if (self.source or "").lower().startswith("twin") else "measured"


#: the reference's entry of the ``source`` key of every scalar rig's ``[measured]`` table
SOURCE_DOC = ck.KeyDoc(
    'where the data come from; a text starting with "twin" marks a twin target (a simulation '
    "standing for the measurement)",
    type="string",
)


def scalar_keys(scalars: dict[str, Scalar]) -> tuple[str, ...]:
    """The keys a ``[measured]`` table of ``scalars`` takes (``load_scalars``)."""
    return (*scalars, "source")


def scalar_docs(scalars: dict[str, Scalar]) -> dict[str, ck.KeyDoc]:
    """The reference's entry of each key of a ``[measured]`` table of ``scalars``."""
    docs = {
        k: ck.KeyDoc(
            f"the measured {s.label}", s.unit, f"[{s.plausible[0]:g}, {s.plausible[1]:g}]", "number"
        )
        for k, s in scalars.items()
    }
    return {**docs, "source": SOURCE_DOC}


def load_scalars(
    path: Path,
    table: dict,
    scalars: dict[str, Scalar],
    where: str = "measured",
    extra: tuple[str, ...] = (),
) -> tuple[dict, str]:
    """The ``[measured]`` numbers of ``scalars`` (each checked against its plausible range) and the
    source; ``extra`` keys are left to the caller."""
    ck.check_keys(path, where, table, (*scalar_keys(scalars), *extra))
    values = {}
    for key, s in scalars.items():
        if key in table:
            v = ck.number(path, f"{where}.{key}", table[key])
            lo, hi = s.plausible
            if not lo <= v <= hi:
                raise ck.fail(
                    path,
                    f"{where}.{key}",
                    f"{v:g} {s.unit} is outside the plausible range [{lo:g}, {hi:g}] {s.unit}",
                )
            values[key] = v
    source = ck.string(path, f"{where}.source", table.get("source", ""))
    return values, source


class ScalarRig(CalibratedRig):
    """A calibrated rig whose responses are its ``scalars`` and its ``curves``' points."""

    scalars: dict[str, Scalar] = {}
    curves: tuple[CurveSet, ...] = ()

    def __init__(self):
        self._derive()

    def _derive(self) -> None:
        """The interface's tables from ``scalars`` and ``curves`` (again when a configured rig
        changes them)."""
        self.observables = {
            **{k: s.unit for k, s in self.scalars.items()},
            **{k: c.unit for c in self.curves for k in c.keys},
        }
        self.default_tolerances = {
            **{s.tolerance: s.default for s in self.scalars.values()},
            **{c.tolerance: c.default for c in self.curves},
        }
        self.error_tolerances = {
            **{s.error: (s.tolerance, s.label) for s in self.scalars.values()},
            **{c.tolerance: (c.tolerance, c.label) for c in self.curves},
        }
        # a curve's points too: the loop compares each one's scatter with the curve's tolerance, and
        # the posterior models each one
        self.relative_tolerances = {
            **{k: (s.tolerance, s.label) for k, s in self.scalars.items()},
            **{k: (c.tolerance, _point_label(c, k)) for c in self.curves for k in c.keys},
        }
        if not self.main_responses:
            self.main_responses = tuple(self.observables)

    def targets(self, measured, settings, preset: str) -> dict[str, float]:
        return {k: float(v) for k, v in measured.values.items() if k in self.observables}

    def responses_of(self, result: dict) -> dict[str, float]:
        return {
            k: result.get(k, np.nan) if finite(result.get(k)) else np.nan for k in self.observables
        }

    def errors_table(self, responses, targets, rows: int) -> dict[str, np.ndarray]:
        """Each scalar's |sim - measured| / |measured|, each curve's RMS of (sim - measured) over
        the RMS of the measured points (NaN where a response or its target is missing)."""
        out = {
            s.error: relative_error(responses, k, targets, rows) for k, s in self.scalars.items()
        }
        out.update(
            {c.tolerance: curve_nrmse(responses, c.keys, targets, rows) for c in self.curves}
        )
        return out

    def residual_terms(self, targets, tolerances, known) -> list[tuple[str, float, float]]:
        """Each scalar with its tolerance times its target as the scale; each curve point with the
        curve's tolerance times the curve's RMS times sqrt(n), so that a curve weighs as one
        error."""
        terms = [
            (k, targets[k], tolerances[s.tolerance] * max(abs(targets[k]), 1e-30))
            for k, s in self.scalars.items()
            if k in targets and k in known
        ]
        for c in self.curves:
            keys = [k for k in c.keys if k in targets and k in known]
            if keys:
                rms = max(float(np.sqrt(np.mean([targets[k] ** 2 for k in keys]))), 1e-30)
                terms += [
                    (k, targets[k], tolerances[c.tolerance] * rms * math.sqrt(len(keys)))
                    for k in keys
                ]
        return terms

    def twin_measurement(
        self, run_dir: Path, result: dict, out_dir: Path, name: str = "measured"
    ) -> dict:
        missing = [k for k in self.observables if not finite(result.get(k))]
        if missing:
            raise CalibError(f"the twin run measured no {', '.join(missing)}", path=run_dir)
        return {k: float(result[k]) for k in self.observables}

    def simulated_targets(self, measured) -> set[str]:
        return set(self.response_names()) if measured.curve_kind == "twin target" else set()


def read_xy_csv(path: Path, where: str, columns: tuple[str, str], what: str) -> pd.DataFrame:
    """A measured curve (an instrument's export) of two columns, the first positive and rising."""
    try:
        df = pd.read_csv(path, comment="#")
    except Exception as exc:  # pandas raises many kinds
        raise CalibError(f"cannot read the {what}: {exc}", path=path, field=where) from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise CalibError(
            f"missing column(s) {', '.join(missing)}; a {what} needs {', '.join(columns)}",
            path=path,
            field=where,
        )
    return checked_xy(df[list(columns)].apply(pd.to_numeric, errors="coerce"), path, where, what)


def checked_xy(df: pd.DataFrame, path: Path, where: str, what: str) -> pd.DataFrame:
    a = df.to_numpy(dtype=float)
    if len(df) < 2 or not np.isfinite(a).all():
        raise CalibError(
            f"the {what} needs at least 2 rows of finite numbers", path=path, field=where
        )
    if (a[:, 0] <= 0).any() or (np.diff(a[:, 0]) <= 0).any():
        raise CalibError(f"{df.columns[0]} must be positive and rising", path=path, field=where)
    return df


def xy_from_table(
    path: Path, table: dict, columns: tuple[str, str], what: str
) -> pd.DataFrame | None:
    """The curve of ``[measured]``: a CSV file named by ``curve``, or the two columns as lists in
    the table; None when the table gives neither."""
    if "curve" in table:
        if any(c in table for c in columns):
            raise ck.fail(
                path, "measured.curve", "give the curve as a file or as the two lists, not both"
            )
        return read_xy_csv(
            Path(path).parent / ck.string(path, "measured.curve", table["curve"]),
            "measured.curve",
            columns,
            what,
        )
    if all(c in table for c in columns):
        cols = {}
        for c in columns:
            v = table[c]
            if not isinstance(v, list):
                raise ck.fail(path, f"measured.{c}", f"must be a list of numbers, got {v!r}")
            cols[c] = [ck.number(path, f"measured.{c}[{i}]", x) for i, x in enumerate(v, 1)]
        if len(cols[columns[0]]) != len(cols[columns[1]]):
            raise ck.fail(path, "measured", f"{columns[0]} and {columns[1]} differ in length")
        return checked_xy(pd.DataFrame(cols), path, "measured", what)
    if any(c in table for c in columns):
        raise ck.fail(path, "measured", f"give both {columns[0]} and {columns[1]}")
    return None


def at_abscissae(curve: pd.DataFrame, xs, factor: float, key) -> dict[str, float]:
    """The curve's second column at each of ``xs`` (SI; the first column is in SI / ``factor``),
    linear between its points, keyed by ``key(x)``; an x outside the curve's range has none."""
    x = curve.iloc[:, 0].to_numpy(dtype=float) * factor
    y = curve.iloc[:, 1].to_numpy(dtype=float)
    lo, hi = x.min(), x.max()
    order = np.argsort(x)
    return {
        key(v): float(np.interp(v, x[order], y[order]))
        for v in xs
        if lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9)
    }
