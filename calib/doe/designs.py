"""Screening designs, behind one adapter over pydoe.

The first calibration stage (paper, section 2.2) runs a 12-run Plackett–Burman design over up to
11 contact parameters.  Columns of the design that no parameter uses are kept as *dummy factors*:
their apparent effects are pure noise and give the standard error of an effect
(``calib.doe.response``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from pydoe import pbdesign

from ..errors import CalibError
from ..parameters import ParameterSpace

STANDARD_RUNS = 12
"""Runs of the default screening design (11 columns)."""


@dataclass(frozen=True)
class Design:
    """A two-level design in coded units.

    ``coded`` is (runs, columns) with values -1/+1; the first ``factor_columns`` columns are the
    factors (in the order of the parameter space), the others are the dummy factors named in
    ``dummy_names``.  The array is read-only.
    """

    coded: np.ndarray
    factor_columns: int
    dummy_names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        coded = np.array(self.coded, dtype=float)
        coded.setflags(write=False)
        object.__setattr__(self, "coded", coded)
        object.__setattr__(self, "dummy_names", list(self.dummy_names))
        if coded.ndim != 2 or coded.shape[1] != self.factor_columns + len(self.dummy_names):
            raise CalibError(
                f"design has shape {coded.shape}, expected {self.factor_columns} factor and "
                f"{len(self.dummy_names)} dummy columns"
            )

    @property
    def runs(self) -> int:
        return self.coded.shape[0]

    @property
    def factors(self) -> np.ndarray:
        """(runs, factor_columns) coded levels of the parameters."""
        return self.coded[:, : self.factor_columns]

    @property
    def dummies(self) -> np.ndarray:
        """(runs, n_dummies) coded levels of the unused columns."""
        return self.coded[:, self.factor_columns :]


def pb_runs(n_factors: int, *, smallest: bool = False) -> int:
    """Runs of the Plackett–Burman design used for ``n_factors``.

    12 for 1..11 factors (4 or 8 with ``smallest`` when they fit), else the next multiple of 4
    above ``n_factors``.
    """
    if isinstance(n_factors, bool) or not isinstance(n_factors, int | np.integer) or n_factors < 1:
        raise CalibError(f"a Plackett–Burman design needs at least one factor, got {n_factors!r}")
    smallest_runs = 4 * (int(n_factors) // 4 + 1)
    return smallest_runs if smallest else max(STANDARD_RUNS, smallest_runs)


def plackett_burman(n_factors: int, *, smallest: bool = False, seed: int | None = 0) -> Design:
    """Saturated Plackett–Burman design (``runs - 1`` columns) for ``n_factors`` parameters.

    ``seed`` permutes the run order reproducibly (``numpy.random.default_rng(seed)``); ``None``
    keeps pydoe's standard order.  The columns, and so the orthogonality, are never changed.
    """
    runs = pb_runs(n_factors, smallest=smallest)
    try:
        coded = np.asarray(pbdesign(runs - 1), dtype=float)
    except ValueError as exc:
        raise CalibError(f"no Plackett–Burman design for {n_factors} factors: {exc}") from exc
    if seed is not None:
        coded = coded[np.random.default_rng(seed).permutation(runs)]
    n_dummies = runs - 1 - int(n_factors)
    return Design(
        coded=coded,
        factor_columns=int(n_factors),
        dummy_names=[f"dummy_{i + 1}" for i in range(n_dummies)],
    )


def coded_column(name: str) -> str:
    return f"coded_{name}"


def space_filling(factors: int, runs: int, seed: int) -> Design:
    """A Latin hypercube of ``runs`` points over the coded box [-1, 1]^factors (scipy's, its centred
    L2 discrepancy improved by coordinate swaps; the same points for the same seed): the
    ``space-filling`` strategy's first runs.  A two-level design puts every run on a corner of the
    box, where a measured powder seldom is; these sample its inside."""
    from scipy.stats import qmc

    if runs < 2:
        raise CalibError(f"a space-filling design needs at least 2 runs, got {runs}")
    unit = qmc.LatinHypercube(d=factors, optimization="random-cd", seed=seed).random(runs)
    return Design(2.0 * unit - 1.0, factors)


def design_table(space: ParameterSpace, design: Design) -> pd.DataFrame:
    """One row per run: ``run`` (1..n), ``coded_<name>``, ``coded_dummy_k``, then ``p.label``.

    Physical columns are in each parameter's display unit (value_SI / display_factor).
    """
    if design.factor_columns != len(space):
        raise CalibError(
            f"the design has {design.factor_columns} factor columns but the parameter space "
            f"has {len(space)} parameters"
        )
    clash = set(space.names) & set(design.dummy_names)
    if clash:
        raise CalibError(
            f"parameter name(s) reserved for dummy factors: {', '.join(sorted(clash))}"
        )
    columns: dict[str, np.ndarray] = {"run": np.arange(1, design.runs + 1)}
    for j, p in enumerate(space):
        columns[coded_column(p.name)] = design.factors[:, j].copy()
    for j, name in enumerate(design.dummy_names):
        columns[coded_column(name)] = design.dummies[:, j].copy()
    physical = space.to_physical(design.factors)
    for j, p in enumerate(space):
        columns[p.label] = physical[:, j] / p.display_factor
    return pd.DataFrame(columns)


def physical_from_table(space: ParameterSpace, df: pd.DataFrame) -> np.ndarray:
    """(runs, k) SI values from a design table: the ``p.label`` columns, else ``coded_<name>``."""
    out = np.empty((len(df), len(space)))
    for j, p in enumerate(space):
        if p.label in df.columns:
            out[:, j] = df[p.label].to_numpy(dtype=float) * p.display_factor
        elif coded_column(p.name) in df.columns:
            out[:, j] = p.to_physical(df[coded_column(p.name)].to_numpy(dtype=float))
        else:
            raise CalibError(
                f"design table has neither {p.label!r} nor {coded_column(p.name)!r}",
                field=p.name,
            )
    return out


def coded_from_table(space: ParameterSpace, df: pd.DataFrame) -> np.ndarray:
    """(runs, k) coded levels of the parameters of a design table."""
    return space.to_coded(physical_from_table(space, df))


def dummies_from_table(df: pd.DataFrame) -> np.ndarray:
    """(runs, n_dummies) coded levels of the ``coded_dummy_k`` columns, in column order."""
    cols = [c for c in df.columns if str(c).startswith("coded_dummy_")]
    return df[cols].to_numpy(dtype=float) if cols else np.empty((len(df), 0))
