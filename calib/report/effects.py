"""Tables and plots of a study.

Figures are built on ``matplotlib.figure.Figure`` with the Agg canvas, never through pyplot,
so nothing global changes (a notebook keeps its backend) and no figure is left open.  A saved PNG
is exactly ``figsize * DPI`` pixels.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..doe.designs import coded_column
from ..errors import CalibError

DPI = 120
PANEL_SIZE = (4.0, 3.0)
"""Inches of one panel."""
MAX_COLUMNS = 3

SIGNIFICANT_COLOUR = "tab:red"
OTHER_COLOUR = "tab:gray"

# Column-name suffix -> readable unit; longer suffixes are tried first.
UNIT_SUFFIXES: dict[str, str] = {
    "_mJ": "mJ",
    "_J": "J",
    "_g_ml": "g/mL",
    "_g_mL": "g/mL",
    "_kg_m3": "kg/m³",
    "_mNm": "mN·m",
    "_Nm": "N·m",
    "_mN": "mN",
    "_N": "N",
    "_mm_s": "mm/s",
    "_m_s": "m/s",
    "_mm": "mm",
    "_m": "m",
    "_s": "s",
    "_J_m2": "J/m²",
    "_Pa": "Pa",
    "_MPa": "MPa",
    "_GPa": "GPa",
    "_rpm": "rpm",
    "_deg": "°",
    "_pct": "%",
}
ACRONYMS = {"bfe": "BFE", "ft4": "FT4", "dem": "DEM", "sd": "SD", "rms": "RMS"}
_AT_PERCENT = re.compile(r"^(?P<head>.+)_at_(?P<pct>\d+(?:\.\d+)?)pct$")


def _pretty_name(name: str) -> str:
    words = [ACRONYMS.get(w.lower(), w) for w in name.split("_") if w]
    if not words:
        return name
    first = words[0]
    if first not in ACRONYMS.values():
        words[0] = first[:1].upper() + first[1:]
    return " ".join(words)


def split_unit(column: str) -> tuple[str, str | None]:
    """``bfe_mJ`` -> (``bfe``, ``mJ``); (column, None) when no known unit suffix ends it."""
    for suffix in sorted(UNIT_SUFFIXES, key=len, reverse=True):
        if column.endswith(suffix) and len(column) > len(suffix):
            return column[: -len(suffix)], UNIT_SUFFIXES[suffix]
    return column, None


def label_for(column: str) -> str:
    """Axis label for a column name whose suffix is its unit.

    ``bfe_mJ`` -> ``BFE (mJ)``, ``bulk_density_g_ml`` -> ``Bulk density (g/mL)``,
    ``torque_mNm_at_10pct`` -> ``Torque at 10 % (mN·m)``, ``coded_x`` -> ``x (coded)``.
    """
    column = str(column)
    if column.startswith("coded_"):
        return f"{column[len('coded_') :]} (coded)"
    qualifier = ""
    match = _AT_PERCENT.match(column)
    if match:
        column, qualifier = match["head"], f" at {match['pct']} %"
    name, unit = split_unit(column)
    text = _pretty_name(name) + qualifier
    return f"{text} ({unit})" if unit else text


def _figure(n_panels: int) -> tuple[Figure, list]:
    ncols = max(1, min(MAX_COLUMNS, n_panels))
    nrows = max(1, -(-n_panels // ncols))
    fig = Figure(
        figsize=(PANEL_SIZE[0] * ncols, PANEL_SIZE[1] * nrows), dpi=DPI, layout="constrained"
    )
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel().tolist()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    return fig, axes[:n_panels]


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _pick(available: Sequence[str], wanted: Sequence[str] | None) -> list[str]:
    if wanted is None:
        return list(available)
    missing = [r for r in wanted if r not in available]
    if missing:
        raise CalibError(f"no such response(s) to plot: {', '.join(missing)}")
    return list(wanted)


def plot_effects_pareto(
    ranking_df: pd.DataFrame,
    path: str | os.PathLike[str],
    *,
    responses: Sequence[str] | None = None,
) -> Path:
    """``effects.png``: |effect| per parameter as horizontal bars, largest on top, one panel per
    response; significant effects coloured, the noise (standard error of an effect) dashed.

    ``ranking_df`` is the table of ``calib.doe.response.ranking``.
    """
    order = list(dict.fromkeys(ranking_df["response"]))
    chosen = _pick(order, responses)
    if not chosen:
        raise CalibError("nothing to plot: the effects table is empty")
    fig, axes = _figure(len(chosen))
    for ax, response in zip(axes, chosen, strict=True):
        rows = ranking_df[ranking_df["response"] == response].sort_values("abs_effect")
        y = np.arange(len(rows))
        colours = [SIGNIFICANT_COLOUR if s else OTHER_COLOUR for s in rows["significant"]]
        ax.barh(y, rows["abs_effect"], color=colours)
        ax.set_yticks(y, rows["parameter"].astype(str).tolist())
        noise = float(rows["noise"].iloc[0]) if len(rows) else float("nan")
        if np.isfinite(noise):
            ax.axvline(noise, color="k", linestyle="--", linewidth=1, label="noise (s.e.)")
            ax.legend(loc="lower right", fontsize="small")
        _, unit = split_unit(_AT_PERCENT.sub(r"\g<head>", response))
        ax.set_xlabel(f"|effect| ({unit})" if unit else "|effect|")
        ax.set_title(label_for(response), fontsize="medium")
    return _save(fig, path)


def main_effect_means(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``y`` at the low (< 0) and high (> 0) coded level of each column of ``x``; NaN
    responses (failed runs) are left out."""
    ok = np.isfinite(y)
    low = np.array(
        [
            np.mean(y[ok & (x[:, j] < 0)]) if np.any(ok & (x[:, j] < 0)) else np.nan
            for j in range(x.shape[1])
        ]
    )
    high = np.array(
        [
            np.mean(y[ok & (x[:, j] > 0)]) if np.any(ok & (x[:, j] > 0)) else np.nan
            for j in range(x.shape[1])
        ]
    )
    return low, high


def plot_main_effects(
    X: np.ndarray | pd.DataFrame,
    Y: np.ndarray | pd.DataFrame,
    names: Sequence[str],
    path: str | os.PathLike[str],
    *,
    response_names: Sequence[str] | None = None,
) -> Path:
    """``main_effects.png``: for each response, the mean at coded -1 and +1 of every parameter,
    joined by a line (the slope is the effect).

    ``X`` is (n, k) coded, or a design table (its ``coded_<name>`` columns are used); ``Y`` is
    (n, m), a DataFrame names the responses, else ``response_names`` does.
    """
    names = list(names)
    if isinstance(X, pd.DataFrame):
        cols = [coded_column(n) if coded_column(n) in X.columns else n for n in names]
        missing = [c for c in cols if c not in X.columns]
        if missing:
            raise CalibError(f"design table has no column(s) {', '.join(missing)}")
        x = X[cols].to_numpy(dtype=float)
    else:
        x = np.atleast_2d(np.asarray(X, dtype=float))
    if isinstance(Y, pd.DataFrame):
        labels = [str(c) for c in Y.columns]
        y = Y.to_numpy(dtype=float)
    else:
        y = np.asarray(Y, dtype=float)
        y = y[:, None] if y.ndim == 1 else y
        labels = (
            list(response_names)
            if response_names is not None
            else [f"y{i}" for i in range(y.shape[1])]
        )
    if x.shape[1] != len(names) or x.shape[0] != y.shape[0] or len(labels) != y.shape[1]:
        raise CalibError(
            f"main effects need matching shapes: X {x.shape}, {len(names)} names, Y {y.shape}, "
            f"{len(labels)} response names"
        )
    fig, axes = _figure(len(labels))
    for r, (ax, label) in enumerate(zip(axes, labels, strict=True)):
        low, high = main_effect_means(x, y[:, r])
        for j, name in enumerate(names):
            ax.plot([-1.0, 1.0], [low[j], high[j]], marker="o", label=name)
        ax.set_xticks([-1.0, 1.0], ["-1", "+1"])
        ax.set_xlabel("coded level")
        ax.set_ylabel(label_for(label))
    if axes and names:
        axes[0].legend(fontsize="x-small", ncols=2 if len(names) > 6 else 1)
    return _save(fig, path)
