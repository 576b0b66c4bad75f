"""``calib simulate``: one run of an experiment's rig in a workspace (or its finished result), with
a status line that follows the deck's stages."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from ..config.experiment import Experiment, Measurement
from ..runner.execute import execute_spec
from ..runs import liggghts
from ..runs.workspace import Workspace, read_result
from . import trial


def simulate(
    experiment: Experiment,
    values: dict[str, float],
    workspace: Path,
    binary: str,
    *,
    measurement: Measurement | None = None,
    preset: str | None = None,
    timeout_s: float | None = None,
    mpi: int = 1,
    template_dir: Path | None = None,
    force: bool = False,
    progress: bool = False,
    on_start: Callable[[Path, bool], None] | None = None,
) -> tuple[Path, dict]:
    """Run one simulation of a measurement's rig (default: the experiment's first) in
    ``workspace``, or reuse its finished result; with ``progress`` a status line on stderr follows
    the run's stages (the rig's ``watch``).  ``on_start`` is given the run directory and whether
    its finished result is reused, before the run starts."""
    measurement = measurement or experiment.measurements[0]
    rig = measurement.rig
    spec = trial.spec(
        experiment,
        measurement,
        values,
        build=liggghts.build_id(binary),
        preset=preset,
        template_dir=template_dir,
    )
    ws = Workspace(workspace)
    with ws:
        run_dir = ws.prepare(spec)
        done = read_result(run_dir)
        if on_start is not None:
            on_start(run_dir, done is not None and not force)
        if done is not None and not force:
            return run_dir, done
        ws.archive_result(run_dir)
        timeout = timeout_s or experiment.timeout_s
        if not progress:
            return run_dir, execute_spec(run_dir, spec, binary, timeout_s=timeout, mpi=mpi)
        from concurrent.futures import ThreadPoolExecutor

        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        samples = max(1, rig.progress_total(rig.plan_from_spec(spec)))
        columns = [
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[stage]}"),
            TimeElapsedColumn(),
        ]
        with ThreadPoolExecutor(1) as pool, Progress(*columns, console=Console(stderr=True)) as bar:
            task = bar.add_task(f"{rig.label or rig.name} run", total=samples, stage="rendering")
            cancel = threading.Event()
            future = pool.submit(
                execute_spec, run_dir, spec, binary, timeout_s=timeout, mpi=mpi, cancel=cancel
            )
            try:
                while not future.done():
                    try:
                        stage, done_samples = rig.watch(run_dir)
                    except (
                        Exception
                    ):  # a half-written output file: the display waits, the run goes on
                        stage, done_samples = "running", 0
                    bar.update(task, completed=done_samples, stage=stage)
                    time.sleep(0.5)
            except BaseException:
                # Ctrl-C: stop LIGGGHTS; the run keeps no result and runs again next time
                cancel.set()
                raise
            bar.update(task, completed=samples, stage="done")
            return run_dir, future.result()
