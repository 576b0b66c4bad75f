"""The paper's dosing-wheel analyses (section 3), as pure functions over arrays and DataFrames,
plus a driver that reads a run directory and writes one CSV (units in the column names) and one
PNG per analysis.

1. Mass per dose unit (Figure 7): a body is in bin k when its centre lies in pocket k, the
   pockets turning with the wheel (``calib.rigs.dosing.geometry.pocket_index``); bins are
   numbered 1 (lowest) to n (highest) by the pockets' heights at the start of discharge.  The paper
   does not define its "reduction rate"; both figures here are signed like its Figure 7 (negative:
   the bin lost mass).  The *reduction rate* of a bin is its change over its first pass across
   the outlet, (m_after - m_before) / m_before x 100 %: how much of its dose a unit delivers,
   independent of how long the run is.  The *net change* is the same between the first and the
   last frame; it can be positive, because a pocket that has emptied refills under the hopper.
2. Mass flow rate through the outlet (Figure 8): the time derivative of the mass counted by
   ``fix massflow/mesh``; its peakiness is the coefficient of variation (std / mean) of the
   rate over the discharge.
3. Floor coverage (Figure 9): the area of the cells of a square grid (cell = one particle
   diameter by default) that hold the centre of at least one body deposited on the floor, and
   the map of the particle-floor contacts.
4. Compressive force per mass (Figure 13): the wheel's height split into equal horizontal
   layers; per layer, the sum of the compressive normal force magnitudes of the particle-particle
   contacts whose midpoint lies in the layer, divided by the mass of the bodies whose centres lie
   in it, both within the housing's width in x; averaged over the frames where the layer holds
   mass.

Frames may be empty and bodies may leave (sink) between frames: every function takes one
frame's arrays as they are.  For bi-spheres (``mol`` column) each sphere carries the body's
mass, so a body's mass is counted once and its centre is the mean of its spheres.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from ...fields.dumps import iter_dump
from .geometry import DosingGeometry, bin_order, pocket_index

FLOOR_MESH_ID = 3  # position of the floor in the deck's fix wall/gran mesh list

# --- bodies --------------------------------------------------------------------------------


RAW = "dosing_raw.txt"


def read_raw(path: Path) -> pd.DataFrame:
    """The deck's time series (``dosing_raw.txt``: a header line of column names, then rows).  A
    last line without its newline, one a killed run did not finish, is left out; a file without
    a finished header line has no columns."""
    text = Path(path).read_text()
    text = text[: text.rfind("\n") + 1]
    header = text.partition("\n")[0].lstrip("#").split()
    if not header:
        return pd.DataFrame()
    return pd.read_csv(io.StringIO(text), sep=r"\s+", comment="#", names=header, header=None)


def bodies(data: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-body id, centre (x, y, z) and mass of one frame (``mol`` groups the spheres)."""
    x = np.asarray(data.get("x", np.empty(0)), dtype=float)
    if len(x) == 0:
        e = np.empty(0)
        return {"id": np.empty(0, dtype=np.int64), "x": e, "y": e, "z": e, "mass": e}
    y = np.asarray(data["y"], dtype=float)
    z = np.asarray(data["z"], dtype=float)
    mass = np.asarray(data["mass"], dtype=float)
    if "mol" not in data:
        ids = np.asarray(data.get("id", np.arange(len(x))), dtype=np.int64)
        return {"id": ids, "x": x, "y": y, "z": z, "mass": mass}
    mol = np.asarray(data["mol"], dtype=np.int64)
    ids, inverse, counts = np.unique(mol, return_inverse=True, return_counts=True)
    n = len(ids)

    def mean(v: np.ndarray) -> np.ndarray:
        return np.bincount(inverse, weights=v, minlength=n) / counts

    body_mass = np.zeros(n)
    body_mass[inverse] = mass  # each sphere carries the body's mass
    return {"id": ids, "x": mean(x), "y": mean(y), "z": mean(z), "mass": body_mass}


def discharge_angle(
    step: np.ndarray | int, start_step: int, dt: float, period: float
) -> np.ndarray:
    """Angle (rad) the wheel has turned since the start of discharge."""
    return 2 * math.pi * (np.asarray(step, dtype=float) - start_step) * dt / period


# --- 1. mass per dose unit -----------------------------------------------------------------


def bin_mass(b: Mapping[str, np.ndarray], angle: float, g: DosingGeometry) -> np.ndarray:
    """Mass (kg) in each bin 1..n (index 0 = Bin 1) of one frame's bodies."""
    out = np.zeros(g.n_pockets)
    if len(b["mass"]) == 0:
        return out
    k = pocket_index(b["x"], b["z"], angle, g)
    inside = k >= 0
    bins = bin_order(g)[k[inside]] - 1
    np.add.at(out, bins, b["mass"][inside])
    return out


def bin_mass_series(
    frames: Iterable[tuple[float, float, Mapping[str, np.ndarray]]], g: DosingGeometry
) -> pd.DataFrame:
    """``(time_s, angle_rad, bodies)`` per frame -> time_s, angle_deg, bin_k_mass_g columns."""
    rows = []
    for t, angle, b in frames:
        m = bin_mass(b, angle, g)
        rows.append([t, math.degrees(angle), *(m * 1e3)])
    cols = ["time_s", "angle_deg", *[f"bin_{k + 1}_mass_g" for k in range(g.n_pockets)]]
    return pd.DataFrame(rows, columns=cols)


def discharge_window_deg(g: DosingGeometry) -> np.ndarray:
    """Per bin (index 0 = Bin 1): the wheel angles (deg) at which the pocket's leading edge
    reaches the outlet opening and its trailing edge leaves it, on its first pass."""
    half_p, half_o = 0.5 * g.pocket_angle_deg, 0.5 * g.opening_angle_deg
    out = np.zeros((g.n_pockets, 2))
    for k, c in enumerate(g.pocket_centres_deg()):
        enter = (270.0 - half_o - half_p - c) % 360.0
        out[bin_order(g)[k] - 1] = (enter, enter + g.opening_angle_deg + g.pocket_angle_deg)
    return out


def reduction_rates(series: pd.DataFrame, g: DosingGeometry | None = None) -> pd.DataFrame:
    """Per bin: mass at the first and the last frame (g) and the net change (%), and with the
    geometry the reduction rate over the bin's first pass across the outlet: m before = mass when
    its leading edge reaches the opening, m after = when its trailing edge leaves it (linear in the
    frames' angles; NaN when the run ends before the pass is over).  Both are signed: negative
    when the bin loses mass; NaN for a bin that was empty before.
    """
    cols = [c for c in series.columns if c.startswith("bin_")]
    windows = discharge_window_deg(g) if g is not None else None
    ang = series["angle_deg"].to_numpy() if len(series) else np.empty(0)
    rows = []
    for i, c in enumerate(cols):
        start = float(series[c].iloc[0]) if len(series) else math.nan
        end = float(series[c].iloc[-1]) if len(series) else math.nan
        row = {
            "bin": int(c.split("_")[1]),
            "mass_start_g": start,
            "mass_end_g": end,
            "net_change_pct": _change_pct(start, end),
        }
        if windows is not None:
            a0, a1 = windows[i]
            if len(ang) and ang[0] <= a0 and ang[-1] >= a1:
                before = float(np.interp(a0, ang, series[c]))
                after = float(np.interp(a1, ang, series[c]))
            else:
                before = after = math.nan
            row.update(
                {
                    "pass_start_deg": a0,
                    "pass_end_deg": a1,
                    "mass_before_pass_g": before,
                    "mass_after_pass_g": after,
                    "reduction_rate_pct": _change_pct(before, after),
                }
            )
        rows.append(row)
    return pd.DataFrame(rows)


def _change_pct(before: float, after: float) -> float:
    return (after - before) / before * 100 if before > 0 else math.nan


# --- 2. mass flow --------------------------------------------------------------------------


def flow_rate(time_s: np.ndarray, outlet_mass_kg: np.ndarray) -> pd.DataFrame:
    """Outlet mass (g) and its rate (g/s) between consecutive samples, at the interval ends."""
    t = np.asarray(time_s, dtype=float)
    m = np.asarray(outlet_mass_kg, dtype=float)
    if len(t) < 2:
        return pd.DataFrame({"time_s": t[:0], "outlet_mass_g": m[:0], "flow_rate_g_s": m[:0]})
    rate = np.diff(m) / np.diff(t)
    return pd.DataFrame(
        {"time_s": t[1:], "outlet_mass_g": m[1:] * 1e3, "flow_rate_g_s": rate * 1e3}
    )


def outlet_flow(raw: pd.DataFrame, output_interval: float) -> pd.DataFrame:
    """The outlet's mass and flow rate of a run's raw samples (``read_raw``): the first sample
    closes the first output interval, from an empty outlet, so every interval of the run counts
    (the run's summary and ``calib dosing analyse`` both use it)."""
    if not len(raw):
        return flow_rate(np.empty(0), np.empty(0))
    t0 = raw["time_s"].iloc[0] - output_interval
    return flow_rate(np.r_[t0, raw["time_s"]] - t0, np.r_[0.0, raw["outlet_mass_kg"]])


def peakiness(rate: np.ndarray) -> float:
    """Coefficient of variation std/mean of the flow rate (NaN when nothing flowed)."""
    r = np.asarray(rate, dtype=float)
    if len(r) == 0 or not np.mean(r) > 0:
        return math.nan
    return float(np.std(r) / np.mean(r))


# --- 3. floor coverage ---------------------------------------------------------------------


def on_floor(
    b: Mapping[str, np.ndarray], g: DosingGeometry, bounding_radius: float, amplitude: float = 0.0
) -> np.ndarray:
    """Mask of the bodies lying on the floor (centre within a few radii above it, over it)."""
    z0 = g.floor_z
    return (
        (b["z"] > z0 - amplitude - bounding_radius)
        & (b["z"] < z0 + amplitude + 6 * bounding_radius)
        & (np.abs(b["x"]) <= 0.5 * g.floor_x)
        & (np.abs(b["y"]) <= 0.5 * g.floor_y)
    )


def covered_area(
    x: np.ndarray, y: np.ndarray, cell: float, half_x: float, half_y: float
) -> tuple[float, np.ndarray]:
    """Area (m2) of the grid cells of size ``cell`` over [-half_x, half_x] x [-half_y, half_y]
    holding at least one point, and the grid of point counts (rows y, columns x)."""
    nx = max(1, int(math.ceil(2 * half_x / cell)))
    ny = max(1, int(math.ceil(2 * half_y / cell)))
    grid = np.zeros((ny, nx), dtype=np.int64)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = (np.abs(x) <= half_x) & (np.abs(y) <= half_y)
    if keep.any():
        ix = np.minimum(((x[keep] + half_x) / cell).astype(int), nx - 1)
        iy = np.minimum(((y[keep] + half_y) / cell).astype(int), ny - 1)
        np.add.at(grid, (iy, ix), 1)
    return float(np.count_nonzero(grid)) * cell * cell, grid


# --- 4. compressive force per mass in layers -----------------------------------------------


def compressive_normal_force(xi: np.ndarray, xj: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Magnitude (N) of the compressive part of each contact's normal force; ``f`` acts on i,
    so a push has f . (xj - xi) < 0.  Tensile (cohesive) contacts give 0."""
    if len(f) == 0:
        return np.empty(0)
    n = xj - xi
    d = np.linalg.norm(n, axis=1)
    d[d == 0] = np.inf
    fn = np.einsum("ij,ij->i", f, n) / d
    return np.maximum(-fn, 0.0)


def layer_force_mass(
    mid: np.ndarray, fc: np.ndarray, b: Mapping[str, np.ndarray], z_edges: np.ndarray, half_x: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per layer: summed compressive force (N) of contacts with midpoint ``mid`` in it, and the
    mass (kg) of the bodies with centre in it, all with |x| <= half_x."""
    nl = len(z_edges) - 1
    force = np.zeros(nl)
    mass = np.zeros(nl)
    if len(fc):
        sel = np.abs(mid[:, 0]) <= half_x
        k = np.searchsorted(z_edges, mid[sel, 2], side="right") - 1
        ok = (k >= 0) & (k < nl)
        np.add.at(force, k[ok], fc[sel][ok])
    if len(b["mass"]):
        sel = np.abs(b["x"]) <= half_x
        k = np.searchsorted(z_edges, b["z"][sel], side="right") - 1
        ok = (k >= 0) & (k < nl)
        np.add.at(mass, k[ok], b["mass"][sel][ok])
    return force, mass


def layer_profile(
    per_frame: list[tuple[np.ndarray, np.ndarray]], z_edges: np.ndarray
) -> pd.DataFrame:
    """Time average over frames of force/mass per layer (frames where the layer holds mass)."""
    nl = len(z_edges) - 1
    ratios = [[] for _ in range(nl)]
    forces = np.zeros(nl)
    masses = np.zeros(nl)
    for force, mass in per_frame:
        forces += force
        masses += mass
        for k in range(nl):
            if mass[k] > 0:
                ratios[k].append(force[k] / mass[k])
    n = max(1, len(per_frame))
    return pd.DataFrame(
        {
            "layer": [f"H{k + 1}" for k in range(nl)],
            "z_low_mm": z_edges[:-1] * 1e3,
            "z_high_mm": z_edges[1:] * 1e3,
            "mean_force_N": forces / n,
            "mean_mass_g": masses / n * 1e3,
            "force_per_mass_N_kg": [float(np.mean(r)) if r else math.nan for r in ratios],
        }
    )


# --- driver --------------------------------------------------------------------------------

PP_COLUMNS = [f"c_cpp[{k}]" for k in (1, 2, 3, 4, 5, 6, 10, 11, 12)]
PW_COLUMNS = [f"c_cpw[{k}]" for k in (1, 2, 3, 7, 10, 11, 12)]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def analyse_directory(
    run_dir: Path, plan, start_step: int, out: Path, *, n_layers: int = 4
) -> dict:
    """Read the dumps of ``run_dir`` and write the four analyses into ``out``; return a summary."""
    run_dir, out = Path(run_dir), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    g: DosingGeometry = plan.geometry
    dt = plan.timestep["timestep_s"]
    summary: dict = {}
    plt = _plt()

    # particles: bins, floor bodies
    frames = []
    last_bodies = None
    path = run_dir / "particles.dump"
    if path.is_file():
        for fr in iter_dump(path):
            b = bodies(fr.data)
            angle = float(discharge_angle(fr.timestep, start_step, dt, plan.period))
            frames.append(((fr.timestep - start_step) * dt, angle, b))
            last_bodies = b
    final = run_dir / "final.dump"
    if final.is_file():
        for fr in iter_dump(final):
            last_bodies = bodies(fr.data)
    series = bin_mass_series(frames, g)
    series.to_csv(out / "bin_mass.csv", index=False, float_format="%.9g")
    red = reduction_rates(series, g)
    red.to_csv(out / "bin_reduction.csv", index=False, float_format="%.9g")
    fig, ax = plt.subplots(figsize=(6, 4))
    for c in series.columns[2:]:
        ax.plot(
            series["time_s"], series[c], label=c.replace("_mass_g", "").replace("_", " ").title()
        )
    ax.set_xlabel("time since start of discharge (s)")
    ax.set_ylabel("mass in dose unit (g)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "bin_mass.png", dpi=110)
    plt.close(fig)
    summary["bin_reduction_rate_pct"] = {
        f"bin_{int(r.bin)}": r.reduction_rate_pct for r in red.itertuples()
    }
    summary["bin_net_change_pct"] = {
        f"bin_{int(r.bin)}": r.net_change_pct for r in red.itertuples()
    }
    summary["bin_mass_start_g"] = {f"bin_{int(r.bin)}": r.mass_start_g for r in red.itertuples()}

    # flow
    raw_path = run_dir / RAW
    flow = flow_rate(np.empty(0), np.empty(0))
    if raw_path.is_file():
        flow = outlet_flow(read_raw(raw_path), plan.preset.output_interval)
    flow.to_csv(out / "flow_rate.csv", index=False, float_format="%.9g")
    summary["mass_out_g"] = float(flow["outlet_mass_g"].iloc[-1]) if len(flow) else 0.0
    summary["mean_flow_rate_g_s"] = float(flow["flow_rate_g_s"].mean()) if len(flow) else math.nan
    summary["flow_peakiness_cv"] = peakiness(flow["flow_rate_g_s"].to_numpy())
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(flow["time_s"], flow["flow_rate_g_s"])
    ax.set_xlabel("time since start of discharge (s)")
    ax.set_ylabel("mass flow rate (g/s)")
    fig.tight_layout()
    fig.savefig(out / "flow_rate.png", dpi=110)
    plt.close(fig)

    # floor coverage and contact map
    cell = 2 * plan.bounding_radius
    if last_bodies is None:
        last_bodies = bodies({})
    mask = on_floor(last_bodies, g, plan.bounding_radius, plan.settings.vibration_amplitude)
    area, grid = covered_area(
        last_bodies["x"][mask], last_bodies["y"][mask], cell, 0.5 * g.floor_x, 0.5 * g.floor_y
    )
    pd.DataFrame(grid).to_csv(
        out / "floor_grid_counts.csv", index=False, header=[f"x{k}" for k in range(grid.shape[1])]
    )
    pd.DataFrame(
        [
            {
                "cell_mm": cell * 1e3,
                "covered_area_mm2": area * 1e6,
                "bodies_on_floor": int(mask.sum()),
                "mass_on_floor_g": float(last_bodies["mass"][mask].sum()) * 1e3,
            }
        ]
    ).to_csv(out / "floor_coverage.csv", index=False, float_format="%.9g")
    summary["floor_covered_area_mm2"] = area * 1e6
    summary["bodies_on_floor"] = int(mask.sum())
    wall = None
    pw = run_dir / "contacts_pw.dump"
    if pw.is_file():
        for fr in iter_dump(pw, columns=PW_COLUMNS):
            wall = fr
    fig, ax = plt.subplots(figsize=(6, 5))
    if wall is not None and len(wall):
        sel = wall["c_cpw[7]"] == FLOOR_MESH_ID
        p = wall.stack(PW_COLUMNS[:3])[sel]
        fmag = np.linalg.norm(wall.stack(PW_COLUMNS[4:])[sel], axis=1)
        sc = ax.scatter(p[:, 0] * 1e3, p[:, 1] * 1e3, c=fmag * 1e3, s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="contact force (mN)")
        pd.DataFrame({"x_mm": p[:, 0] * 1e3, "y_mm": p[:, 1] * 1e3, "force_mN": fmag * 1e3}).to_csv(
            out / "floor_contacts.csv", index=False, float_format="%.9g"
        )
        summary["floor_contacts"] = int(sel.sum())
    ax.set_xlim(-0.5e3 * g.floor_x, 0.5e3 * g.floor_x)
    ax.set_ylim(-0.5e3 * g.floor_y, 0.5e3 * g.floor_y)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"particle-floor contacts; covered {area * 1e6:.0f} mm2")
    fig.tight_layout()
    fig.savefig(out / "floor_contacts.png", dpi=110)
    plt.close(fig)

    # layers
    z_edges = np.linspace(-g.housing_radius, g.housing_radius, n_layers + 1)
    per_frame = []
    pp = run_dir / "contacts_pp.dump"
    by_step = {int(round(t / dt)) + start_step: b for t, _, b in frames}
    if pp.is_file():
        for fr in iter_dump(pp, columns=PP_COLUMNS):
            b = by_step.get(fr.timestep)
            if b is None:
                continue
            if len(fr):
                xi, xj = fr.stack(PP_COLUMNS[0:3]), fr.stack(PP_COLUMNS[3:6])
                fc = compressive_normal_force(xi, xj, fr.stack(PP_COLUMNS[6:9]))
                mid = 0.5 * (xi + xj)
            else:
                mid, fc = np.empty((0, 3)), np.empty(0)
            per_frame.append(layer_force_mass(mid, fc, b, z_edges, g.housing_radius))
    prof = layer_profile(per_frame, z_edges)
    prof.to_csv(out / "layer_force.csv", index=False, float_format="%.9g")
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(prof["force_per_mass_N_kg"], 0.5 * (prof["z_low_mm"] + prof["z_high_mm"]), "o-")
    ax.set_xlabel("compressive force / mass (N/kg)")
    ax.set_ylabel("layer height (mm, wheel axis at 0)")
    fig.tight_layout()
    fig.savefig(out / "layer_force.png", dpi=110)
    plt.close(fig)
    summary["layer_force_per_mass_N_kg"] = dict(
        zip(prof["layer"], prof["force_per_mass_N_kg"], strict=True)
    )
    summary["frames"] = len(frames)
    return summary


def compare(
    run_a: Path,
    run_b: Path,
    sa: dict,
    sb: dict,
    out: Path,
    labels: tuple[str | None, str | None] = (None, None),
) -> pd.DataFrame:
    """Side-by-side table of two summaries (flattened) and overlaid plots of their CSVs.

    ``labels`` name the two powders in the table's columns and the plots' legends (a missing one:
    the run directory's name)."""

    def flat(d: dict, prefix: str = "") -> dict:
        o = {}
        for k, v in d.items():
            if isinstance(v, dict):
                o.update(flat(v, f"{prefix}{k}."))
            else:
                o[f"{prefix}{k}"] = v
        return o

    la, lb = (label or Path(run).name for label, run in zip(labels, (run_a, run_b), strict=True))
    if la == lb:
        la, lb = f"{la} (a)", f"{lb} (b)"
    fa, fb = flat(sa), flat(sb)
    keys = list(dict.fromkeys([*fa, *fb]))
    table = pd.DataFrame(
        {"metric": keys, la: [fa.get(k) for k in keys], lb: [fb.get(k) for k in keys]}
    )
    table.to_csv(out / "compare.csv", index=False)
    plt = _plt()
    for name, x, ys, xlabel, ylabel in (
        ("flow_rate", "time_s", ["flow_rate_g_s"], "time (s)", "outlet mass flow rate (g/s)"),
        ("bin_mass", "time_s", None, "time (s)", "mass in the dose-unit bin (g)"),
    ):
        fig, ax = plt.subplots(figsize=(6, 4))
        for run, label, style in ((run_a, la, "-"), (run_b, lb, "--")):
            df = pd.read_csv(Path(run) / "analysis" / f"{name}.csv")
            for c in ys or [c for c in df.columns if c.startswith("bin_")]:
                ax.plot(df[x], df[c], style, label=f"{label}: {c}" if ys is None else label)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(out / f"compare_{name}.png", dpi=110)
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 4))
    for run, label, style in ((run_a, la, "o-"), (run_b, lb, "s--")):
        df = pd.read_csv(Path(run) / "analysis" / "layer_force.csv")
        ax.plot(
            df["force_per_mass_N_kg"], 0.5 * (df["z_low_mm"] + df["z_high_mm"]), style, label=label
        )
    ax.set_xlabel("compressive force / mass (N/kg)")
    ax.set_ylabel("layer height (mm)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "compare_layer_force.png", dpi=110)
    plt.close(fig)
    return table
