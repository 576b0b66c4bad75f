"""Run many specs in a workspace: skip what is done, run the rest on a backend, show progress.

Resume is the post-condition of each run: a run directory whose ``result.json`` parses is done
and is never run again.  A failed run is a result too (status ``failed`` and its reason); it does
not stop the others, and it is not run again unless asked (``retry_failed``: once, in this
invocation; the earlier result is kept as ``result.failed-N.json``).  Whatever a backend's future
raises for a run (a bug, a broken worker) is written as that run's failed ``result.json``; only a
:class:`~calib.errors.SetupError` (no run can start here) stops the study.  On Ctrl-C, SIGTERM or
SIGHUP the running LIGGGHTS processes are killed and no result is written for them, so the next
invocation runs exactly those again; a process an earlier, killed calib left behind in a run
directory is killed before the directory is used (:func:`calib.runs.liggghts.run` does it, and says
so).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from ..errors import SetupError
from ..runs.liggghts import Cancelled
from ..runs.workspace import Workspace, read_result
from .backends.local import Backend, LocalBackend
from .execute import record_failure


@dataclass
class RunReport:
    run_dirs: list[Path]
    results: list[dict | None]
    reused: int = 0
    executed: int = 0
    failed: list[tuple[Path, str]] = field(default_factory=list)
    retried: int = 0


def run_specs(
    workspace: Workspace,
    specs: Sequence[dict],
    *,
    binary: str,
    backend: Backend | None = None,
    timeout_s: float | None = None,
    mpi: int = 1,
    progress: bool = True,
    console: Console | None = None,
    label: str = "runs",
    retry_failed: bool = False,
) -> RunReport:
    """Run every spec that has no result yet (and, with ``retry_failed``, once more every spec
    whose result is a failure); the workspace must be locked by the caller."""
    console = console or Console(stderr=True)
    run_dirs = [workspace.prepare(s) for s in specs]
    results: list[dict | None] = [read_result(d) for d in run_dirs]
    report = RunReport(run_dirs, results)
    if retry_failed:
        for d in dict.fromkeys(
            d
            for d, r in zip(run_dirs, results, strict=True)
            if r is not None and r.get("status") != "ok"
        ):
            workspace.archive_result(d)
            report.retried += 1
        results[:] = [read_result(d) for d in run_dirs]
    todo = [i for i, r in enumerate(results) if r is None]
    # a spec listed twice is run once
    unique: dict[Path, list[int]] = {}
    for i in todo:
        unique.setdefault(run_dirs[i], []).append(i)
    report.reused = len(specs) - len(todo)
    own_backend = backend is None
    backend = backend or LocalBackend()
    columns = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[state]}"),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
    ]
    done_ok = sum(1 for r in results if r is not None and r.get("status") == "ok")
    done_failed = sum(1 for r in results if r is not None and r.get("status") != "ok")
    with Progress(*columns, console=console, disable=not progress, transient=False) as bar:
        task = bar.add_task(
            label, total=len(specs), completed=report.reused, state=_state(done_ok, done_failed, 0)
        )
        pending = {}
        queue = list(unique.items())
        try:
            while queue or pending:
                while queue and len(pending) < backend.jobs:
                    run_dir, idx = queue.pop(0)
                    fut = backend.submit(
                        run_dir, specs[idx[0]], binary=binary, timeout_s=timeout_s, mpi=mpi
                    )
                    pending[fut] = (run_dir, idx)
                    bar.update(task, state=_state(done_ok, done_failed, len(pending)))
                finished, _ = wait(list(pending), timeout=1.0, return_when=FIRST_COMPLETED)
                for fut in finished:
                    run_dir, idx = pending.pop(fut)
                    try:
                        result = fut.result()
                    except Cancelled:
                        continue
                    except (
                        SetupError
                    ):  # no run can start here (no LIGGGHTS, workspace not shared): stop
                        raise
                    except (
                        Exception
                    ) as exc:  # a bug or a broken worker: a failed result, the study goes on
                        result = record_failure(run_dir, specs[idx[0]], exc)
                    for i in idx:
                        results[i] = result
                    report.executed += 1
                    if result.get("status") == "ok":
                        done_ok += len(idx)
                    else:
                        done_failed += len(idx)
                        report.failed.append((run_dir, str(result.get("reason"))))
                    bar.update(
                        task, advance=len(idx), state=_state(done_ok, done_failed, len(pending))
                    )
        except BaseException:
            backend.cancel()
            deadline = time.monotonic() + 30
            while pending and time.monotonic() < deadline:
                finished, _ = wait(list(pending), timeout=1.0)
                for fut in finished:
                    pending.pop(fut, None)
            raise
        finally:
            if own_backend:
                backend.close()
    for i, r in enumerate(results):
        if (
            r is not None
            and r.get("status") != "ok"
            and all(d != run_dirs[i] for d, _ in report.failed)
        ):
            report.failed.append((run_dirs[i], str(r.get("reason"))))
    return report


def _state(ok: int, failed: int, running: int) -> str:
    return f"[green]{ok} ok[/] [red]{failed} failed[/] [yellow]{running} running[/]"
