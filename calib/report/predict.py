"""The plot of a prediction (``calib predict``): each observable's predictive distribution, the
prior predictive beside it, and the measured value where the target has one."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

DPI = 110
PANEL = (3.6, 3.4)
POSTERIOR_COLOUR = "tab:blue"
PRIOR_COLOUR = "tab:gray"


def _column(ax, x: float, values: np.ndarray, colour: str, label: str) -> None:
    """The points (jittered), their median and their 5-95 % interval at ``x``."""
    v = values[np.isfinite(values)]
    if not len(v):
        return
    jitter = np.random.default_rng(0).uniform(-0.12, 0.12, len(v))
    ax.scatter(x + jitter, v, s=12, color=colour, alpha=0.55, lw=0)
    lo, med, hi = np.percentile(v, [5, 50, 95])
    ax.errorbar(
        [x + 0.28],
        [med],
        yerr=[[med - lo], [hi - med]],
        fmt="o",
        color=colour,
        capsize=6,
        label=f"{label} (median, 90 %)",
    )


def plot_predict(
    posterior: pd.DataFrame | None,
    prior: pd.DataFrame | None,
    observables: Sequence[str],
    units: Mapping[str, str],
    measured: Mapping[str, float],
    path: Path,
    *,
    title: str = "",
) -> None:
    """``predictive.png``: one panel per observable; the prior predictive's points (grey, left)
    and the posterior predictive's (blue, right), each with its median and 90 % interval, and the
    measured value (dashed)."""
    plot_groups(
        [
            ("prior predictive", prior, PRIOR_COLOUR),
            ("posterior predictive", posterior, POSTERIOR_COLOUR),
        ],
        observables,
        units,
        measured,
        path,
        title=title,
    )


def plot_groups(
    groups: Sequence[tuple[str, pd.DataFrame | None, str]],
    observables: Sequence[str],
    units: Mapping[str, str],
    measured: Mapping[str, float],
    path: Path,
    *,
    title: str = "",
) -> None:
    """One panel per observable, one column of points per group ``(label, table, colour)`` (a
    None table is left out), each with its median and 90 % interval; the measured value dashed.
    The tick under a column is its label's first word."""
    names = list(observables)
    fig = Figure(figsize=(PANEL[0] * len(names), PANEL[1]), dpi=DPI)
    for i, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), i + 1)
        ticks, labels = [], []
        for x, (label, table, colour) in enumerate(groups):
            if table is not None and name in table:
                _column(ax, float(x), table[name].to_numpy(dtype=float), colour, label)
                ticks.append(float(x))
                labels.append(label.split()[0])
        target = measured.get(name)
        if target is not None and math.isfinite(target):
            ax.axhline(target, color="k", ls="--", label="measured")
        ax.set_xticks(ticks, labels, fontsize=7 if max(map(len, labels), default=0) > 12 else None)
        ax.set_xlim(-0.5, len(groups) - 0.4)
        unit = units.get(name, "")
        ax.set_ylabel(f"{name} ({unit})" if unit else name)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
