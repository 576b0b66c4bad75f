"""Fast reader for LIGGGHTS text dumps (``dump custom`` and ``dump local``), plain or gzip.

A dump is a sequence of frames::

    ITEM: TIMESTEP            <int>
    ITEM: NUMBER OF ATOMS     <n>        (``NUMBER OF ENTRIES`` for ``dump local``)
    ITEM: BOX BOUNDS ff ff ff  3 lines "lo hi" (a third tilt value on triclinic boxes is ignored)
    ITEM: ATOMS id type x ...  n rows    (``ITEM: ENTRIES c_cpgl[1] ...`` for ``dump local``)

Columns are found by the names in the ``ITEM: ATOMS`` / ``ITEM: ENTRIES`` header, never by position.
The rows of a frame are located with ``bytes.find`` (the next ``ITEM:``) and parsed in one call of
the pandas C tokenizer, which is what makes the reader fast (about 200 MB/s on one core here, see
``benchmarks/coarse_grain.py``).  All values are float64 except the integer columns in
``INTEGER_COLUMNS`` (``id``, ``type``, ``mol``, ...), which are int64.

Odd files:

* a missing file, a header that is not a LIGGGHTS dump, a frame cut short in the middle of a file,
  or a requested column absent from a frame raise ``calib.errors.CalibError`` naming the file
  (and the column);
* a truncated *last* frame (a run killed while dumping) is dropped with a ``warnings.warn`` naming
  the file, and the complete frames are returned; ``strict=True`` raises ``CalibError`` instead;
* several files are read in the order given (a restarted run); a frame whose timestep equals the
  last one already read is skipped (the restart re-dumps it), a timestep going backwards between
  files raises ``CalibError``.
"""

from __future__ import annotations

import gzip
import io
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import CalibError

INTEGER_COLUMNS = frozenset({"id", "type", "mol", "proc", "id_multisphere", "id1", "id2"})

_CHUNK_BYTES = 1 << 24


@dataclass(frozen=True)
class Frame:
    """One dump frame: ``data`` maps each column name of the header to a 1-D array of its rows."""

    timestep: int
    box: np.ndarray
    data: dict[str, np.ndarray]
    path: str = ""
    kind: str = "ATOMS"
    columns: tuple[str, ...] = field(default=())

    def __len__(self) -> int:
        for values in self.data.values():
            return len(values)
        return 0

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[name]
        except KeyError:
            raise CalibError(
                f"no column {name!r} in the frame at timestep {self.timestep} "
                f"(columns: {' '.join(self.columns)})",
                path=self.path,
                field=name,
            ) from None

    def stack(self, names: Sequence[str]) -> np.ndarray:
        """The named columns as one ``(n, len(names))`` float64 array."""
        return np.column_stack([np.asarray(self[n], dtype=np.float64) for n in names])


class _Truncated(Exception):
    """The file ended inside a frame."""


class _Reader:
    """Buffered reader over a binary stream that finds lines and frame bodies with
    ``bytes.find``."""

    def __init__(self, stream: io.BufferedIOBase):
        self.stream = stream
        self.buf = b""
        self.pos = 0
        self.eof = False

    def _fill(self, at_least: int = _CHUNK_BYTES) -> bool:
        if self.eof:
            return False
        data = self.stream.read(max(at_least, _CHUNK_BYTES))
        if not data:
            self.eof = True
            return False
        self.buf = self.buf[self.pos :] + data
        self.pos = 0
        return True

    def at_end(self) -> bool:
        while self.pos >= len(self.buf):
            if not self._fill():
                return True
        return False

    def readline(self) -> bytes:
        while True:
            end = self.buf.find(b"\n", self.pos)
            if end >= 0:
                line = self.buf[self.pos : end]
                self.pos = end + 1
                return line
            if not self._fill():
                raise _Truncated

    def body(self, expected_bytes: int) -> tuple[bytes, bool]:
        """Bytes up to the next ``ITEM:`` line (or the end of file); True if the file ended."""
        if self.buf.startswith(b"ITEM:", self.pos):
            return b"", False
        searched = 0
        while True:
            nxt = self.buf.find(b"\nITEM:", self.pos + max(searched - 6, 0))
            if nxt >= 0:
                block = self.buf[self.pos : nxt + 1]
                self.pos = nxt + 1
                return block, False
            searched = len(self.buf) - self.pos
            if not self._fill(expected_bytes - searched + 1024):
                block = self.buf[self.pos :]
                self.pos = len(self.buf)
                return block, True


def _open(path: Path) -> io.BufferedIOBase:
    try:
        raw = open(path, "rb")  # noqa: SIM115
    except FileNotFoundError:
        raise CalibError("no such dump file", path=path) from None
    except IsADirectoryError:
        raise CalibError("is a directory, not a dump file", path=path) from None
    magic = raw.read(2)
    raw.seek(0)
    if magic == b"\x1f\x8b":
        return gzip.GzipFile(fileobj=raw, mode="rb")  # type: ignore[return-value]
    return raw  # type: ignore[return-value]


def _parse_rows(
    block: bytes, names: list[str], wanted: list[str], n_rows: int, path: Path, timestep: int
) -> dict[str, np.ndarray]:
    if n_rows == 0:
        return {
            c: np.empty(0, dtype=np.int64 if c in INTEGER_COLUMNS else np.float64) for c in wanted
        }
    index = [names.index(c) for c in wanted]
    irregular = b"  " in block or b"\t" in block or block.startswith(b" ")
    try:
        table = pd.read_csv(
            io.BytesIO(block),
            sep=r"\s+" if irregular else " ",
            header=None,
            usecols=index,
            dtype=np.float64,
            engine="c",
            na_filter=False,
        )
    except (ValueError, pd.errors.ParserError) as exc:
        raise CalibError(
            f"cannot parse the rows of the frame at timestep {timestep}: {exc}", path=path
        ) from None
    if len(table) != n_rows:
        raise CalibError(
            f"frame at timestep {timestep} has {len(table)} rows, header says {n_rows}", path=path
        )
    out: dict[str, np.ndarray] = {}
    for name, col in zip(wanted, index, strict=True):
        values = table[col].to_numpy()
        if name in INTEGER_COLUMNS:
            values = values.astype(np.int64)
        out[name] = values
    return out


def _frames_of_file(path: Path, columns: Sequence[str] | None, strict: bool) -> Iterator[Frame]:
    stream = _open(path)
    reader = _Reader(stream)
    bytes_per_row = 128.0
    n_frames = 0
    try:
        while not reader.at_end():
            timestep = None
            n_rows = None
            box = np.zeros((3, 2))
            try:
                while True:
                    line = reader.readline()
                    if not line.strip():
                        if reader.at_end():
                            break
                        continue
                    if not line.startswith(b"ITEM:"):
                        raise CalibError(
                            f"expected an 'ITEM:' line, found {line[:60]!r}"
                            f" (after {n_frames} frames); not a LIGGGHTS text dump?",
                            path=path,
                        )
                    item = line[5:].strip().decode("ascii", "replace")
                    if item == "TIMESTEP":
                        timestep = int(reader.readline().split()[0])
                    elif item == "TIME":
                        reader.readline()
                    elif item.startswith("NUMBER OF"):
                        n_rows = int(reader.readline().split()[0])
                    elif item.startswith("BOX BOUNDS"):
                        for axis in range(3):
                            values = reader.readline().split()
                            box[axis] = [float(values[0]), float(values[1])]
                    elif item.startswith("ATOMS") or item.startswith("ENTRIES"):
                        kind, _, rest = item.partition(" ")
                        names = rest.split()
                        break
                    else:
                        raise CalibError(f"unknown header item 'ITEM: {item}'", path=path)
            except (ValueError, IndexError):
                raise CalibError(
                    f"malformed frame header after {n_frames} complete frames", path=path
                ) from None
            except _Truncated:
                yield from _truncated(path, n_frames, timestep, strict)
                return
            if timestep is None or n_rows is None:
                if reader.at_end() and timestep is None and n_rows is None:
                    break
                yield from _truncated(path, n_frames, timestep, strict)
                return
            wanted = list(names) if columns is None else list(columns)
            missing = [c for c in wanted if c not in names]
            if missing:
                raise CalibError(
                    f"missing column {missing[0]!r} in the frame at timestep {timestep} "
                    f"(columns: {' '.join(names)})",
                    path=path,
                    field=missing[0],
                )
            block, ended = reader.body(int(bytes_per_row * n_rows * 1.1) + 4096)
            n_lines = block.count(b"\n")
            if block and not block.endswith(b"\n"):
                last = block[block.rfind(b"\n") + 1 :]
                if len(last.split()) == len(names):
                    n_lines += 1
                else:
                    block = block[: block.rfind(b"\n") + 1]
            if n_lines < n_rows:
                if ended:
                    yield from _truncated(path, n_frames, timestep, strict, n_lines, n_rows)
                    return
                raise CalibError(
                    f"frame at timestep {timestep} has {n_lines} rows, header says {n_rows}",
                    path=path,
                )
            if n_rows and block:
                bytes_per_row = len(block) / n_rows
            data = _parse_rows(block, names, wanted, n_rows, path, timestep)
            n_frames += 1
            yield Frame(
                timestep=timestep,
                box=box,
                data=data,
                path=str(path),
                kind=kind,
                columns=tuple(names),
            )
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        if (
            isinstance(exc, EOFError)
            or "end-of-stream" in str(exc)
            or "Compressed file ended" in str(exc)
        ):
            yield from _truncated(path, n_frames, None, strict)
            return
        raise CalibError(f"cannot read: {exc}", path=path) from None
    finally:
        stream.close()


def _truncated(
    path: Path,
    n_frames: int,
    timestep: int | None,
    strict: bool,
    n_lines: int | None = None,
    n_rows: int | None = None,
) -> Iterator[Frame]:
    where = f" at timestep {timestep}" if timestep is not None else ""
    rows = f" ({n_lines} of {n_rows} rows)" if n_rows is not None else ""
    message = f"truncated last frame{where}{rows}; {n_frames} complete frames kept"
    if strict:
        raise CalibError(message, path=path)
    warnings.warn(f"{path}: {message}", stacklevel=3)
    return
    yield


def _as_paths(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    if isinstance(paths, str | Path):
        return [Path(paths)]
    return [Path(p) for p in paths]


def iter_dump(
    paths: str | Path | Iterable[str | Path],
    *,
    columns: Sequence[str] | None = None,
    strict: bool = False,
) -> Iterator[Frame]:
    """Stream the frames of one dump file or of several files in time order.

    ``columns`` restricts the parsed columns (faster); each must be in every frame's header.
    """
    last_timestep: int | None = None
    for path in _as_paths(paths):
        first_of_file = True
        for frame in _frames_of_file(path, columns, strict):
            if last_timestep is not None and first_of_file:
                if frame.timestep < last_timestep:
                    raise CalibError(
                        f"first timestep {frame.timestep} is before the last timestep "
                        f"{last_timestep} of the previous file; give the files in time order",
                        path=path,
                    )
                if frame.timestep == last_timestep:
                    first_of_file = False
                    continue
            first_of_file = False
            last_timestep = frame.timestep
            yield frame


def read_dump(
    paths: str | Path | Iterable[str | Path],
    *,
    columns: Sequence[str] | None = None,
    strict: bool = False,
) -> list[Frame]:
    """All complete frames of one dump file or of several files in time order (see
    ``iter_dump``)."""
    return list(iter_dump(paths, columns=columns, strict=strict))
