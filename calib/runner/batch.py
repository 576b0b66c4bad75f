"""Run many specs in a workspace: skip what is done, run the rest on a backend, show progress.

Resume is the post-condition of each run: a run directory whose ``result.json`` parses is done
and is never run again.  A failed run is a result too (status ``failed`` and its reason); it does
not stop the others, and it is not run again unless asked (``retry_failed``: once, in this
invocation; the earlier result is kept as ``result.failed-N.json``).  Whatever a backend's future
raises for a run (a bug, a broken worker) is written as that run's failed ``result.json``; only a
``calib.errors.SetupError`` (no run can start here) stops the study.  On Ctrl-C, SIGTERM or
SIGHUP the running LIGGGHTS processes are killed and no result is written for them, so the next
invocation runs exactly those again; a process an earlier, killed calib left behind in a run
directory is killed before the directory is used (``calib.runs.liggghts.run`` does it, and says
so).

Every count a command shows (its progress bar, its summary) is ``tally``'s: distinct
simulations, one per run directory.  Two specs with the same run id (two rows of a design that
coincide on the experiment's parameters) are one simulation, run once and counted once, as the run
budget counts them.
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


@dataclass(frozen=True)
class Tally:
    """Distinct simulations: how many, finished ok, failed."""

    total: int
    ok: int
    failed: int

    @property
    def done(self) -> int:
        return self.ok + self.failed

    def __str__(self) -> str:
        return f"{self.done}/{self.total} {self.ok} ok {self.failed} failed"


def tally(run_dirs: Sequence[Path], results: Sequence[dict | None]) -> Tally:
    """Count the runs of ``run_dirs`` (their ``results``, None where there is none yet) once per
    run directory, by its first result."""
    by_dir: dict[Path, dict | None] = {}
    for run_dir, result in zip(run_dirs, results, strict=True):
        if by_dir.get(run_dir) is None:
            by_dir[run_dir] = result
    done = [r for r in by_dir.values() if r is not None]
    ok = sum(1 for r in done if r.get("status") == "ok")
    return Tally(len(by_dir), ok, len(done) - ok)


@dataclass
class RunReport:
    run_dirs: list[Path]
    results: list[dict | None]
    reused: int = 0  # distinct simulations, as every count here
    executed: int = 0
    failed: list[tuple[Path, str]] = field(default_factory=list)
    retried: int = 0

    @property
    def tally(self) -> Tally:
        return tally(self.run_dirs, self.results)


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
    report.reused = len(set(run_dirs)) - len(unique)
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
    with Progress(*columns, console=console, disable=not progress, transient=False) as bar:
        count = report.tally
        task = bar.add_task(label, total=count.total, completed=count.done, state=_state(count, 0))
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
                    bar.update(task, state=_state(report.tally, len(pending)))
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
                    if result.get("status") != "ok":
                        report.failed.append((run_dir, str(result.get("reason"))))
                    bar.update(task, advance=1, state=_state(report.tally, len(pending)))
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


def _state(count: Tally, running: int) -> str:
    return f"[green]{count.ok} ok[/] [red]{count.failed} failed[/] [yellow]{running} running[/]"
