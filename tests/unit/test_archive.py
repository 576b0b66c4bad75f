"""calib export / calib import: a workspace's finished runs as one compact file."""

from __future__ import annotations

import json
import tarfile

import pytest

from calib.cli import main
from calib.errors import CalibError
from calib.runs.archive import export_workspace, import_archive
from calib.runs.spec import run_id
from calib.runs.workspace import Workspace

BUILD = "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, test)"


def make_run(ws_root, k: int, *, finished: bool = True, build: str = BUILD) -> str:
    spec = {"deck": "ft4_bfe", "seed": k, "liggghts": build}
    ws = Workspace(ws_root)
    d = ws.prepare(spec)
    (d / "ft4.csv").write_text("height_mm,torque_mNm\n30,0.1\n20,0.2\n")
    (d / "split.dump").write_text("a large dump that stays behind\n")
    if finished:
        (d / "result.json").write_text(json.dumps({"status": "ok", "bfe_mJ": float(k)}))
    return run_id(spec)


def test_an_export_carries_the_finished_runs_curves_and_workspace_files(tmp_path):
    src = tmp_path / "src"
    done = [make_run(src, k) for k in (1, 2)]
    unfinished = make_run(src, 3, finished=False)
    (src / "history.csv").write_text("trial,bfe_mJ\n1,1.0\n")
    (src / "posterior.csv").write_text("friction\n0.5\n")
    (src / "effects.png").write_bytes(b"\x89PNG")
    runs, size = export_workspace(src, tmp_path / "a.tar.gz")
    assert runs == 2 and size == (tmp_path / "a.tar.gz").stat().st_size
    with tarfile.open(tmp_path / "a.tar.gz") as tar:
        names = set(tar.getnames())
    assert {f"runs/{r}/{f}" for r in done for f in ("spec.json", "result.json", "ft4.csv")} <= names
    assert "workspace/history.csv" in names
    # no unfinished run, no dump, no plot, no posterior samples
    assert not any(unfinished in n or "dump" in n or n.endswith(".png") for n in names)
    assert "workspace/posterior.csv" not in names

    dst = tmp_path / "dst"
    report = import_archive(tmp_path / "a.tar.gz", dst, BUILD)
    assert sorted(report.added) == sorted(done) and report.files == ["history.csv"]
    for r in done:
        assert json.loads((dst / "runs" / r / "result.json").read_text())["status"] == "ok"
        assert (dst / "runs" / r / "ft4.csv").is_file()
    # again: every run is there already and kept, and so is the workspace's own file
    (dst / "history.csv").write_text("mine\n")
    again = import_archive(tmp_path / "a.tar.gz", dst, BUILD)
    assert again.added == [] and sorted(again.kept) == sorted(done)
    assert again.skipped_files == ["history.csv"] and (dst / "history.csv").read_text() == "mine\n"


def test_a_run_of_another_build_or_an_edited_spec_is_refused_and_nothing_written(tmp_path):
    src = tmp_path / "src"
    make_run(src, 1)
    make_run(src, 2, build="LIGGGHTS (another build)")
    export_workspace(src, tmp_path / "a.tar.gz")
    with pytest.raises(CalibError, match="another LIGGGHTS build"):
        import_archive(tmp_path / "a.tar.gz", tmp_path / "dst", BUILD)
    assert not (tmp_path / "dst").exists() or not any((tmp_path / "dst").rglob("result.json"))

    src2 = tmp_path / "src2"
    rid = make_run(src2, 4)
    spec = src2 / "runs" / rid / "spec.json"
    spec.write_text(spec.read_text().replace('"seed": 4', '"seed": 5'))
    export_workspace(src2, tmp_path / "b.tar.gz")
    with pytest.raises(CalibError, match="hashes to"):
        import_archive(tmp_path / "b.tar.gz", tmp_path / "dst2", BUILD)
    assert not any((tmp_path / "dst2").rglob("result.json"))


def test_bad_archives_and_empty_workspaces_are_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "junk.tar.gz").write_text("not a tar")
    (tmp_path / "ws").mkdir()
    for argv in (
        ["import", str(tmp_path / "junk.tar.gz"), str(tmp_path / "dst"), "--liggghts", "/bin/true"],
        ["import", str(tmp_path / "missing.tar.gz"), str(tmp_path / "dst")],
        ["export", str(tmp_path / "ws"), str(tmp_path / "out.tar.gz")],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0], err
    assert not (tmp_path / "out.tar.gz").exists() and not (tmp_path / "dst").exists()
