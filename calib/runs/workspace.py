"""A workspace of runs keyed by their spec.

A run directory is named by the hash of its canonical spec (deck, template version, preset,
every parameter value normalised to 12 significant digits).  ``spec.json`` is written first,
``result.json`` last and atomically; a run is done exactly when ``result.json`` parses.  So an
interrupted study resumes by re-running what has no result, and a repeated point is never
simulated twice.  A lock file keeps two commands from sharing a workspace.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from filelock import FileLock, Timeout

from ..errors import CalibError

SPEC = "spec.json"
RESULT = "result.json"
LOCK = ".calib.lock"


def normalise(value: Any) -> Any:
    """Canonical form for hashing: floats to 12 significant digits, dict keys sorted."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot hash a non-finite value {value!r}")
        v = float(f"{value:.12g}")
        return 0.0 if v == 0 else v
    if isinstance(value, dict):
        return {str(k): normalise(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [normalise(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return normalise(value.item())
    raise TypeError(f"cannot put {type(value).__name__} into a run spec")


def canonical_json(spec: dict) -> str:
    return json.dumps(normalise(spec), sort_keys=True, separators=(",", ":"))


def run_id(spec: dict) -> str:
    return hashlib.sha256(canonical_json(spec).encode()).hexdigest()[:16]


def atomic_write_text(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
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

    def lock(self) -> Workspace:
        self.root.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(self.root / LOCK))
        try:
            lock.acquire(timeout=0)
        except Timeout:
            raise CalibError(
                "another calib command is using this workspace; wait for it to finish or use another --workspace",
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
