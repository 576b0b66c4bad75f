"""The plots of a posterior (``calib posterior``): the corner of its samples, the predictive of each
observable against its target, and the strongest pair's compensation."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter


def log_axes(samples: pd.DataFrame, experiment) -> pd.DataFrame:
    """A log-scale parameter on a log10 axis, where its (log-uniform) prior is flat."""
    out = {}
    for p in experiment.space:
        if p.scale == "log":
            out[f"log10 {p.label}"] = np.log10(samples[p.label].to_numpy())
        else:
            out[p.label] = samples[p.label]
    return pd.DataFrame(out)


def plot_corner(samples: pd.DataFrame, path: Path) -> None:
    """``posterior_corner.png``: the samples' pairs and marginals (corner), 5, 50 and 95 %
    marked."""
    import corner
    import matplotlib

    matplotlib.use("Agg")  # corner draws through pyplot: no display wanted
    import matplotlib.pyplot as plt

    root = logging.getLogger()
    level, root.level = (
        root.level,
        logging.ERROR,
    )  # corner warns on the root logger of sparse contours
    try:
        fig = corner.corner(
            samples.to_numpy(),
            labels=list(samples.columns),
            quantiles=[0.05, 0.5, 0.95],
            plot_datapoints=False,
            show_titles=True,
            title_fmt=".3g",
            title_kwargs={"fontsize": 8},
            label_kwargs={"fontsize": 8},
        )
    finally:
        root.level = level
    fig.text(
        0.98,
        0.98,
        "posterior of the calibrated parameters\n(5 %, 50 %, 95 % dashed)",
        ha="right",
        va="top",
        fontsize=10,
    )  # the empty upper triangle
    fig.savefig(path, dpi=60 if samples.shape[1] > 4 else 90)  # a 7 x 7 corner at 90 dpi is 0.8 MB
    plt.close(fig)


def plot_predictive(predictive: pd.DataFrame, path: Path) -> None:
    """``posterior_predictive.png``: each observable's predictive median and 90 % interval over its
    target and tolerance."""
    rows = list(predictive.itertuples())
    fig = Figure(figsize=(4.2 * len(rows), 3.4), dpi=110)
    for i, r in enumerate(rows):
        ax = fig.add_subplot(1, len(rows), i + 1)
        label, unit = r.label, r.unit
        ax.errorbar(
            [0],
            [r.predictive_median],
            yerr=[
                [r.predictive_median - r.predictive_low90],
                [r.predictive_high90 - r.predictive_median],
            ],
            fmt="o",
            capsize=6,
            label="posterior predictive (median, 90 %)",
        )
        ax.axhline(r.target, color="k", ls="--", label="target")
        ax.axhspan(
            r.target * (1 - r.tolerance),
            r.target * (1 + r.tolerance),
            color="0.85",
            label="tolerance",
        )
        ax.set_xticks([])
        ax.set_ylabel(f"{label} ({unit})")
        ax.set_title(f"{label}: {r.within_tolerance:.0%} of draws within tolerance", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def plot_profile(samples: pd.DataFrame, space, pair: tuple[str, str, float], path: Path) -> None:
    """How the strongest-correlated pair compensates: the second parameter's posterior median and
    90 % band in bins of the first."""
    a, b = (space[n] for n in pair[:2])
    x, y = samples[a.label].to_numpy(), samples[b.label].to_numpy()
    log = a.scale == "log"
    edges = np.geomspace(x.min(), x.max(), 13) if log else np.linspace(x.min(), x.max(), 13)
    mids, med, lo, hi = [], [], [], []
    for left, right in zip(edges[:-1], edges[1:], strict=True):
        inside = y[(x >= left) & (x <= right)]
        if len(inside) >= 20:
            mids.append(math.sqrt(left * right) if log else 0.5 * (left + right))
            lo_, med_, hi_ = np.percentile(inside, [5, 50, 95])
            med.append(med_), lo.append(lo_), hi.append(hi_)
    fig = Figure(figsize=(5.5, 3.8), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    ax.fill_between(mids, lo, hi, alpha=0.3, label="90 % of the posterior")
    ax.plot(mids, med, "o-", label="median")
    ax.set_xlabel(a.label)
    ax.set_ylabel(b.label)
    if log:
        ax.set_xscale("log")
    if b.scale == "log":
        ax.set_yscale("log")
    for axis, p in ((ax.xaxis, a), (ax.yaxis, b)):
        if p.scale == "log":  # plain numbers at 1-2-5 of each decade, no crowded minor labels
            axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())
    ax.set_title(f"the strongest compensation: correlation {pair[2]:+.2f}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def plot_budget(widths: pd.DataFrame, identified_below: float, path: Path) -> None:
    """``posterior_budget.png``: per parameter (rows of ``widths``), its 90 % width in each case
    (columns: the width budget's cases; a ``linearised`` column is left out)."""
    cases = [c for c in widths.columns if c != "linearised"]
    fig = Figure(figsize=(7.5, 1.2 + 0.9 * len(widths)))
    ax = fig.add_subplot()
    height = 0.8 / len(cases)
    y = np.arange(len(widths))
    for i, case in enumerate(cases):
        ax.barh(y + (i - (len(cases) - 1) / 2) * height, widths[case], height, label=case)
    ax.axvline(identified_below, color="k", ls="--", lw=0.8)
    ax.axvline(0.9, color="0.5", ls=":", lw=0.8)
    ax.set_yticks(y, widths.index)
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    ax.set_xlabel("90 % interval, fraction of the parameter's range (prior: 0.9, dotted)")
    ax.set_title("What limits each band (dashed: identified below)", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
