"""A workspace of runs keyed by their spec (``calib.runs.spec`` names each run directory).

``spec.json`` is written first,
``result.json`` last and atomically; a run is done exactly when ``result.json`` parses.  So an
interrupted study resumes by re-running what has no result, and a repeated point is never
simulated twice.  A lock file keeps two commands from sharing a workspace.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from filelock import FileLock, Timeout

from ..errors import CalibError
from .spec import normalise, run_id

SPEC = "spec.json"
RESULT = "result.json"
LOCK = ".calib.lock"


def current_umask() -> int:
    """The process umask, read without changing it where possible (``Umask:`` in /proc/self/status).

    ``os.umask`` can only be read by setting it, which races with other threads creating files; it
    is the fallback where /proc is absent (macOS, BSD).
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def default_file_mode() -> int:
    """The mode ``open(path, "w")`` would give a new file: ``0o666 & ~umask``."""
    return 0o666 & ~current_umask()


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file in the same directory, then replace).

    The file gets the mode a plain ``open(path, "w")`` would give it (``0o666 & ~umask``), not the
    0600 of ``tempfile.mkstemp``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_csv(path: Path, df) -> None:
    """A pandas table as CSV (9 significant digits), atomically."""
    atomic_write_text(path, df.to_csv(index=False, float_format="%.9g"))


def atomic_write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True, allow_nan=True) + "\n")


def read_result(run_dir: Path) -> dict | None:
    """The run's result, or None while it is not done (missing or unparsable)."""
    path = Path(run_dir) / RESULT
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return data if isinstance(data, dict) else None


class Workspace:
    """A directory of run directories ``runs/<run id>/``."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self._lock: FileLock | None = None

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    def run_dir(self, spec: dict) -> Path:
        return self.runs / run_id(spec)

    def prepare(self, spec: dict) -> Path:
        """Create the run directory and write ``spec.json`` (idempotent; the id is checked)."""
        rid = run_id(spec)
        d = self.runs / rid
        d.mkdir(parents=True, exist_ok=True)
        path = d / SPEC
        text = json.dumps(normalise(spec), indent=2, sort_keys=True) + "\n"
        if path.exists():
            try:
                existing = json.loads(path.read_text())
            except json.JSONDecodeError:
                existing = None
            if existing is None or run_id(existing) != rid:
                atomic_write_text(path, text)
        else:
            atomic_write_text(path, text)
        return d

    @staticmethod
    def archive_result(run_dir: Path) -> Path | None:
        """Move a run's ``result.json`` aside (``result.<status>-N.json``) before it runs again,
        so the directory is not done while it runs and the earlier attempt stays readable."""
        run_dir = Path(run_dir)
        path = run_dir / RESULT
        if not path.exists():
            return None
        status = (read_result(run_dir) or {}).get("status", "unreadable")
        n = 1
        while (run_dir / f"result.{status}-{n}.json").exists():
            n += 1
        target = run_dir / f"result.{status}-{n}.json"
        os.replace(path, target)
        return target

    def lock(self) -> Workspace:
        self.root.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(self.root / LOCK))
        try:
            lock.acquire(timeout=0)
        except Timeout:
            raise CalibError(
                "another calib command is using this workspace; wait for it to finish or use "
                "another --workspace",
                path=self.root,
            ) from None
        self._lock = lock
        return self

    def unlock(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> Workspace:
        return self.lock()

    def __exit__(self, *exc) -> None:
        self.unlock()
