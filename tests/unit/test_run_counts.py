"""Every command counts runs the same way: distinct simulations, one per run directory."""

from __future__ import annotations

import io
import shutil

from rich.console import Console

from calib.calibrate.loop import optimise
from calib.config.experiment import load_experiment
from calib.runner.batch import tally
from calib.study.screening import run_plackett_burman


def test_tally_counts_a_run_directory_once(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    count = tally([a, b, a, tmp_path / "c"], [{"status": "ok"}, {"status": "failed"}, None, None])
    # the first result of a directory listed twice is its result
    assert (count.total, count.ok, count.failed) == (3, 1, 1)
    assert str(count) == "2/3 1 ok 1 failed"


def progress_of(run) -> str:
    out = io.StringIO()
    run(Console(file=out, width=200, force_terminal=False))
    return out.getvalue()


def test_screening_and_calibration_count_the_same_design_alike(
    tmp_path, quickstart, binary, fake_backend
):
    """The quickstart's 12-row design has two rows that coincide on its four parameters: one
    simulation, counted once by the screening as by the calibration."""
    shutil.copytree(quickstart, tmp_path / "exp")
    exp = load_experiment(tmp_path / "exp")
    truth = [0.2, -0.1, 0.0, 0.3]
    shown = progress_of(
        lambda console: run_plackett_burman(
            exp,
            tmp_path / "pb",
            binary=binary,
            backend=fake_backend(exp, truth, raise_for={3}),
            console=console,
        )
    )
    assert "11/11" in shown and "10 ok 1 failed" in shown, shown
    shown = progress_of(
        lambda console: optimise(
            exp,
            tmp_path / "opt",
            binary=binary,
            backend=fake_backend(exp, truth, raise_for={3}),
            console=console,
            max_runs=11,
        )
    )
    assert "11/11" in shown and "10 ok 1 failed" in shown, shown
