"""Writers for coarse-grained fields: HDF5 (h5py), VTK rectilinear grids (``.vtr``) and PNG slices.

HDF5 layout (all SI)::

    grid/x, grid/y, grid/z          cell centres (m); attrs lower, upper, spacing (m), shape
    timestep                        (n_frames,) int64, the LIGGGHTS timestep of each frame
    fields/<name>                   (n_frames, nx, ny, nz[, 3[, 3]]) float32, attr ``units``
    fields_mean/<name>              (nx, ny, nz[, 3[, 3]]) time average (only with averaging),
                                    attrs ``units``, ``n_frames``, ``timestep_first``,
                                    ``timestep_last``
    /                               attrs: kernel, width_m, cutoff_widths, width_factor, ...

The fields are stored as float32 (seven significant digits: more than a kernel average of a few
hundred particles resolves), gzip-compressed and byte-shuffled in chunks of one frame, so that the
empty cells around a powder cost almost nothing.

Vectors are ``(..., 3)`` (x, y, z), tensors ``(..., 3, 3)`` with ``[..., i, j] = sigma_ij``.  The
velocity is NaN where there is no mass (HDF5 and VTK keep the NaN; the PNG shows it blank).

The ``.vtr`` files are VTK XML rectilinear grids whose points are the cell centres (fields as point
data, tensors as 9 components in row-major order), inline base64 binary little-endian float64,
written with numpy only; ParaView opens them directly.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from pathlib import Path

import h5py
import numpy as np

from .coarse_grain import FIELD_UNITS, Grid

#: how the fields are stored (see the module docstring)
DTYPE = "f4"
COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


class FieldsH5:
    """Streaming HDF5 writer: frames are appended one at a time along the leading axis."""

    def __init__(self, path: Path, grid: Grid, attrs: Mapping[str, object] | None = None):
        self.file = h5py.File(path, "w")
        self.grid = grid
        g = self.file.create_group("grid")
        for axis, name in enumerate("xyz"):
            ds = g.create_dataset(name, data=grid.centres(axis))
            ds.attrs["units"] = "m"
        g.attrs["lower"] = grid.lower
        g.attrs["upper"] = grid.upper
        g.attrs["spacing"] = grid.spacing
        g.attrs["shape"] = np.asarray(grid.shape)
        for key, value in (attrs or {}).items():
            self.file.attrs[key] = value
        self.timestep = self.file.create_dataset(
            "timestep", shape=(0,), maxshape=(None,), dtype="i8"
        )
        self.fields = self.file.create_group("fields")
        self.n_frames = 0

    def append(self, timestep: int, fields: Mapping[str, np.ndarray]) -> None:
        k = self.n_frames
        self.timestep.resize((k + 1,))
        self.timestep[k] = timestep
        for name, value in fields.items():
            if name not in self.fields:
                ds = self.fields.create_dataset(
                    name,
                    shape=(0, *value.shape),
                    maxshape=(None, *value.shape),
                    chunks=(1, *value.shape),
                    dtype=DTYPE,
                    **COMPRESSION,
                )
                ds.attrs["units"] = FIELD_UNITS.get(name, "")
            ds = self.fields[name]
            ds.resize((k + 1, *value.shape))
            ds[k] = value
        self.n_frames += 1

    def write_mean(self, fields: Mapping[str, np.ndarray], timesteps: list[int]) -> None:
        group = self.file.require_group("fields_mean")
        for name, value in fields.items():
            ds = group.create_dataset(name, data=value, dtype=DTYPE, **COMPRESSION)
            ds.attrs["units"] = FIELD_UNITS.get(name, "")
            ds.attrs["n_frames"] = len(timesteps)
            ds.attrs["timestep_first"] = timesteps[0]
            ds.attrs["timestep_last"] = timesteps[-1]

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> FieldsH5:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _b64(array: np.ndarray) -> str:
    data = np.ascontiguousarray(array, dtype="<f8").tobytes()
    header = np.array([len(data)], dtype="<u8").tobytes()
    return (base64.b64encode(header) + base64.b64encode(data)).decode("ascii")


def _vtk_order(value: np.ndarray, shape: tuple[int, int, int]) -> tuple[np.ndarray, int]:
    """Flatten a field with x fastest (VTK point order) to (n_points, n_components)."""
    n_comp = int(np.prod(value.shape[3:], dtype=np.int64)) if value.ndim > 3 else 1
    flat = value.reshape(*shape, n_comp)
    return np.transpose(flat, (2, 1, 0, 3)).reshape(-1, n_comp), n_comp


def write_vtr(path: Path, grid: Grid, fields: Mapping[str, np.ndarray]) -> Path:
    """Write ``fields`` on ``grid`` as a VTK XML RectilinearGrid file (points at cell centres)."""
    nx, ny, nz = grid.shape
    extent = f"0 {nx - 1} 0 {ny - 1} 0 {nz - 1}"
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="RectilinearGrid" version="1.0" '
        'byte_order="LittleEndian" header_type="UInt64">',
        f'  <RectilinearGrid WholeExtent="{extent}">',
        f'    <Piece Extent="{extent}">',
        "      <PointData>",
    ]
    for name, value in fields.items():
        flat, n_comp = _vtk_order(np.asarray(value, dtype=np.float64), grid.shape)
        lines.append(
            f'        <DataArray type="Float64" Name="{name}" NumberOfComponents="{n_comp}" '
            f'format="binary">{_b64(flat)}</DataArray>'
        )
    lines += ["      </PointData>", "      <Coordinates>"]
    for axis, name in enumerate("xyz"):
        lines.append(
            f'        <DataArray type="Float64" Name="{name}" NumberOfComponents="1" '
            f'format="binary">{_b64(grid.centres(axis))}</DataArray>'
        )
    lines += ["      </Coordinates>", "    </Piece>", "  </RectilinearGrid>", "</VTKFile>", ""]
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines), encoding="ascii")
    tmp.replace(path)
    return path


def read_vtr_array(path: Path, name: str) -> np.ndarray:
    """Decode one DataArray of a file written by ``write_vtr`` (flat, VTK order); for tests."""
    text = Path(path).read_text(encoding="ascii")
    start = text.index(f'Name="{name}"')
    body = text[text.index(">", start) + 1 : text.index("</DataArray>", start)]
    raw = base64.b64decode(body[:12])
    n_bytes = int(np.frombuffer(raw, dtype="<u8")[0])
    return np.frombuffer(base64.b64decode(body[12:]), dtype="<f8", count=n_bytes // 8)


def plot_slices(
    out_dir: Path, grid: Grid, fields: Mapping[str, np.ndarray], *, label: str = "", axis: int = 1
) -> list[Path]:
    """PNG mid-plane slices (normal to ``axis``, y by default): |V| with quiver, pressure, |p|.

    As the paper's Figures 10-12: velocity magnitude (m/s) with in-plane arrows, hydrostatic
    pressure (Pa, compression positive) and momentum density magnitude (kg/(m2 s)).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    in_plane = [a for a in range(3) if a != axis]
    mid = grid.shape[axis] // 2
    coord = grid.centres(axis)[mid]

    def cut(value: np.ndarray) -> np.ndarray:
        return np.take(value, mid, axis=axis).T  # rows: second in-plane axis

    u, v = (grid.centres(a) * 1e3 for a in in_plane)
    names = "xyz"
    written: list[Path] = []
    specs = []
    if "velocity" in fields:
        speed = np.linalg.norm(fields["velocity"], axis=-1)
        specs.append(("velocity_magnitude", speed, "velocity magnitude |V| (m/s)", True))
    if "pressure" in fields:
        specs.append(
            ("pressure", fields["pressure"], "hydrostatic pressure -tr(sigma)/3 (Pa)", False)
        )
    if "momentum_density" in fields:
        specs.append(
            ("momentum_density", np.linalg.norm(fields["momentum_density"], axis=-1),
             "momentum density |p| (kg/(m2 s))", False)
        )  # fmt: skip
    for name, value, title, arrows in specs:
        fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
        image = ax.pcolormesh(
            u, v, np.ma.masked_invalid(cut(value)), shading="nearest", cmap="viridis"
        )
        fig.colorbar(image, ax=ax, label=title)
        if arrows:
            vel = fields["velocity"]
            step = max(1, max(grid.shape[a] for a in in_plane) // 25)
            qu = np.nan_to_num(cut(vel[..., in_plane[0]]))[::step, ::step]
            qv = np.nan_to_num(cut(vel[..., in_plane[1]]))[::step, ::step]
            ax.quiver(u[::step], v[::step], qu, qv, color="white", pivot="mid")
        ax.set_xlabel(f"{names[in_plane[0]]} (mm)")
        ax.set_ylabel(f"{names[in_plane[1]]} (mm)")
        ax.set_aspect("equal")
        ax.set_title(f"{label} {names[axis]} = {coord * 1e3:.1f} mm".strip())
        path = out_dir / f"{name}{'_' + label if label else ''}.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    return written
