"""The plots of a calibration that are not a rig's: how each error fell run by run."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure


def plot_convergence(
    history: pd.DataFrame,
    error_tolerances: Mapping[str, tuple[str, str]],
    tolerances: Mapping[str, float],
    path: Path,
) -> Path:
    """``calibration_convergence.png``: each error against the run, its tolerance dashed."""
    fig = Figure(figsize=(6, 3.5), dpi=120)
    ax = fig.subplots()
    for col, (key, label) in error_tolerances.items():
        (line,) = ax.semilogy(history["run"], history[col].clip(lower=1e-4), "o-", label=label)
        ax.axhline(tolerances[key], color=line.get_color(), ls="--", lw=0.8)
    ax.set_xlabel("run")
    ax.set_ylabel("error (fraction; dashed: tolerance)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)
