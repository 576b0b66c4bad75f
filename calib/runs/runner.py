"""Run many specs in a workspace: skip what is done, run the rest on a backend, show progress.

Resume is the post-condition of each run: a run directory whose ``result.json`` parses is done
and is never run again.  A failed run is a result too (status ``failed`` and its reason); it does
not stop the others.  On Ctrl-C the running LIGGGHTS processes are killed and no result is written
for them, so the next invocation runs exactly those again.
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

from ..errors import CalibError
from .backends import Backend, LocalBackend
from .liggghts import Cancelled
from .workspace import Workspace, read_result


@dataclass
class RunReport:
    run_dirs: list[Path]
    results: list[dict | None]
    reused: int = 0
    executed: int = 0
    failed: list[tuple[Path, str]] = field(default_factory=list)


def run_specs(workspace: Workspace, specs: Sequence[dict], *, binary: str, backend: Backend | None = None,
              timeout_s: float | None = None, mpi: int = 1, progress: bool = True,
              console: Console | None = None, label: str = "runs") -> RunReport:
    """Run every spec that has no result yet; the workspace must be locked by the caller."""
    console = console or Console(stderr=True)
    run_dirs = [workspace.prepare(s) for s in specs]
    results: list[dict | None] = [read_result(d) for d in run_dirs]
    report = RunReport(run_dirs, results)
    todo = [i for i, r in enumerate(results) if r is None]
    # a spec listed twice is run once
    unique: dict[Path, list[int]] = {}
    for i in todo:
        unique.setdefault(run_dirs[i], []).append(i)
    report.reused = len(specs) - len(todo)
    own_backend = backend is None
    backend = backend or LocalBackend()
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[state]}"), TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn()]
    done_ok = sum(1 for r in results if r is not None and r.get("status") == "ok")
    done_failed = sum(1 for r in results if r is not None and r.get("status") != "ok")
    with Progress(*columns, console=console, disable=not progress, transient=False) as bar:
        task = bar.add_task(label, total=len(specs), completed=report.reused,
                            state=_state(done_ok, done_failed, 0))
        pending = {}
        queue = list(unique.items())
        try:
            while queue or pending:
                while queue and len(pending) < backend.jobs:
                    run_dir, idx = queue.pop(0)
                    fut = backend.submit(run_dir, specs[idx[0]], binary=binary, timeout_s=timeout_s, mpi=mpi)
                    pending[fut] = (run_dir, idx)
                    bar.update(task, state=_state(done_ok, done_failed, len(pending)))
                finished, _ = wait(list(pending), timeout=1.0, return_when=FIRST_COMPLETED)
                for fut in finished:
                    run_dir, idx = pending.pop(fut)
                    try:
                        result = fut.result()
                    except Cancelled:
                        continue
                    except CalibError:  # a user mistake (e.g. workers cannot see the workspace): stop
                        raise
                    except Exception as exc:  # a bug or a broken worker: recorded, the study goes on
                        result = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
                    for i in idx:
                        results[i] = result
                    report.executed += 1
                    if result.get("status") == "ok":
                        done_ok += len(idx)
                    else:
                        done_failed += len(idx)
                        report.failed.append((run_dir, str(result.get("reason"))))
                    bar.update(task, advance=len(idx), state=_state(done_ok, done_failed, len(pending)))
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
        if r is not None and r.get("status") != "ok" and all(d != run_dirs[i] for d, _ in report.failed):
            report.failed.append((run_dirs[i], str(r.get("reason"))))
    return report


def _state(ok: int, failed: int, running: int) -> str:
    return f"[green]{ok} ok[/] [red]{failed} failed[/] [yellow]{running} running[/]"
