from __future__ import annotations

import os
import stat
from pathlib import Path

import pandas as pd
import pytest

from calib.runs import workspace
from calib.runs.workspace import (
    Workspace,
    atomic_write_csv,
    atomic_write_json,
    atomic_write_text,
    current_umask,
)


@pytest.fixture
def umask():
    """Set the process umask for one test and restore it afterwards."""
    old = os.umask(0o022)
    try:
        yield os.umask
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize(("mask", "expected"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_get_the_umask_mode(tmp_path, umask, mask, expected):
    umask(mask)
    atomic_write_text(tmp_path / "a.txt", "x\n")
    atomic_write_json(tmp_path / "result.json", {"bfe_mJ": 1.5})
    atomic_write_csv(tmp_path / "history.csv", pd.DataFrame({"a": [1.0]}))
    run = Workspace(tmp_path / "ws").prepare({"a": 1.0})
    for path in (
        tmp_path / "a.txt",
        tmp_path / "result.json",
        tmp_path / "history.csv",
        run / "spec.json",
    ):
        assert _mode(path) == expected, path
    # the same mode as a file opened for writing the ordinary way
    (tmp_path / "plain.txt").write_text("x\n")
    assert _mode(tmp_path / "plain.txt") == expected
    # no temporary file is left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "a.txt",
        "history.csv",
        "plain.txt",
        "result.json",
        "ws",
    ]


def test_replacing_a_file_resets_its_mode(tmp_path, umask):
    umask(0o022)
    path = tmp_path / "result.json"
    path.write_text("{}")
    path.chmod(0o600)
    atomic_write_text(path, "{}\n")
    assert _mode(path) == 0o644
    assert path.read_text() == "{}\n"


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="no /proc on this system")
def test_umask_is_read_from_proc_without_changing_it(umask, monkeypatch):
    umask(0o027)
    calls: list[int] = []
    real = os.umask
    monkeypatch.setattr(workspace.os, "umask", lambda m: calls.append(m) or real(m))
    assert current_umask() == 0o027
    assert calls == []  # /proc was read, the umask was never set


def test_umask_falls_back_to_set_and_restore_without_proc(umask, monkeypatch):
    umask(0o037)

    def no_proc(*args, **kwargs):
        raise FileNotFoundError("/proc/self/status")

    monkeypatch.setattr(workspace, "open", no_proc, raising=False)
    assert current_umask() == 0o037
    assert os.umask(0o037) == 0o037  # restored
