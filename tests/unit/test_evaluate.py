"""calib evaluate: a table of points run as trials (a fake backend answering from the material), and
its input errors."""

from __future__ import annotations

import re
from concurrent.futures import Future
from pathlib import Path

import pandas as pd
import pytest

from calib.cli import main
from calib.config.experiment import load_experiment
from calib.errors import CalibError
from calib.runs.spec import run_id
from calib.runs.workspace import RESULT, atomic_write_json
from calib.study import trial as trials
from calib.study.evaluate import evaluate, read_points

QUICKSTART = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"


class MaterialBackend:
    """BFE and bulk density from the friction: the measured values at friction 0.5, else off by the
    friction's distance; a run at friction 0.8 fails."""

    jobs = 1

    def __init__(self, targets):
        self.targets = targets
        self.submitted = 0

    def submit(self, run_dir, spec, *, binary, timeout_s, mpi):
        self.submitted += 1
        mu = spec["material"]["friction"]
        t = self.targets
        result = {
            "status": "ok",
            "reason": None,
            "run_id": run_id(spec),
            "bfe_mJ": t["bfe_mJ"] * (1 + 2 * (mu - 0.5)),
            "bulk_density_g_ml": t["bulk_density_g_ml"],
            "torque_curve": {k: v for k, v in t.items() if k.startswith("torque_")},
        }
        if mu > 0.75:  # the third point
            result = {
                "status": "failed",
                "reason": "1 particles were lost during the descent",
                "run_id": run_id(spec),
            }
        atomic_write_json(Path(run_dir) / RESULT, result)
        fut: Future = Future()
        fut.set_result(result)
        return fut

    def cancel(self):
        pass

    def close(self):
        pass


def _points(tmp_path, rows, name="points.csv") -> Path:
    path = tmp_path / name
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def _rows(frictions):
    return [
        {
            "friction": f,
            "friction_wall": 0.3,
            "rolling_friction": 0.1,
            "cohesion_energy_density": 10,
        }
        for f in frictions
    ]


def test_each_point_is_a_trial_with_its_errors_and_verdict(tmp_path, binary):
    exp = load_experiment(QUICKSTART)
    points = read_points(exp, _points(tmp_path, _rows([0.5, 0.7, 0.8])))
    assert points[0]["cohesion_energy_density"] == pytest.approx(10e3)  # kJ/m3 in the file, SI here
    backend = MaterialBackend(trials.targets(exp))
    table = evaluate(exp, tmp_path / "ws", points, binary=binary, backend=backend, progress=False)
    assert list(table["friction"]) == [0.5, 0.7, 0.8]
    assert list(table["status"]) == ["ok", "ok", "failed"]
    assert table["bfe_error"].iloc[0] == pytest.approx(0.0, abs=1e-9)
    assert table["bfe_error"].iloc[1] == pytest.approx(0.4)
    # the quickstart's BFE tolerance is below 40 %
    assert (
        exp.tolerances["bfe"] < 0.4
    )  # so the second point misses its BFE and the first meets everything
    assert list(table["meets_targets"]) == [True, False, False]
    assert table["score"].iloc[1] == pytest.approx(0.4 / exp.tolerances["bfe"])
    assert table["reason"].iloc[2] == "1 particles were lost during the descent"
    assert (tmp_path / "ws" / "evaluations.csv").is_file()
    # again: every run has its result, nothing is submitted
    again = MaterialBackend(trials.targets(exp))
    evaluate(exp, tmp_path / "ws", points, binary=binary, backend=again, progress=False)
    assert again.submitted == 0


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        (
            [{"friction": 0.5}],
            "no column for friction_wall, rolling_friction, cohesion_energy_density",
        ),
        (_rows([0.9]), "0.9 lies outside the parameter's range [0.2, 0.8]"),
        (_rows(["a lot"]), "'a lot' is not a number"),
    ],
)
def test_bad_points_name_the_file_and_the_field(tmp_path, rows, message):
    exp = load_experiment(QUICKSTART)
    path = _points(tmp_path, rows)
    with pytest.raises(CalibError, match=re.escape(message)) as err:
        read_points(exp, path)
    assert str(path) in str(err.value)


def test_the_command_refuses_bad_points_with_exit_2_and_writes_nothing(tmp_path, capsys):
    path = _points(tmp_path, _rows([0.1]))
    code = main(["evaluate", str(QUICKSTART), str(path), "--workspace", str(tmp_path / "ws")])
    err = capsys.readouterr().err
    assert code == 2
    assert "points.csv" in err and "friction (line 2)" in err and "Traceback" not in err
    assert not (tmp_path / "ws").exists()


def test_the_columns_of_posterior_csv_are_read_by_their_labels(tmp_path):
    """posterior.csv names a parameter with a unit by its label (cohesion_energy_density_kJ_m3):
    calib evaluate takes its samples as they are."""
    exp = load_experiment(QUICKSTART)
    rows = [{exp.space[n].label: v for n, v in row.items()} for row in _rows([0.5, 0.7])]
    assert "cohesion_energy_density_kJ_m3" in rows[0]
    points = read_points(exp, _points(tmp_path, rows, "posterior.csv"))
    assert [p["friction"] for p in points] == [0.5, 0.7]
    assert points[1]["cohesion_energy_density"] == pytest.approx(10e3)
