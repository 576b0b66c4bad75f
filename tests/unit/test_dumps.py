"""The dump reader on synthetic files: names not positions, gzip, odd files."""

from __future__ import annotations

import gzip
import warnings

import numpy as np
import pytest

from calib.errors import CalibError
from calib.fields.dumps import read_dump


def _frame_text(step: int, names: list[str], rows: np.ndarray, kind: str = "ATOMS") -> str:
    count = "ATOMS" if kind == "ATOMS" else "ENTRIES"
    head = (
        f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF {count}\n{len(rows)}\n"
        f"ITEM: BOX BOUNDS ff ff ff\n0 0.1\n-0.05 0.05\n0 0.2\nITEM: {kind} {' '.join(names)} \n"
    )
    body = "".join(" ".join(f"{v:.10g}" for v in row) + " \n" for row in rows)
    return head + body


def _data(n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "id": np.arange(1, n + 1),
        "type": np.ones(n),
        "x": rng.random(n),
        "y": rng.random(n),
        "z": rng.random(n),
        "vx": rng.normal(size=n),
        "mass": np.full(n, 2.5e-6),
    }


def _write(path, frames, order, opener=open, truncate=0):
    text = "".join(
        _frame_text(1000 * k, order, np.column_stack([d[c] for c in order]))
        for k, d in enumerate(frames)
    )
    if truncate:
        text = text[:-truncate]
    with opener(path, "wt") as fh:
        fh.write(text)


def test_shuffled_columns_multi_frame_and_gzip(tmp_path):
    frames = [_data(50, s) for s in range(3)]
    order = ["z", "mass", "id", "vx", "x", "type", "y"]
    _write(tmp_path / "a.dump", frames, order)
    _write(tmp_path / "a.dump.gz", frames, order, opener=gzip.open)
    for name in ("a.dump", "a.dump.gz"):
        read = read_dump(tmp_path / name)
        assert [f.timestep for f in read] == [0, 1000, 2000]
        np.testing.assert_array_equal(read[0].box, [[0, 0.1], [-0.05, 0.05], [0, 0.2]])
        for frame, data in zip(read, frames, strict=True):
            np.testing.assert_allclose(frame["x"], data["x"], rtol=1e-9)
            np.testing.assert_allclose(frame["vx"], data["vx"], rtol=1e-9)
            np.testing.assert_array_equal(frame["id"], data["id"])
            assert frame["id"].dtype == np.int64


def test_selected_columns_and_several_files(tmp_path):
    frames = [_data(20, s) for s in range(4)]
    order = ["id", "x", "y", "z", "vx", "type", "mass"]
    _write(tmp_path / "p1.dump", frames[:2], order)
    text = _frame_text(1000, order, np.column_stack([frames[1][c] for c in order]))
    text += _frame_text(2000, order, np.column_stack([frames[2][c] for c in order]))
    (tmp_path / "p2.dump").write_text(text)
    read = read_dump([tmp_path / "p1.dump", tmp_path / "p2.dump"], columns=["x", "mass"])
    assert [f.timestep for f in read] == [0, 1000, 2000]
    assert set(read[2].data) == {"x", "mass"}
    np.testing.assert_allclose(read[2]["x"], frames[2]["x"], rtol=1e-9)


def test_dump_local_entries(tmp_path):
    rows = np.arange(24, dtype=float).reshape(2, 12)
    names = [f"c_cpgl[{k}]" for k in range(1, 13)]
    (tmp_path / "c.dump").write_text(_frame_text(5, names, rows, kind="ENTRIES"))
    (frame,) = read_dump(tmp_path / "c.dump")
    assert frame.kind == "ENTRIES"
    np.testing.assert_array_equal(frame["c_cpgl[12]"], [11.0, 23.0])


def test_missing_column_names_file_and_column(tmp_path):
    _write(tmp_path / "m.dump", [_data(5, 0)], ["id", "x", "y", "z"])
    with pytest.raises(CalibError) as info:
        read_dump(tmp_path / "m.dump", columns=["id", "radius"])
    assert info.value.field == "radius"
    assert "m.dump" in str(info.value)


def test_truncated_last_frame_warns_and_keeps_complete_frames(tmp_path):
    order = ["id", "x", "y", "z"]
    _write(tmp_path / "t.dump", [_data(30, s) for s in range(3)], order, truncate=200)
    with pytest.warns(UserWarning, match="t.dump"):
        read = read_dump(tmp_path / "t.dump")
    assert [f.timestep for f in read] == [0, 1000]
    with pytest.raises(CalibError, match="truncated"):
        read_dump(tmp_path / "t.dump", strict=True)
    _write(
        tmp_path / "t.dump.gz",
        [_data(30, s) for s in range(3)],
        order,
        opener=gzip.open,
        truncate=200,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert len(read_dump(tmp_path / "t.dump.gz")) == 2
    assert any("truncated" in str(w.message) for w in caught)


def test_missing_file_and_not_a_dump(tmp_path):
    with pytest.raises(CalibError, match="no such"):
        read_dump(tmp_path / "nope.dump")
    (tmp_path / "bad.dump").write_text("hello\nworld\n")
    with pytest.raises(CalibError, match="ITEM"):
        read_dump(tmp_path / "bad.dump")
