"""Experiments with several measurements (``[[measurements]]``): the file, the trials, the loop.

A trial is one parameter point with one run per measurement; its columns carry the measurement's
name.  The loop runs on the fake backend (``fake_backend`` of tests/conftest.py: synthetic FT4
results, counted submissions): the driver's logic, not the physics.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.calibrate.loop import optimise
from calib.config.experiment import load_experiment
from calib.errors import CalibError
from calib.runs.spec import run_id
from calib.study import trial as trials

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


TWO = """
[[measurements]]
name = "fast"
[measurements.measured]
curve = "measured_ft4.csv"
bulk_density_g_ml = 1.271

[[measurements]]
name = "slow"
[measurements.ft4]
tip_speed_mm_s = 50
[measurements.measured]
curve = "measured_ft4.csv"
[measurements.targets]
bfe_tolerance = 0.3
"""


@pytest.fixture
def two_measurements(tmp_path, quickstart):
    def make(extra: str = TWO, drop_measured: bool = True) -> Path:
        """The quickstart with its [measured] table replaced by ``extra``."""
        exp = tmp_path / "two"
        shutil.copytree(quickstart, exp)
        text = (exp / "experiment.toml").read_text()
        if drop_measured:
            head, _, rest = text.partition("[measured]")
            # drop the [measured] table (it is the last one in the quickstart)
            text = head
        (exp / "experiment.toml").write_text(text + extra)
        return exp

    return make


def test_a_single_measured_table_is_one_unnamed_measurement(quickstart, build):
    exp = load_experiment(quickstart)
    assert [m.name for m in exp.measurements] == [""]
    assert exp.response_names == exp.measurements[0].rig.response_names()
    assert trials.trial_id(trials.specs(exp, exp.values_at(), build=build)) == run_id(
        trials.first_spec(exp, exp.values_at(), build=build)
    )


def test_measurements_are_parts_with_their_own_settings_data_and_tolerances(
    two_measurements, quickstart, build
):
    exp = load_experiment(two_measurements())
    names = [m.name for m in exp.measurements]
    assert names == ["fast", "slow"]
    fast, slow = exp.measurements
    assert fast.settings.tip_speed == pytest.approx(
        0.1
    ) and slow.settings.tip_speed == pytest.approx(0.05)
    # the top-level [ft4] is shared; a measurement's own table overrides it
    assert slow.settings.helix_angle_deg == fast.settings.helix_angle_deg == -5.0
    # [targets] of the file (bfe 0.25) under each measurement's own (slow: 0.3)
    assert exp.tolerances["fast.bfe"] == 0.25 and exp.tolerances["slow.bfe"] == 0.3
    assert fast.measured.bulk_density_g_ml == 1.271 and slow.measured.bulk_density_g_ml is None
    targets = trials.targets(exp)
    assert "fast.bulk_density_g_ml" in targets and "slow.bulk_density_g_ml" not in targets
    assert targets["fast.bfe_mJ"] == pytest.approx(targets["slow.bfe_mJ"])  # the same curve
    # one run per measurement; other tip speed, other physics, other run
    specs = trials.specs(exp, exp.values_at(), build=build)
    assert [s["ft4"]["tip_speed"] for s in specs] == pytest.approx([0.1, 0.05])
    assert len({run_id(s) for s in specs}) == 2
    assert trials.trial_id(specs) not in {run_id(s) for s in specs}
    # the fast measurement is the single-measurement experiment's run: shared physics, one run
    single = load_experiment(quickstart)
    assert run_id(specs[0]) == run_id(trials.first_spec(single, single.values_at(), build=build))


def test_a_trial_scores_its_worst_measurement(quickstart):
    exp = load_experiment(quickstart)
    row = {"bfe_mJ": 1.1, "bulk_density_g_ml": 1.0}
    assert trials.score(
        exp,
        trials.errors(exp, row, {"bfe_mJ": 1.0, "bulk_density_g_ml": 1.0}),
        {"bfe": 0.2, "bulk_density": 0.02, "torque_nrmse": 0.5},
    ) == pytest.approx(0.5)


def test_trial_errors_and_score_cover_every_measurement(two_measurements):
    exp = load_experiment(two_measurements())
    row = {"fast.bfe_mJ": 1.1, "fast.bulk_density_g_ml": 1.0, "slow.bfe_mJ": 1.6}
    targets = {"fast.bfe_mJ": 1.0, "fast.bulk_density_g_ml": 1.0, "slow.bfe_mJ": 1.0}
    errs = trials.errors(exp, row, targets)
    assert errs["fast.bfe_error"] == pytest.approx(0.1) and errs["slow.bfe_error"] == pytest.approx(
        0.6
    )
    assert trials.score(exp, errs, exp.tolerances) == pytest.approx(0.6 / 0.3)
    terms = trials.residual_terms(exp, targets, exp.tolerances, ["fast.bfe_mJ", "slow.bfe_mJ"])
    assert [(n, s) for n, _, s in terms] == [
        ("fast.bfe_mJ", pytest.approx(0.25)),
        ("slow.bfe_mJ", pytest.approx(0.3)),
    ]
    # a trial is ok only when every run is; the reason names the measurement
    ok = {"status": "ok", "bfe_mJ": 2.0, "bulk_density_g_ml": 1.2, "torque_curve": {}}
    bad = {"status": "failed", "reason": "a particle left"}
    r = trials.responses(exp, [ok, bad])
    assert (
        r["status"] == "failed"
        and r["reason"] == "slow: a particle left"
        and r["fast.bfe_mJ"] == 2.0
    )
    # two measurements of the same physics share one run: its wall time counts once
    timed = {**ok, "run_id": "abc", "wall_time_s": 20.0}
    assert trials.responses(exp, [timed, dict(timed)])["wall_time_s"] == 20.0


@pytest.mark.parametrize(
    "extra, field, message",
    [
        (
            TWO.replace('name = "slow"', 'name = "fast"'),
            "measurements[2].name",
            "names two measurements",
        ),
        (TWO.replace('name = "slow"', 'name = "2slow"'), "measurements[2].name", "a letter"),
        (
            TWO.replace("tip_speed_mm_s = 50", "tip_speed_mm_s = 5000"),
            "measurements[2].ft4.tip_speed_mm_s",
            "(0, 1000]",
        ),
        (
            TWO.replace("tip_speed_mm_s = 50", 'contact_model = "eepa"'),
            "measurements[2]",
            "one material",
        ),
        (
            TWO.replace("[measurements.targets]", "[measurements.targetz]"),
            "measurements[2].targetz",
            "unknown field",
        ),
        (
            TWO.replace(
                'curve = "measured_ft4.csv"\n[measurements.targets]',
                'curve = "nope.csv"\n[measurements.targets]',
            ),
            "measurements[2].measured.curve",
            "does not exist",
        ),
        ("\nmeasurements = 3\n", "measurements", "array of tables"),
    ],
)
def test_bad_measurements_name_the_field(two_measurements, extra, field, message):
    top_level = extra.startswith("\nmeasurements")
    path = two_measurements(extra if not top_level else "", drop_measured=True)
    if top_level:  # a top-level key: before the tables
        toml = path / "experiment.toml"
        toml.write_text("measurements = 3\n" + toml.read_text())
    with pytest.raises(CalibError) as exc:
        load_experiment(path)
    assert exc.value.field == field and message in exc.value.detail, str(exc.value)


def test_measured_and_measurements_together_are_refused(two_measurements):
    with pytest.raises(CalibError, match="not both") as exc:
        load_experiment(two_measurements(drop_measured=False))
    assert exc.value.field == "measured"


@pytest.fixture
def plotted(monkeypatch) -> dict[str, list[list[tuple[str, np.ndarray, np.ndarray]]]]:
    """What every figure saved meanwhile holds, by file name: per axes, each line's label and
    data."""
    from matplotlib.figure import Figure

    saved: dict = {}
    save = Figure.savefig

    def spy(fig, path, *args, **kwargs):
        saved[
            Path(path).name
            if Path(path).parent.name == "ws"
            else f"{Path(path).parent.name}/{Path(path).name}"
        ] = [
            [
                (
                    line.get_label(),
                    np.asarray(line.get_xdata(), dtype=float),
                    np.asarray(line.get_ydata(), dtype=float),
                )
                for line in ax.get_lines()
            ]
            for ax in fig.get_axes()
        ]
        return save(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return saved


def test_the_loop_calibrates_against_every_measurement(
    tmp_path, binary, fake_backend, two_measurements, plotted, png
):
    """history.csv has a row per trial and a column per measurement's error; the score is the worst
    one; each run is submitted once; calibrated.toml names the best trial's runs; each measurement's
    plot shows its best run's curves over the measured ones, the convergence plot every error."""
    exp = load_experiment(two_measurements())
    backend = fake_backend(exp, [0.2, -0.1, 0.0, 0.3])
    cal = optimise(
        exp, tmp_path / "ws", binary=binary, backend=backend, progress=False, max_runs=16
    )
    h = pd.read_csv(tmp_path / "ws" / "history.csv")
    for col in (
        "fast.bfe_mJ",
        "fast.bulk_density_g_ml",
        "slow.bfe_mJ",
        "fast.bfe_error",
        "slow.bfe_error",
        "fast.torque_nrmse",
        "slow.torque_nrmse",
        "score",
    ):
        assert col in h.columns, col
    assert (
        "slow.bulk_density_error" in h.columns and h["slow.bulk_density_error"].isna().all()
    )  # no target
    ok = h[h["status"] == "ok"]
    worst = ok[["fast.bfe_error", "slow.bfe_error"]].div([0.25, 0.3]).max(axis=1)
    assert (ok["score"] >= worst * (1 - 1e-8)).all()  # history.csv keeps 9 significant digits
    # two runs per trial (the tip speeds differ), each submitted once
    assert len(backend.submits) == 2 * h["run_id"].nunique() and max(backend.submits.values()) == 1
    data = tomllib.loads((tmp_path / "ws" / "calibrated.toml").read_text())
    assert len(data["run_ids"]) == 2 and all(
        (tmp_path / "ws" / "runs" / r / "result.json").is_file() for r in data["run_ids"]
    )
    assert {"fast.bfe_error", "slow.bfe_error"} <= set(data["fit"])
    for m, best in zip(exp.measurements, data["run_ids"], strict=True):
        # two panels, torque and force against the fraction of the traverse: the best run's curve
        # (its ft4.csv) over the measurement's measured curve
        image = png(tmp_path / "ws" / m.name / "calibration_curves.png", (9, 3.5), 120)
        assert image.share("C0", slice(0, 540)) > 1e-3  # the torque panel
        assert image.share("C0", slice(540, None)) > 1e-3  # the force panel
        simulated = pd.read_csv(tmp_path / "ws" / "runs" / best / "ft4.csv", comment="#")
        panels = plotted[f"{m.name}/calibration_curves.png"]
        for axes, column in zip(panels, ("torque_mNm", "force_N"), strict=True):
            labels = [label for label, _, _ in axes]
            assert labels == [f"simulated (best run {best[:8]})", "measured"]
            (_, x_sim, y_sim), (_, x_meas, y_meas) = axes
            assert y_sim == pytest.approx(simulated[column].to_numpy())
            assert y_meas == pytest.approx(m.measured.curve[column].to_numpy())
            assert x_sim[0] == x_meas[0] == 0 and x_sim[-1] == x_meas[-1] == 1  # top to bottom
    # every error of both measurements, run by run, each with its tolerance: six colours
    image = png(tmp_path / "ws" / "calibration_convergence.png", (6, 3.5), 120)
    assert all(image.share(f"C{k}") > 1e-4 for k in range(6))
    lines = plotted["calibration_convergence.png"][0]
    errors = list(exp.error_tolerances.items())
    assert [label for label, _, _ in lines[::2]] == [label for _, (_, label) in errors]
    for (_, x, y), (_, _, y_tol), (column, (key, _)) in zip(
        lines[::2], lines[1::2], errors, strict=True
    ):
        assert x.tolist() == h["run"].tolist()
        assert y == pytest.approx(h[column].clip(lower=1e-4).to_numpy(), nan_ok=True)
        assert y_tol.tolist() == [exp.tolerances[key]] * 2
    assert cal.best is not None
