"""``calib cg``: coarse-grain LIGGGHTS dumps into continuum fields (HDF5, optional VTK and PNG).

Particle dumps (``dump custom``) need the columns ``id x y z vx vy vz radius`` and ``mass`` (or
``density``, then ``mass = density * 4/3 pi r^3``).  With a body-id column (``id_multisphere``, else
``mol``) the spheres are merged into clumps (see ``calib.fields.coarse_grain.merge_clumps``).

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

Without ``spacing`` or ``cells`` the grid spacing is the kernel width ``w`` (a Gaussian of
standard deviation ``w`` passes a wave of wavelength ``2 w``, the shortest such a grid resolves, at
0.7 % of its amplitude: a finer grid adds cells, not information), and without ``box`` the grid
covers the particles' extent over the frames read, widened by the kernel's cut-off ``cutoff * w``
and clipped to the dump's box.  ``every`` keeps one frame in ``every``.  Before anything is written
the expected size of the output (the HDF5 fields before compression, plus the VTK files) is
announced, and a size above ``max_bytes`` is refused.

The output is written to a temporary file next to ``out`` (whose directory is created) and renamed
at the end, so ``out`` is either complete or untouched.  Per-frame fields always go to
``fields/``; with ``average`` the time average of all frames read goes to ``fields_mean/`` (and to
``mean.vtr`` and the PNGs; without it the PNGs show the last frame).
"""

from __future__ import annotations

import itertools
import os
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from ..errors import CalibError
from ..runs.workspace import default_file_mode
from . import coarse_grain as cg
from .dumps import Frame, iter_dump
from .export import DTYPE, FieldsH5, plot_slices, write_vtr

#: the largest output ``calib cg`` writes unless told otherwise (bytes)
DEFAULT_MAX_BYTES = 2e9
_UNITS = {"": 1, "b": 1, "kb": 1e3, "mb": 1e6, "gb": 1e9, "tb": 1e12}


def parse_size(text: str, field: str = "--max-size") -> float:
    """``"500MB"``, ``"2 GB"``, ``"1e9"`` -> bytes (powers of 1000)."""
    number = text.strip().lower().rstrip("b").rstrip()
    unit = text.strip().lower()[len(number) :].strip()
    for suffix in ("k", "m", "g", "t"):
        if number.endswith(suffix):
            number, unit = number[:-1].strip(), suffix + "b"
    try:
        value = float(number) * _UNITS[unit]
    except (ValueError, KeyError):
        raise CalibError(
            f"not a size: {text!r} (a number of bytes, or with kB, MB, GB, TB)", field=field
        ) from None
    if not value > 0:
        raise CalibError(f"must be positive, got {text!r}", field=field)
    return value


def format_size(n: float) -> str:
    for unit, factor in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= factor:
            return f"{n / factor:.3g} {unit}"
    return f"{n:.0f} B"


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


def _frame_fields(
    grid: cg.Grid,
    frame: Frame,
    contact_frame: Frame | None,
    contact_keywords: Sequence[str] | None,
    width: float,
    cutoff: float,
    contact_mode: str,
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, int, int]:
    """One frame's fields on ``grid``, the bodies' positions and masses, the contacts used and
    the periodic ones skipped."""
    p = _particles(frame)
    positions, masses, velocities, volumes = p["pos"], p["mass"], p["vel"], p["volume"]
    if p["body"] is not None:
        clumps = cg.merge_clumps(p["body"], positions, masses, velocities, volumes)
        p["clumps"] = clumps
        positions, masses, velocities, volumes = (
            clumps.positions, clumps.masses, clumps.velocities, clumps.volumes
        )  # fmt: skip
    contact_data, n_periodic = None, 0
    if contact_frame is not None:
        contact_data, n_periodic = _contacts(contact_frame, contact_keywords, p)
    fields = cg.coarse_grain_frame(
        grid, positions, masses, velocities, p["radius"], width, cutoff,
        contacts=contact_data, contact_mode=contact_mode, volumes=volumes,
    )  # fmt: skip
    n_contacts = 0 if contact_data is None else len(contact_data)
    return fields, positions, masses, n_contacts, n_periodic


def _scan(dumps: list[Path], every: int) -> tuple[int, np.ndarray]:
    """The number of frames kept (one in ``every``) and the particles' extent over them
    ((3, 2), m): a first pass over the dumps, reading the positions only."""
    n, lo, hi = 0, np.full(3, np.inf), np.full(3, -np.inf)
    for frame in itertools.islice(iter_dump(dumps, columns=["x", "y", "z"]), 0, None, every):
        n += 1
        if len(frame):
            pos = frame.stack(["x", "y", "z"])
            lo, hi = np.minimum(lo, pos.min(axis=0)), np.maximum(hi, pos.max(axis=0))
    if not np.all(np.isfinite(lo)):
        raise CalibError("no particle in the dumps", path=dumps[0])
    return n, np.column_stack([lo, hi])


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
    every: int = 1,
    max_bytes: float | None = DEFAULT_MAX_BYTES,
    announce: Callable[[str], None] | None = None,
) -> dict:
    """Coarse-grain the frames of ``dumps`` (and ``contacts``) onto a grid; write ``out``
    atomically.

    ``spacing`` in metres or ``cells`` (nx, ny, nz), neither for a spacing of the kernel width;
    ``box`` ((3, 2), m) defaults to the particles' extent (see the module docstring).  Kernel width
    ``w = width_factor * mean radius`` of the first frame, cut at ``cutoff * w``.  ``every``: one
    frame in ``every``.  ``announce`` is given the line with the expected output size before
    anything is written; above ``max_bytes`` (None: no limit) nothing is.  Returns a summary
    (frames, grid, width, mass in the grid, particles outside, expected bytes ...).
    """
    if not dumps:
        raise CalibError("no particle dump given", field="dumps")
    if spacing is not None and cells is not None:
        raise CalibError("give at most one of spacing or cells", field="spacing")
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise CalibError(f"must be a positive integer, got {every!r}", field="every")
    out = Path(out)
    particle_frames = iter_dump(dumps)
    contact_frames = iter_dump(contacts) if contacts else None
    pairs = itertools.islice(_paired(particle_frames, contact_frames), 0, None, every)
    first = next(pairs, None)
    if first is None:
        raise CalibError("no complete frame in the particle dumps", path=dumps[0])
    width = cg.kernel_width(_particles(first[0])["radius"], width_factor)
    n_frames, extent = _scan(dumps, every)
    if box is None:
        pad = cutoff * width
        box = np.column_stack(
            [
                np.maximum(extent[:, 0] - pad, first[0].box[:, 0]),
                np.minimum(extent[:, 1] + pad, first[0].box[:, 1]),
            ]
        )
    grid = cg.Grid.from_box(
        box, spacing=width if spacing is None and cells is None else spacing, cells=cells
    )
    probe = cg.Grid(grid.lower, grid.upper, (1, 1, 1))
    values = sum(
        int(np.prod(v.shape[3:], dtype=np.int64))
        for v in _frame_fields(probe, *first, contact_keywords, width, cutoff, contact_mode)[
            0
        ].values()
    )
    cells_n = int(np.prod(grid.shape, dtype=np.int64))
    h5_bytes = (n_frames + (1 if average else 0)) * cells_n * values * np.dtype(DTYPE).itemsize
    vtk_bytes = (n_frames + (1 if average else 0)) * cells_n * values * 8 * 4 / 3 if vtk_dir else 0
    expected = h5_bytes + vtk_bytes
    shape = "x".join(str(n) for n in grid.shape)
    line = (
        f"expected output: {format_size(expected)} ({n_frames} frame(s) of a {shape} grid, "
        f"spacing {' x '.join(f'{s * 1e3:.3g}' for s in grid.spacing)} mm, {values} values a "
        f"cell, {np.dtype(DTYPE).itemsize} bytes each"
        + (", VTK files included" if vtk_dir else "")
        + "; the HDF5 file is smaller, compressed)"
    )
    if announce is not None:
        announce(line)
    if max_bytes is not None and expected > max_bytes:
        raise CalibError(
            f"the output would be {format_size(expected)}, above {format_size(max_bytes)}: give a "
            "coarser --spacing-mm or --cells, --every N, or a larger --max-size",
            field="--max-size",
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    if plots_dir is not None:
        Path(plots_dir).mkdir(parents=True, exist_ok=True)
    summary: dict = {
        "out": str(out), "grid_shape": list(grid.shape), "spacing_m": grid.spacing.tolist(),
        "box_m": np.column_stack([grid.lower, grid.upper]).tolist(), "width_m": width,
        "width_factor": width_factor, "cutoff_widths": cutoff, "contact_mode": contact_mode,
        "frames": 0, "timesteps": [], "mass_total_kg": [], "mass_in_grid_kg": [],
        "particles_outside_max": 0, "contacts_used": 0, "contacts_periodic_skipped": 0,
        "vtk_files": [], "plots": [], "every": every, "expected_bytes": expected,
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
                fields, positions, masses, n_contacts, n_periodic = _frame_fields(
                    grid, frame, contact_frame, contact_keywords, width, cutoff, contact_mode
                )
                summary["contacts_used"] += n_contacts
                summary["contacts_periodic_skipped"] += n_periodic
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
