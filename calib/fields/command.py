"""``calib cg``: coarse-grain LIGGGHTS dumps into continuum fields (HDF5, optional VTK and PNG).

Particle dumps (``dump custom``) need the columns ``id x y z vx vy vz radius`` and ``mass`` (or
``density``, then ``mass = density * 4/3 pi r^3``).  With a body-id column (``id_multisphere``, else
``mol``) the spheres are merged into clumps (see :func:`calib.fields.coarse_grain.merge_clumps`).

Contact dumps (``dump local`` of ``compute pair/gran/local``) are matched to particle frames by
timestep.  Their columns are named ``c_ID[1] ... c_ID[n]`` by LIGGGHTS; the meaning follows the
compute's keywords in LIGGGHTS' fixed order (pos, vel, id, force, force_normal, force_tangential,
torque, contactArea, heatFlux, contactPoint).  Give ``contact_keywords`` (e.g.
``("pos", "id", "force", "contactPoint")``), or let it be inferred from n: 9 = pos force,
12 = pos id force, 15 = pos id force contactPoint.  Columns already named ``x1 y1 z1 x2 y2 z2 fx fy
fz`` (optional ``id1 id2 periodic cpx cpy cpz``) are used as they are.  Contacts flagged periodic
are skipped and counted.  Clumps need the ``id`` keyword (to find the bodies); their branch runs
from the centre of mass of body 1 through the contact point (the midpoint of the two sphere centres
if ``contactPoint`` is absent) to the centre of mass of body 2.

The output is written to a temporary file next to ``out`` and renamed at the end, so ``out`` is
either complete or untouched.  Per-frame fields always go to ``fields/``; with ``average`` the time
average of all frames read goes to ``fields_mean/`` (and to ``mean.vtr`` and the PNGs; without it
the PNGs show the last frame).
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from ..errors import CalibError
from ..runs.workspace import default_file_mode
from . import coarse_grain as cg
from .dumps import Frame, iter_dump
from .export import FieldsH5, plot_slices, write_vtr

_KEYWORD_WIDTH = {
    "pos": 6, "vel": 6, "id": 3, "force": 3, "force_normal": 3, "force_tangential": 3,
    "torque": 3, "contactArea": 1, "heatFlux": 1, "contactPoint": 3,
}  # fmt: skip
_KEYWORD_NAMES = {
    "pos": ["x1", "y1", "z1", "x2", "y2", "z2"],
    "id": ["id1", "id2", "periodic"],
    "force": ["fx", "fy", "fz"],
    "contactPoint": ["cpx", "cpy", "cpz"],
}


def contact_columns(frame: Frame, keywords: Sequence[str] | None = None) -> dict[str, str]:
    """Map canonical contact names (x1 ... fz, id1, id2, periodic, cpx ...) to the frame's
    columns."""
    names = list(frame.columns)
    if {"x1", "y1", "z1", "x2", "y2", "z2", "fx", "fy", "fz"} <= set(names):
        return {n: n for n in names}
    prefixes = {n.split("[")[0] for n in names}
    if len(prefixes) != 1 or not all(n.endswith("]") and "[" in n for n in names):
        raise CalibError(
            "contact columns must be x1 y1 z1 x2 y2 z2 fx fy fz or one compute's c_ID[1..n]",
            path=frame.path,
        )
    prefix = prefixes.pop()
    if keywords is None:
        inferred = {
            9: ["pos", "force"],
            12: ["pos", "id", "force"],
            15: ["pos", "id", "force", "contactPoint"],
        }
        if len(names) not in inferred:
            raise CalibError(
                f"cannot infer the compute pair/gran/local keywords from {len(names)} columns; "
                "give contact_keywords",
                path=frame.path,
            )
        keywords = inferred[len(names)]
    unknown = [k for k in keywords if k not in _KEYWORD_WIDTH]
    if unknown:
        raise CalibError(
            f"unsupported contact keyword {unknown[0]!r}", path=frame.path, field=unknown[0]
        )
    mapping: dict[str, str] = {}
    column = 1
    for keyword in sorted(keywords, key=list(_KEYWORD_WIDTH).index):
        for k in range(_KEYWORD_WIDTH[keyword]):
            if keyword in _KEYWORD_NAMES:
                mapping[_KEYWORD_NAMES[keyword][k]] = f"{prefix}[{column}]"
            column += 1
    if column - 1 != len(names):
        raise CalibError(
            f"keywords {list(keywords)} give {column - 1} columns, the dump has {len(names)}",
            path=frame.path,
        )
    for needed in ("x1", "fx"):
        if needed not in mapping:
            raise CalibError(
                "contact dump needs the pos and force keywords", path=frame.path, field=needed
            )
    return mapping


def _particles(frame: Frame) -> dict[str, np.ndarray]:
    for name in ("id", "x", "y", "z", "vx", "vy", "vz", "radius"):
        if name not in frame.data:
            raise CalibError(
                f"missing column {name!r} in the particle dump (timestep {frame.timestep})",
                path=frame.path,
                field=name,
            )
    radius = frame["radius"]
    volume = 4.0 / 3.0 * np.pi * radius**3
    if "mass" in frame.data:
        mass = frame["mass"]
    elif "density" in frame.data:
        mass = frame["density"] * volume
    else:
        raise CalibError(
            "missing column 'mass' (or 'density') in the particle dump",
            path=frame.path,
            field="mass",
        )
    if "density" in frame.data:
        volume = mass / frame["density"]
    body = None
    for name in ("id_multisphere", "f_id_multisphere", "mol"):
        if name in frame.data and np.any(frame[name] > 0):
            body = frame[name]
            break
    return {
        "id": frame["id"],
        "pos": frame.stack(["x", "y", "z"]), "vel": frame.stack(["vx", "vy", "vz"]),
        "radius": radius, "mass": mass, "volume": volume, "body": body,
    }  # fmt: skip


def _contacts(
    frame: Frame, keywords: Sequence[str] | None, particles: dict
) -> tuple[cg.Contacts, int]:
    cols = contact_columns(frame, keywords)
    x1 = frame.stack([cols["x1"], cols["y1"], cols["z1"]])
    x2 = frame.stack([cols["x2"], cols["y2"], cols["z2"]])
    force = frame.stack([cols["fx"], cols["fy"], cols["fz"]])
    point = frame.stack([cols["cpx"], cols["cpy"], cols["cpz"]]) if "cpx" in cols else None
    keep = np.ones(len(force), dtype=bool)
    if "periodic" in cols:
        keep &= frame[cols["periodic"]] == 0
    n_periodic = int(np.count_nonzero(~keep))
    body = particles["body"]
    if body is None:
        return cg.Contacts(
            x1[keep], x2[keep], force[keep], None if point is None else point[keep]
        ), n_periodic
    if "id1" not in cols:
        raise CalibError("clumps need the contact dump's 'id' keyword", path=frame.path, field="id")
    clumps = particles["clumps"]
    order = np.argsort(particles["id"])
    sorted_ids = particles["id"][order]

    def body_index(ids: np.ndarray) -> np.ndarray:
        ids = np.asarray(ids).astype(np.int64)
        where = np.clip(np.searchsorted(sorted_ids, ids), 0, len(sorted_ids) - 1)
        if np.any(sorted_ids[where] != ids):
            raise CalibError(
                "contact dump names particle ids absent from the particle dump "
                f"(timestep {frame.timestep})",
                path=frame.path,
            )
        return clumps.body_of_sphere[order[where]]

    b1, b2 = body_index(frame[cols["id1"]]), body_index(frame[cols["id2"]])
    keep &= b1 != b2
    if point is None:
        point = 0.5 * (x1 + x2)
    contacts = cg.Contacts(
        clumps.positions[b1[keep]],
        clumps.positions[b2[keep]],
        force[keep],
        point[keep],
        via_point=True,
    )
    return contacts, n_periodic


def _paired(
    particle_frames: Iterator[Frame], contact_frames: Iterator[Frame] | None
) -> Iterator[tuple[Frame, Frame | None]]:
    if contact_frames is None:
        for frame in particle_frames:
            yield frame, None
        return
    pending = next(contact_frames, None)
    for frame in particle_frames:
        while pending is not None and pending.timestep < frame.timestep:
            pending = next(contact_frames, None)
        if pending is not None and pending.timestep == frame.timestep:
            yield frame, pending
        else:
            warnings.warn(
                f"no contact frame at timestep {frame.timestep}; frame skipped", stacklevel=2
            )


def coarse_grain_files(
    dumps: list[Path],
    contacts: list[Path] | None = None,
    *,
    spacing: float | None = None,
    cells: tuple[int, int, int] | None = None,
    width_factor: float = 3.0,
    average: bool = False,
    out: Path,
    vtk_dir: Path | None = None,
    plots_dir: Path | None = None,
    box: Sequence[Sequence[float]] | None = None,
    progress: bool = True,
    cutoff: float = 3.0,
    contact_mode: str = "line",
    contact_keywords: Sequence[str] | None = None,
) -> dict:
    """Coarse-grain the frames of ``dumps`` (and ``contacts``) onto a grid; write ``out``
    atomically.

    ``spacing`` in metres or ``cells`` (nx, ny, nz); ``box`` ((3, 2), m) defaults to the first
    frame's box.  Kernel width ``w = width_factor * mean radius`` of the first frame, cut at
    ``cutoff * w``.  Returns a summary (frames, grid, width, mass in the grid, particles outside
    ...).
    """
    if not dumps:
        raise CalibError("no particle dump given", field="dumps")
    if (spacing is None) == (cells is None):
        raise CalibError("give exactly one of spacing or cells", field="spacing")
    out = Path(out)
    if not out.parent.exists():
        raise CalibError("output directory does not exist", path=out.parent)
    particle_frames = iter_dump(dumps)
    contact_frames = iter_dump(contacts) if contacts else None
    pairs = _paired(particle_frames, contact_frames)
    first = next(pairs, None)
    if first is None:
        raise CalibError("no complete frame in the particle dumps", path=dumps[0])
    grid = cg.Grid.from_box(first[0].box if box is None else box, spacing=spacing, cells=cells)
    width = cg.kernel_width(_particles(first[0])["radius"], width_factor)
    summary: dict = {
        "out": str(out), "grid_shape": list(grid.shape), "spacing_m": grid.spacing.tolist(),
        "box_m": np.column_stack([grid.lower, grid.upper]).tolist(), "width_m": width,
        "width_factor": width_factor, "cutoff_widths": cutoff, "contact_mode": contact_mode,
        "frames": 0, "timesteps": [], "mass_total_kg": [], "mass_in_grid_kg": [],
        "particles_outside_max": 0, "contacts_used": 0, "contacts_periodic_skipped": 0,
        "vtk_files": [], "plots": [],
    }  # fmt: skip
    if vtk_dir is not None:
        Path(vtk_dir).mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    os.chmod(tmp, default_file_mode())  # the user's umask, not mkstemp's 0600
    averager = cg.FieldAverager()
    last_fields = None
    bar = None
    try:
        if progress:
            from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

            bar = Progress(SpinnerColumn(), TextColumn("coarse graining: {task.completed} frames"),
                           TimeElapsedColumn(), transient=True)  # fmt: skip
            bar.start()
            task = bar.add_task("cg", total=None)
        attrs = {"kernel": "separable truncated Gaussian, per-particle normalised",
                 "width_m": width, "width_factor": width_factor, "cutoff_widths": cutoff,
                 "contact_mode": contact_mode,
                 "stress_sign": "tension positive; pressure = -tr(sigma)/3"}  # fmt: skip
        with FieldsH5(tmp, grid, attrs) as h5:
            pair: tuple[Frame, Frame | None] | None = first
            while pair is not None:
                frame, contact_frame = pair
                p = _particles(frame)
                positions, masses, velocities, volumes = p["pos"], p["mass"], p["vel"], p["volume"]
                if p["body"] is not None:
                    clumps = cg.merge_clumps(p["body"], positions, masses, velocities, volumes)
                    p["clumps"] = clumps
                    positions, masses, velocities, volumes = (
                        clumps.positions, clumps.masses, clumps.velocities, clumps.volumes
                    )  # fmt: skip
                contact_data = None
                if contact_frame is not None:
                    contact_data, n_periodic = _contacts(contact_frame, contact_keywords, p)
                    summary["contacts_used"] += len(contact_data)
                    summary["contacts_periodic_skipped"] += n_periodic
                fields = cg.coarse_grain_frame(
                    grid, positions, masses, velocities, p["radius"], width, cutoff,
                    contacts=contact_data, contact_mode=contact_mode, volumes=volumes,
                )  # fmt: skip
                inside = grid.inside(positions)
                summary["particles_outside_max"] = max(
                    summary["particles_outside_max"], int(np.count_nonzero(~inside)))  # fmt: skip
                summary["mass_total_kg"].append(float(masses.sum()))
                summary["mass_in_grid_kg"].append(float(fields["density"].sum() * grid.cell_volume))
                h5.append(frame.timestep, fields)
                if average:
                    averager.add(fields)
                if vtk_dir is not None:
                    path = write_vtr(
                        Path(vtk_dir) / f"fields_{frame.timestep:09d}.vtr", grid, fields
                    )
                    summary["vtk_files"].append(str(path))
                summary["frames"] += 1
                summary["timesteps"].append(frame.timestep)
                last_fields = fields
                if bar is not None:
                    bar.update(task, advance=1)
                pair = next(pairs, None)
            shown = last_fields
            label = f"t{summary['timesteps'][-1]}"
            if average:
                shown = averager.result()
                label = "mean"
                h5.write_mean(shown, summary["timesteps"])
                if vtk_dir is not None:
                    summary["vtk_files"].append(
                        str(write_vtr(Path(vtk_dir) / "fields_mean.vtr", grid, shown))
                    )
            if plots_dir is not None and shown is not None:
                summary["plots"] = [
                    str(p) for p in plot_slices(Path(plots_dir), grid, shown, label=label)
                ]
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        if bar is not None:
            bar.stop()
    return summary
