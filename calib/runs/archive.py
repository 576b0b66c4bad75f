"""A workspace's finished runs as one compact file: ``calib export`` and ``calib import``.

A campaign outlives the machine it ran on: a calibration is shared with a colleague, archived
beside its report, or resumed on a cluster.  The runs are what cost; everything a command derives
from them (history.csv, the plots, the posterior) it derives again.  So an archive holds, per
finished run, ``spec.json``, ``result.json`` and its CSV files (the curves the rigs' plots and
analyses read: a few kB a run), and the workspace's own small text files (``history.csv``,
``noise.json``, ``calibrated.toml`` and the like), as a gzip-compressed tar file.  Dumps, logs and
decks stay behind: a deck is rendered again from its spec, and a plot that needs a dump (a heap's
side view) is drawn only where the run was.

Importing checks every run before writing any: its directory is named by its spec's run id (a
spec edited after the run is refused), and it ran with the LIGGGHTS build at hand (the build is in
the spec, so a run of another build would never be reused, and is refused instead of being
carried along).  A run the workspace already holds finished is kept as it is.  The runs land by
an atomic rename each, so an interrupted import leaves whole runs or none.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..errors import CalibError
from .spec import run_id
from .workspace import (
    RESULT,
    SPEC,
    Workspace,
    atomic_write_text,
    current_umask,
    default_file_mode,
    read_result,
)

#: the workspace's own files an archive carries (small text: the commands' tables and states),
#: but not the posterior's samples (hundreds of kB, drawn again by ``calib posterior`` in a minute)
WORKSPACE_SUFFIXES = (".csv", ".json", ".toml")
LEFT_BEHIND = ("posterior.csv",)
#: a run's files an archive carries besides spec.json and result.json
RUN_SUFFIXES = (".csv",)
#: the archive's format, in its manifest
FORMAT = "calib-runs 1"
MANIFEST = "manifest.json"


@dataclass
class ImportReport:
    added: list[str]
    kept: list[str]  # already finished in the workspace
    files: list[str]  # the workspace files written
    skipped_files: list[str]  # the workspace files already there


def export_workspace(root: Path, out: Path) -> tuple[int, int]:
    """Write ``out`` (a .tar.gz) from the workspace ``root``'s finished runs and own files; returns
    (runs, bytes written).  Atomic: a partial archive is never left at ``out``."""
    root, out = Path(root), Path(out)
    runs = sorted(d for d in (root / "runs").glob("*") if d.is_dir() and read_result(d))
    if not runs:
        raise CalibError("no finished run here to export", path=root)
    own = sorted(
        p
        for p in root.iterdir()
        if p.is_file() and p.suffix in WORKSPACE_SUFFIXES and p.name not in LEFT_BEHIND
    )
    manifest = {"format": FORMAT, "runs": [d.name for d in runs], "files": [p.name for p in own]}
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    os.close(fd)
    try:
        with tarfile.open(tmp, "w:gz", compresslevel=9) as tar:
            _add_bytes(tar, MANIFEST, json.dumps(manifest, indent=1).encode())
            for p in own:
                tar.add(p, arcname=f"workspace/{p.name}", recursive=False)
            for d in runs:
                curves = sorted(f.name for f in d.iterdir() if f.suffix in RUN_SUFFIXES)
                for name in (SPEC, RESULT, *curves):
                    if (d / name).is_file():
                        tar.add(d / name, arcname=f"runs/{d.name}/{name}", recursive=False)
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return len(runs), out.stat().st_size


def _add_bytes(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    info.mode = 0o644
    tar.addfile(info, io.BytesIO(data))


def _read(path: Path) -> tuple[dict, dict[str, dict[str, bytes]], dict[str, bytes]]:
    """The archive's manifest, its runs' files and the workspace's files."""
    try:
        tar = tarfile.open(path, "r:gz")
    except (OSError, tarfile.TarError) as exc:
        raise CalibError(f"not a calib export (a .tar.gz): {exc}", path=path) from None
    runs: dict[str, dict[str, bytes]] = {}
    files: dict[str, bytes] = {}
    manifest = None
    with tar:
        for member in tar.getmembers():
            if not member.isfile():
                continue
            parts = Path(member.name).parts
            data = tar.extractfile(member).read()
            if member.name == MANIFEST:
                manifest = data
            elif len(parts) == 3 and parts[0] == "runs" and not parts[2].startswith("."):
                runs.setdefault(parts[1], {})[parts[2]] = data
            elif len(parts) == 2 and parts[0] == "workspace" and not parts[1].startswith("."):
                files[parts[1]] = data
            else:
                raise CalibError(f"unexpected member {member.name!r}", path=path)
    try:
        head = json.loads(manifest or b"")
    except json.JSONDecodeError:
        head = None
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise CalibError(f"not a calib export: no {MANIFEST} of format {FORMAT!r}", path=path)
    return head, runs, files


def check_runs(path: Path, runs: dict[str, dict[str, bytes]], build: str) -> None:
    """Every run of an archive names its spec's run id and ran with ``build``: else one error."""
    for name, files in sorted(runs.items()):
        try:
            spec = json.loads(files[SPEC])
            result = json.loads(files[RESULT])
        except KeyError as exc:
            raise CalibError(f"run {name} has no {exc.args[0]}", path=path) from None
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise CalibError(f"run {name}: its spec or result is not JSON", path=path) from None
        if not isinstance(spec, dict) or not isinstance(result, dict):
            raise CalibError(f"run {name}: its spec or result is not a table", path=path)
        rid = run_id(spec)
        if rid != name:
            raise CalibError(
                f"run {name}: its spec hashes to {rid}, not its name (edited after it ran?)",
                path=path,
            )
        if spec.get("liggghts") != build:
            raise CalibError(
                f"run {name} ran with another LIGGGHTS build ({spec.get('liggghts')!r}); this "
                f"machine's is {build!r}: its results would not be reused here",
                path=path,
            )


def import_archive(path: Path, root: Path, build: str) -> ImportReport:
    """Add the archive ``path``'s runs (each checked: ``check_runs``) and its workspace files (those
    the workspace lacks) to the workspace ``root``, under its lock."""
    path, root = Path(path), Path(root)
    if not path.is_file():
        raise CalibError("no such file", path=path)
    _, runs, files = _read(path)
    check_runs(path, runs, build)
    report = ImportReport([], [], [], [])
    with Workspace(root) as ws:
        ws.runs.mkdir(parents=True, exist_ok=True)
        for name, content in sorted(runs.items()):
            target = ws.runs / name
            if read_result(target) is not None:
                report.kept.append(name)
                continue
            staging = Path(tempfile.mkdtemp(dir=ws.runs, prefix=f".{name}."))
            try:
                os.chmod(staging, 0o777 & ~current_umask())
                for fname, data in content.items():
                    (staging / fname).write_bytes(data)
                    os.chmod(staging / fname, default_file_mode())
                if target.exists():  # an unfinished attempt: the archive's finished run replaces it
                    shutil.rmtree(target)
                os.replace(staging, target)
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
            report.added.append(name)
        for fname, data in sorted(files.items()):
            if (root / fname).exists():
                report.skipped_files.append(fname)
                continue
            atomic_write_text(root / fname, data.decode())
            report.files.append(fname)
    return report
