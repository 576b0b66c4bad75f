"""Where a run's LIGGGHTS process executes.

A backend only decides that: the workspace, the run directories, resume and failure handling are
the runner's (``calib.runner.batch``) and the same for every backend.  ``LocalBackend`` keeps
``jobs`` LIGGGHTS processes going at once on this machine (threads that each wait on one
process: the work is in the child processes, so threads are enough).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Protocol

from ..execute import execute_spec

Job = Callable[[], dict]


class Backend(Protocol):
    jobs: int

    def submit(
        self, run_dir: Path, spec: dict, *, binary: str, timeout_s: float | None, mpi: int
    ) -> Future: ...

    def cancel(self) -> None: ...

    def close(self) -> None: ...


def default_jobs() -> int:
    return max(
        1,
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1),
    )


class LocalBackend:
    """Up to ``jobs`` runs at once as local processes."""

    def __init__(self, jobs: int | None = None):
        self.jobs = jobs or default_jobs()
        self._pool = ThreadPoolExecutor(max_workers=self.jobs, thread_name_prefix="calib-run")
        self._cancel = threading.Event()

    def submit(
        self, run_dir: Path, spec: dict, *, binary: str, timeout_s: float | None, mpi: int
    ) -> Future:
        return self._pool.submit(
            execute_spec, run_dir, spec, binary, timeout_s=timeout_s, mpi=mpi, cancel=self._cancel
        )

    def cancel(self) -> None:
        self._cancel.set()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
