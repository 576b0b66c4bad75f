"""The text edits of ``calib twin`` (no LIGGGHTS): the user's experiment.toml keeps its comments."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from calib.config.experiment import load_experiment
from calib.parameters import Parameter, ParameterSpace
from calib.resources import data_dir
from calib.study.twin import truth_toml, twin_experiment_toml

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

COMMENTED = """\
# Powder batch 7, our lab.  name below is the experiment's name
name = "batch7"  # keep it short
description = "a cohesive powder"
deck = "ft4_bfe"
preset = "tiny"
seed = 1

[ft4]
vessel_bore_mm = 25  # the 25 mm vessel
tip_speed_mm_s = 100
particle_shape = "bisphere"
aspect_ratio = 1.25
contact_model = "hertz_sjkr2"

[material]
# fixed properties, measured by the supplier
density = 2500  # kg/m3
youngs_modulus = { value = 5, unit = "MPa" }

[parameters.friction]
low = 0.2  # below this the bed does not hold
high = 0.8

[parameters.cohesion_energy_density]
low = 1
high = 50
unit = "kJ/m3"
scale = "log"

[measured]
# FT4 export of 2024-03-01
source = "FT4 lab export"
bulk_density_g_ml = 1.3
bfe_mJ = 3.0
curve = "lab.csv"

# tolerances agreed with the client
[targets]
bfe_tolerance = 0.25  # the tiny deck's own scatter
"""
TWIN_MEASURED = {
    "source": "twin: calib twin of batch7, run 0123456789abcdef (truth.toml)",
    "bulk_density_g_ml": 1.2676739999999995,
    "curve": "measured_ft4.csv",
}
NOTE = ("TWIN TARGET written by calib twin",)


def _experiment_dir(tmp_path, text):
    d = tmp_path / "twin7"
    d.mkdir()
    shutil.copy(data_dir("experiments") / "quickstart" / "measured_ft4.csv", d / "measured_ft4.csv")
    (d / "experiment.toml").write_text(text)
    return d


def test_twin_edit_keeps_the_comments_and_replaces_measured_and_name(tmp_path):
    out = twin_experiment_toml(COMMENTED, "twin7", TWIN_MEASURED, NOTE)
    # every line outside [measured] is kept as written, comments included (only name changed)
    before, _, after = COMMENTED.partition("[measured]\n")
    expected_before = before.replace(
        'name = "batch7"  # keep it short', 'name = "twin7"  # keep it short'
    )
    assert out.startswith(expected_before + "[measured]\n")
    assert out.endswith(
        "\n# tolerances agreed with the client\n[targets]\nbfe_tolerance = 0.25  # the tiny "
        "deck's own scatter\n"
    )
    measured_text = out[len(expected_before) :].split("# tolerances agreed")[0]
    assert measured_text == (
        "[measured]\n# TWIN TARGET written by calib twin\n"
        'source = "twin: calib twin of batch7, run 0123456789abcdef (truth.toml)"\n'
        "bulk_density_g_ml = 1.2676739999999995\n"
        'curve = "measured_ft4.csv"\n\n'
    )
    # the old measurement (its bfe_mJ, its comment) is gone
    assert "bfe_mJ" not in out and "FT4 export of 2024-03-01" not in out
    data = tomllib.loads(out)
    assert data["name"] == "twin7"
    assert data["measured"] == TWIN_MEASURED
    assert data["targets"] == {"bfe_tolerance": 0.25}
    exp = load_experiment(_experiment_dir(tmp_path, out))
    assert exp.name == "twin7"
    assert (
        exp.measurements[0].measured.bulk_density_g_ml == 1.2676739999999995
    )  # exact, not rounded
    assert exp.measurements[0].measured.bfe_mJ is None
    assert exp.measurements[0].measured.curve_path.name == "measured_ft4.csv"
    assert exp.space.names == ["friction", "cohesion_energy_density"]


def test_twin_edit_adds_name_and_measured_where_there_were_none(tmp_path):
    text = (
        COMMENTED.replace('name = "batch7"  # keep it short\n', "").split("[measured]")[0].rstrip()
        + "\n"
    )
    out = twin_experiment_toml(text, "twin7", TWIN_MEASURED, NOTE)
    data = tomllib.loads(out)
    assert data["name"] == "twin7"
    assert list(data)[-1] == "measured" and data["measured"] == TWIN_MEASURED
    assert "# fixed properties, measured by the supplier" in out
    assert load_experiment(_experiment_dir(tmp_path, out)).name == "twin7"


def test_twin_edit_of_the_shipped_quickstart():
    text = (data_dir("experiments") / "quickstart" / "experiment.toml").read_text()
    out = twin_experiment_toml(text, "qs-twin", TWIN_MEASURED, NOTE)
    # the long comment of [targets] is untouched, [measured] stays last
    assert text.split("[measured]")[0].replace('name = "quickstart"', 'name = "qs-twin"') in out
    assert tomllib.loads(out)["measured"] == TWIN_MEASURED


def test_truth_toml_in_display_units_with_unit_comments():
    space = ParameterSpace(
        (
            Parameter("friction", 0.2, 0.8),
            Parameter(
                "cohesion_energy_density",
                1e3,
                5e4,
                unit="J/m3",
                scale="log",
                display_unit="kJ/m3",
                display_factor=1e3,
            ),
        )
    )
    values = {"friction": 0.1 + 0.2, "cohesion_energy_density": 12345.678901234567}
    result = {
        "bfe_mJ": 3.1943597287416146,
        "bulk_density_g_ml": 1.2676739999999995,
        "run_id": "0123456789abcdef",
    }
    text = truth_toml(
        space,
        values,
        result,
        insertion_seed=2,
        seed=1,
        main_responses=("bfe_mJ", "bulk_density_g_ml"),
    )
    data = tomllib.loads(text)
    assert data == {
        "parameters": {
            "friction": 0.30000000000000004,
            "cohesion_energy_density": 12.345678901234567,
        },
        "responses": {
            "bfe_mJ": 3.1943597287416146,
            "bulk_density_g_ml": 1.2676739999999995,
            "run_id": "0123456789abcdef",
            "insertion_seed": 2,
        },
    }
    assert "friction = 0.30000000000000004 # -\n" in text
    assert "cohesion_energy_density = 12.345678901234567 # kJ/m3\n" in text
    assert "insertion_seed = 2 # the calibration's runs use seed = 1\n" in text
    assert text.startswith("# the parameters of the twin simulation, in the experiment's units\n")


def test_make_twin_writes_the_edited_experiment_and_truth(tmp_path, monkeypatch):
    import pandas as pd

    from calib.study import twin

    source = _experiment_dir(
        tmp_path, COMMENTED.replace('curve = "lab.csv"', 'curve = "measured_ft4.csv"')
    )
    exp = load_experiment(source)
    run_dir = tmp_path / "ws" / "runs" / "0123456789abcdef"
    run_dir.mkdir(parents=True)
    curve = pd.DataFrame(
        {
            "height_mm": [30.0, 20.0, 10.0],
            "torque_mNm": [0.1, 0.2, 0.3],
            "force_N": [0.01, 0.02, 0.03],
            "extra": [1, 2, 3],
        }
    )
    curve.to_csv(run_dir / "ft4.csv", index=False)
    result = {
        "status": "ok",
        "run_id": "0123456789abcdef",
        "bfe_mJ": 3.1943597287416146,
        "bulk_density_g_ml": 1.2676739999999995,
    }
    seen = {}

    def fake_simulate(sample, values, workspace, binary, measurement=None, timeout_s=None, **kw):
        seen["seed"] = sample.seed
        return run_dir, result

    monkeypatch.setattr(twin, "simulate", fake_simulate)
    values = {"friction": 0.1 + 0.2, "cohesion_energy_density": 12345.678901234567}
    out, _ = twin.make_twin(exp, tmp_path / "batch7-twin", values, tmp_path / "ws", "liggghts")
    assert seen["seed"] == 2  # the experiment's seed + 1
    made = load_experiment(out)
    assert made.name == "batch7-twin"
    assert made.measurements[0].measured.bulk_density_g_ml == 1.2676739999999995
    assert made.measurements[0].measured.curve["torque_mNm"].tolist() == [0.1, 0.2, 0.3]
    text = (out / "experiment.toml").read_text()
    assert "# tolerances agreed with the client\n[targets]" in text and "# the 25 mm vessel" in text
    truth = tomllib.loads((out / "truth.toml").read_text())
    assert truth["parameters"] == {
        "friction": 0.30000000000000004,
        "cohesion_energy_density": 12.345678901234567,
    }
    assert (
        truth["responses"]["insertion_seed"] == 2
        and truth["responses"]["run_id"] == "0123456789abcdef"
    )
    assert sorted(p.name for p in out.iterdir()) == [
        "experiment.toml",
        "measured_ft4.csv",
        "truth.toml",
    ]


def test_a_twin_of_several_measurements_keeps_each_ones_keys(tmp_path, monkeypatch):
    """experiments/quickstart_cycle: three measurements of one run; the twin replaces each one's
    numbers with the run's, keeps only the keys each had, and simulates the shared run once."""
    import pandas as pd

    from calib.study import twin

    cycle = Path(__file__).resolve().parents[2] / "experiments" / "quickstart_cycle"
    exp = load_experiment(cycle)
    run_dir = tmp_path / "ws" / "runs" / "0123456789abcdef"
    run_dir.mkdir(parents=True)
    pd.DataFrame(
        {
            "height_mm": [11.0, 8.0, 5.0],
            "torque_mNm": [0.1, 0.2, 0.3],
            "force_N": [0.01, 0.02, 0.03],
            "time_s": [0, 1, 2],
        }
    ).to_csv(run_dir / "ft4.csv", index=False)
    result = {
        "status": "ok",
        "run_id": "0123456789abcdef",
        "bfe_mJ": 4.2,
        "bulk_density_g_ml": 1.25,
        "conditioned_bulk_density_g_ml": 1.31,
        "specific_energy_mJ_g": 0.3,
    }
    calls = []

    def fake_simulate(sample, values, workspace, binary, measurement=None, timeout_s=None, **kw):
        calls.append(sample.seed)
        return run_dir, result

    monkeypatch.setattr(twin, "simulate", fake_simulate)
    out, combined = twin.make_twin(
        exp, tmp_path / "cycle-twin", exp.values_at(), tmp_path / "ws", "liggghts"
    )
    made = load_experiment(out)
    by_name = {m.name: m.measured for m in made.measurements}
    assert by_name["bfe"].bulk_density_g_ml == 1.25 and by_name["bfe"].curve[
        "torque_mNm"
    ].tolist() == [0.1, 0.2, 0.3]
    assert by_name["bfe"].cycle == {}
    assert by_name["se"].cycle == {"specific_energy_mJ_g": 0.3} and by_name["se"].curve is None
    assert (
        by_name["cbd"].cycle == {"conditioned_bulk_density_g_ml": 1.31}
        and by_name["cbd"].bulk_density_g_ml is None
    )
    assert sorted(p.name for p in out.iterdir()) == ["bfe_ft4.csv", "experiment.toml", "truth.toml"]
    assert set(calls) == {2}  # the insertion seed: the experiment's + 1
    truth = tomllib.loads((out / "truth.toml").read_text())["responses"]
    assert (
        truth["bfe.bfe_mJ"] == 4.2
        and truth["bfe.specific_energy_mJ_g"] == 0.3
        and "se.bfe_mJ" not in truth
    )
    assert (
        truth["run_id"] == "0123456789abcdef"
        and combined["bfe.conditioned_bulk_density_g_ml"] == 1.31
    )


def test_a_twin_of_a_curve_given_as_lists_writes_the_twins_curve(tmp_path, monkeypatch):
    """A compressibility measurement whose curve was two lists beside an FT4 one: none of its keys
    is the twin's form (a CSV file), so it takes the twin's table whole and keeps its targets."""
    import pandas as pd

    from calib.rigs.compressibility.deck import stress_key
    from calib.study import twin

    src = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"
    exp_dir = tmp_path / "joint"
    shutil.copytree(src, exp_dir)
    text = (exp_dir / "experiment.toml").read_text()
    head, measured = text.split("[measured]")
    text = (
        head
        + '[[measurements]]\nname = "bfe"\n[measurements.measured]'
        + measured
        + '\n[[measurements]]\nname = "cps"\nrig = "compressibility"\n'
        "[measurements.compressibility]\n"
        "normal_stresses_kPa = [1, 2]\n[measurements.measured]\nnormal_stress_kPa = [1, 2]\n"
        "compressibility_pct = [3, 5]\n"
    )
    (exp_dir / "experiment.toml").write_text(text)
    exp = load_experiment(exp_dir)
    runs = {}
    for name in ("ft4", "cps"):
        run_dir = tmp_path / "ws" / "runs" / name
        run_dir.mkdir(parents=True)
        runs[name] = run_dir
    pd.DataFrame(
        {
            "height_mm": [11.0, 8.0, 5.0],
            "torque_mNm": [0.1, 0.2, 0.3],
            "force_N": [0.01, 0.02, 0.03],
            "time_s": [0, 1, 2],
        }
    ).to_csv(runs["ft4"] / "ft4.csv", index=False)
    pd.DataFrame({"normal_stress_kPa": [1.0, 2.0], "compressibility_pct": [4.0, 6.5]}).to_csv(
        runs["cps"] / "compressibility.csv", index=False
    )

    def fake_simulate(sample, values, workspace, binary, measurement=None, timeout_s=None, **kw):
        if measurement.rig_name == "compressibility":
            return runs["cps"], {
                "status": "ok",
                "run_id": "cps",
                stress_key(1000.0): 4.0,
                stress_key(2000.0): 6.5,
            }
        return runs["ft4"], {
            "status": "ok",
            "run_id": "ft4",
            "bfe_mJ": 4.2,
            "bulk_density_g_ml": 1.25,
        }

    monkeypatch.setattr(twin, "simulate", fake_simulate)
    out, _ = twin.make_twin(exp, tmp_path / "twin", exp.values_at(), tmp_path / "ws", "liggghts")
    made = load_experiment(out)
    cps = next(m for m in made.measurements if m.name == "cps")
    assert cps.measured.values == {stress_key(1000.0): 4.0, stress_key(2000.0): 6.5}
    assert (out / "cps_compressibility.csv").is_file()


def test_calib_twin_names_its_run_directory_and_counts_its_runs(tmp_path, monkeypatch, capsys):
    """The run directory and runs done / total, shown as the twin's run starts and ends."""
    import pandas as pd

    from calib.cli import main
    from calib.study import twin

    cycle = Path(__file__).resolve().parents[2] / "experiments" / "quickstart_cycle"
    run_dir = tmp_path / "ws" / "runs" / "0123456789abcdef"
    run_dir.mkdir(parents=True)
    pd.DataFrame(
        {"height_mm": [11.0, 8.0, 5.0], "torque_mNm": [0.1, 0.2, 0.3], "force_N": [0.01] * 3}
    ).to_csv(run_dir / "ft4.csv", index=False)
    result = {
        "status": "ok",
        "run_id": "0123456789abcdef",
        "bfe_mJ": 4.2,
        "bulk_density_g_ml": 1.25,
        "conditioned_bulk_density_g_ml": 1.31,
        "specific_energy_mJ_g": 0.3,
    }
    lines_at_start = []

    def fake_simulate(sample, values, workspace, binary, on_start=None, **kw):
        on_start(run_dir, bool(lines_at_start))  # the measurements share one run
        lines_at_start.append(capsys.readouterr().out)
        return run_dir, result

    monkeypatch.setattr(twin, "simulate", fake_simulate)
    monkeypatch.setenv("CALIB_LIGGGHTS", "/bin/true")
    out = tmp_path / "cycle-twin"
    args = ["twin", str(cycle), "--out", str(out), "--workspace", str(tmp_path / "ws")]
    assert main([*args, "--no-progress"]) == 0
    assert lines_at_start[0].splitlines() == [
        f"calib twin: quickstart_cycle into {out}, workspace {tmp_path / 'ws'}",
        f"twin run 1/3 (measurement bfe): {run_dir} (running)",
    ]
    assert lines_at_start[1].splitlines() == [
        "twin runs done 1/3 (the last one ok)",
        f"twin run 2/3 (measurement se): {run_dir} (reused, finished earlier)",
    ]
    assert capsys.readouterr().out.startswith("twin runs done 3/3 (the last one ok)\n")


def test_a_twin_of_k_replicates_is_their_mean_with_its_standard_errors(tmp_path, monkeypatch):
    import math

    import numpy as np
    import pandas as pd

    from calib.study import trial, twin

    source = _experiment_dir(
        tmp_path, COMMENTED.replace('curve = "lab.csv"', 'curve = "measured_ft4.csv"')
    )
    exp = load_experiment(source)
    torque = {2: [0.1, 0.2, 0.3], 3: [0.2, 0.4, 0.5], 4: [0.3, 0.3, 0.4]}
    density = {2: 1.20, 3: 1.26, 4: 1.29}
    seeds = []

    def fake_simulate(sample, values, workspace, binary, measurement=None, timeout_s=None, **kw):
        s = sample.seed
        seeds.append(s)
        run_dir = tmp_path / "ws" / "runs" / f"run{s}"
        run_dir.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(
            {
                "height_mm": [30.0, 20.0, 10.0],
                "torque_mNm": torque[s],
                "force_N": [0.01 * s, 0.02, 0.03],
            }
        ).to_csv(run_dir / "ft4.csv", index=False)
        return run_dir, {
            "status": "ok",
            "run_id": f"run{s}",
            "bfe_mJ": float(s),
            "bulk_density_g_ml": density[s],
        }

    monkeypatch.setattr(twin, "simulate", fake_simulate)
    out, result = twin.make_twin(
        exp,
        tmp_path / "mean-twin",
        {"friction": 0.5, "cohesion_energy_density": 1e4},
        tmp_path / "ws",
        "liggghts",
        replicates=3,
    )
    assert seeds == [2, 3, 4]
    made = load_experiment(out)
    m = made.measurements[0]
    # the curve is the replicates' mean point by point, the bulk density their mean
    assert m.measured.curve["torque_mNm"].tolist() == pytest.approx([0.2, 0.3, 0.4])
    assert m.measured.bulk_density_g_ml == pytest.approx(1.25)
    assert result["run_id"] == "run2, run3, run4" and "the mean of 3 runs" in m.measured.source
    # each response's standard error: the replicates' standard deviation over sqrt(3)
    se = np.std([1.20, 1.26, 1.29], ddof=1) / math.sqrt(3)
    assert m.uncertainty["bulk_density_g_ml"] == ("std", pytest.approx(se, rel=1e-5))
    assert m.uncertainty["bfe_mJ"] == ("std", pytest.approx(1 / math.sqrt(3), rel=1e-5))
    u = trial.target_uncertainty(made)
    assert u["bulk_density_g_ml"] == pytest.approx(se / 1.25, rel=1e-5)
    text = (out / "experiment.toml").read_text()
    assert "[measured.uncertainty]" in text and "# tolerances agreed with the client\n" in text
    assert sorted(p.name for p in out.iterdir()) == [
        "experiment.toml",
        "measured_ft4.csv",
        "truth.toml",
    ]


def test_replicate_seeds_that_reach_the_experiments_are_refused(tmp_path):
    from calib.errors import CalibError
    from calib.study import twin

    exp = load_experiment(
        _experiment_dir(
            tmp_path, COMMENTED.replace('curve = "lab.csv"', 'curve = "measured_ft4.csv"')
        )
    )
    with pytest.raises(CalibError, match="must differ from the experiment's seed"):
        twin.make_twin(
            exp, tmp_path / "t", {}, tmp_path / "ws", "x", insertion_seed=0, replicates=3
        )
    with pytest.raises(CalibError, match="at least 1"):
        twin.make_twin(exp, tmp_path / "t", {}, tmp_path / "ws", "x", replicates=0)


def test_a_mean_run_averages_the_rigs_twin_curves_and_leaves_the_others(tmp_path):
    """The rig's twin curves are averaged row by row (one of another length is refused); another
    CSV of a run, a profile over a bed of its own height, is not the twin's and is left out."""
    import pandas as pd

    from calib.errors import CalibError
    from calib.rigs import get_rig
    from calib.study.twin import mean_run

    rig = get_rig("compressibility")
    (curve,) = rig.twin_curves
    dirs = []
    for k, rows in enumerate((3, 5)):
        d = tmp_path / f"run{k}"
        d.mkdir()
        pd.DataFrame({"stress": [1.0, 2.0], "pct": [1.0 + k, 2.0 + k]}).to_csv(
            d / curve, index=False
        )
        pd.DataFrame({"z": range(rows)}).to_csv(d / "profile.csv", index=False)
        dirs.append(d)
    results = [{"run_id": f"r{k}", "status": "ok"} for k in range(2)]
    into, _, _ = mean_run(rig, dirs, results, tmp_path / "mean")
    assert pd.read_csv(into / curve)["pct"].tolist() == [1.5, 2.5]
    assert not (into / "profile.csv").exists()
    pd.DataFrame({"stress": [1.0], "pct": [1.0]}).to_csv(dirs[1] / curve, index=False)
    with pytest.raises(CalibError, match="differ in length"):
        mean_run(rig, dirs, results, tmp_path / "mean2")
