"""What a calibrated rig of single numbers shares: observables each compared with its measured
value by a relative error (the heap's angle of repose), and curves of numbers at fixed abscissae
compared by a normalised RMS error (the compressibility at each normal stress).

A rig built on :class:`ScalarRig` declares its :data:`Scalar` and :data:`CurveSet` tables and
gives what only it knows (settings, deck, parse, measured-table reading); the calibration-facing
methods (targets, errors, residual terms, twin tables, the fingerprint's form) are these.  The FT4
keeps its own: its curve is a file with its own Eq. 1.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import checks as ck
from ..errors import CalibError
from .base import CalibratedRig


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


def finite(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class Measured:
    """A scalar rig's measured data: the numbers given (keyed like the responses) and their source."""

    values: dict = field(default_factory=dict)
    source: str = ""

    @property
    def curve_kind(self) -> str:
        """"twin target" when the numbers are a simulation's (``source`` starts with "twin"), else
        "measured"."""
        return "twin target" if (self.source or "").lower().startswith("twin") else "measured"


def load_scalars(path: Path, table: dict, scalars: dict[str, Scalar], where: str = "measured",
                 extra: tuple[str, ...] = ()) -> tuple[dict, str]:
    """The ``[measured]`` numbers of ``scalars`` (each checked against its plausible range) and the
    source; ``extra`` keys are left to the caller."""
    ck.check_keys(path, where, table, (*scalars, "source", *extra))
    values = {}
    for key, s in scalars.items():
        if key in table:
            v = ck.number(path, f"{where}.{key}", table[key])
            lo, hi = s.plausible
            if not lo <= v <= hi:
                raise ck.fail(path, f"{where}.{key}", f"{v:g} {s.unit} is outside the plausible range "
                              f"[{lo:g}, {hi:g}] {s.unit}")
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
        self.observables = {**{k: s.unit for k, s in self.scalars.items()},
                            **{k: c.unit for c in self.curves for k in c.keys}}
        self.default_tolerances = {**{s.tolerance: s.default for s in self.scalars.values()},
                                   **{c.tolerance: c.default for c in self.curves}}
        self.error_tolerances = {**{s.error: (s.tolerance, s.label) for s in self.scalars.values()},
                                 **{c.tolerance: (c.tolerance, c.label) for c in self.curves}}
        # a curve's points too: the loop compares each one's scatter with the curve's tolerance, and
        # the posterior models each one
        self.relative_tolerances = {**{k: (s.tolerance, s.label) for k, s in self.scalars.items()},
                                    **{k: (c.tolerance, f"{c.label.split(' NRMSE')[0]} at {k.rsplit('_at_', 1)[-1]}")
                                       for c in self.curves for k in c.keys}}
        if not self.main_responses:
            self.main_responses = tuple(self.observables)

    def targets(self, experiment, preset: str | None = None) -> dict[str, float]:
        return {k: float(v) for k, v in experiment.measured.values.items() if k in self.observables}

    def responses_of(self, result: dict) -> dict[str, float]:
        return {k: result.get(k, np.nan) if finite(result.get(k)) else np.nan for k in self.observables}

    def errors(self, responses, targets) -> dict[str, float]:
        """Each scalar's |sim - measured| / |measured|, each curve's RMS of (sim - measured) over the
        RMS of the measured points (NaN where a response or its target is missing)."""
        out = {}
        for k, s in self.scalars.items():
            out[s.error] = math.nan
            if k in targets and finite(responses.get(k)) and targets[k] != 0:
                out[s.error] = abs(responses[k] - targets[k]) / abs(targets[k])
        for c in self.curves:
            keys = [k for k in c.keys if k in targets]
            out[c.tolerance] = math.nan
            if keys and all(finite(responses.get(k)) for k in keys):
                sim = np.array([responses[k] for k in keys])
                ref = np.array([targets[k] for k in keys])
                out[c.tolerance] = float(np.sqrt(np.mean((sim - ref) ** 2)) / max(np.sqrt(np.mean(ref**2)), 1e-30))
        return out

    def residual_terms(self, targets, tolerances, known) -> list[tuple[str, float, float]]:
        """Each scalar with its tolerance times its target as the scale; each curve point with the
        curve's tolerance times the curve's RMS times sqrt(n), so that a curve weighs as one error."""
        terms = [(k, targets[k], tolerances[s.tolerance] * max(abs(targets[k]), 1e-30))
                 for k, s in self.scalars.items() if k in targets and k in known]
        for c in self.curves:
            keys = [k for k in c.keys if k in targets and k in known]
            if keys:
                rms = max(float(np.sqrt(np.mean([targets[k] ** 2 for k in keys]))), 1e-30)
                terms += [(k, targets[k], tolerances[c.tolerance] * rms * math.sqrt(len(keys))) for k in keys]
        return terms

    def twin_measurement(self, run_dir: Path, result: dict, out_dir: Path, name: str = "measured") -> dict:
        missing = [k for k in self.observables if not finite(result.get(k))]
        if missing:
            raise CalibError(f"the twin run measured no {', '.join(missing)}", path=run_dir)
        return {k: float(result[k]) for k in self.observables}

    def simulated_targets(self, experiment) -> set[str]:
        return set(self.response_names()) if experiment.measured.curve_kind == "twin target" else set()

    def fingerprint(self, experiment) -> dict:
        return asdict(experiment.settings)
