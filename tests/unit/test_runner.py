"""The LIGGGHTS launcher with test doubles: the driver's logic, not the physics."""

import os
import stat
import textwrap

import pytest

from calib.errors import CalibError
from calib.runs import liggghts


def fake(tmp_path, body):
    path = tmp_path / "fake-liggghts"
    path.write_text("#!/usr/bin/env python3\n" + textwrap.dedent(body))
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return str(path)


def test_error_line_is_the_reason(tmp_path):
    exe = fake(
        tmp_path,
        """
        import sys
        print("LIGGGHTS (fake)")
        print("ERROR: Illegal fix mesh/surface command (fix_mesh.cpp:42)")
        sys.exit(1)
    """,
    )
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    out = liggghts.run(exe, run_dir)
    assert not out.ok and out.returncode == 1
    assert out.error == "ERROR: Illegal fix mesh/surface command (fix_mesh.cpp:42)"


def test_silent_crash_has_a_reason(tmp_path):
    exe = fake(tmp_path, "import os\nos._exit(134)\n")
    (tmp_path / "run").mkdir()
    out = liggghts.run(exe, tmp_path / "run")
    assert out.error == "LIGGGHTS exited with code 134 and printed no ERROR line"


def test_timeout_kills_the_run(tmp_path):
    exe = fake(tmp_path, "import time\nprint('started', flush=True)\ntime.sleep(60)\n")
    (tmp_path / "run").mkdir()
    out = liggghts.run(exe, tmp_path / "run", timeout_s=0.5)
    assert out.timed_out and out.wall_time_s < 10
    assert out.error.startswith("timed out after 0.5 s")


def test_argv_and_files(tmp_path):
    exe = fake(
        tmp_path,
        """
        import sys, pathlib
        pathlib.Path("argv.txt").write_text(" ".join(sys.argv[1:]))
    """,
    )
    (tmp_path / "run").mkdir()
    out = liggghts.run(exe, tmp_path / "run")
    assert out.ok
    assert (tmp_path / "run" / "argv.txt").read_text() == "-in in.liggghts -log log.liggghts"
    assert (tmp_path / "run" / liggghts.SCREEN).exists()


def test_find_order(tmp_path, monkeypatch):
    exe = fake(tmp_path, "pass\n")
    monkeypatch.setenv("CALIB_LIGGGHTS", exe)
    assert liggghts.find_liggghts() == exe
    other = tmp_path / "other"
    other.mkdir()
    exe2 = fake(other, "pass\n")
    assert liggghts.find_liggghts(exe2) == exe2  # --liggghts wins
    monkeypatch.setenv("CALIB_LIGGGHTS", str(tmp_path / "missing"))
    with pytest.raises(CalibError, match="CALIB_LIGGGHTS points to"):
        liggghts.find_liggghts()
    monkeypatch.delenv("CALIB_LIGGGHTS")
    monkeypatch.setenv("PATH", str(tmp_path / "nowhere"))
    with pytest.raises(CalibError, match="apt-get install"):
        liggghts.find_liggghts()
    assert os.environ["PATH"] == str(tmp_path / "nowhere")
