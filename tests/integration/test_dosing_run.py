"""A real tiny dosing-wheel run (about 25 s on one core)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.cli import main
from calib.errors import CalibError
from calib.material.properties import Material
from calib.rigs.dosing.analysis import read_raw
from calib.rigs.dosing.run import analyse_run, max_speed, plan_from_spec
from calib.study.calibrated import load_material_toml, material_source
from calib.study.dosing import run_dosing

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@pytest.mark.liggghts
def test_tiny_dosing_run_doses_and_conserves_mass(tmp_path, liggghts_bin, capsys):
    """A real dosing run on the Dask backend (a one-worker LocalCluster), resumed afterwards on the
    local one: the runner treats it like any other run."""
    from calib.runner.backends.dask import DaskBackend
    from calib.runner.backends.local import LocalBackend

    material = Material.build("hertz_sjkr2", {"youngs_modulus": 5e6, "restitution": 0.5})
    kwargs = dict(
        speed_rpm=60.0,
        time_s=1.0,
        preset="tiny",
        workspace=tmp_path,
        binary=liggghts_bin,
        timeout_s=600,  # a guard against a hung run, not a speed check (loaded: over 85 s)
    )
    dask = DaskBackend.local(n_workers=1, threads_per_worker=1)
    try:
        [(run_dir, result)] = run_dosing(material, backend=dask, **kwargs)
    finally:
        dask.close()
    assert result["status"] == "ok", result["reason"]
    # asked again: the finished result, not a second simulation
    local = LocalBackend(1)
    try:
        assert run_dosing(material, backend=local, **kwargs) == [(run_dir, result)]
    finally:
        local.close()
    assert result["particles_inserted"] >= 0.9 * result["particles_planned"]
    # no particle is lost except through the outlet (and the sink below the floor, which counts
    # them)
    assert result["lost_particles"] == 0
    assert (
        0
        < result["max_speed_m_s"]
        < max_speed(plan_from_spec(json.loads((run_dir / "spec.json").read_text())))
    )
    # in the system + deleted by the sink = inserted
    assert abs(result["mass_balance_error"]) < 1e-4
    raw = read_raw(run_dir / "dosing_raw.txt")
    out = raw["outlet_mass_kg"].to_numpy()
    assert np.all(np.diff(out) >= 0)
    assert out[-1] > out[0] and result["mass_out_g"] > 0.1 * result["mass_inserted_g"]
    # what fell off the floor had passed the outlet first
    assert raw["sink_mass_kg"].iloc[-1] <= raw["outlet_mass_kg"].iloc[-1]

    summary = analyse_run(run_dir)
    flow = pd.read_csv(run_dir / "analysis" / "flow_rate.csv")
    dt = np.diff(np.r_[0.0, flow["time_s"]])
    assert float((flow["flow_rate_g_s"] * dt).sum()) == pytest.approx(
        summary["mass_out_g"], rel=1e-6
    )
    # the run's summary and the analysis give one mean flow rate
    assert result["mean_flow_rate_g_s"] == pytest.approx(summary["mean_flow_rate_g_s"], rel=1e-9)
    bins = pd.read_csv(run_dir / "analysis" / "bin_mass.csv")
    assert bins.iloc[0, 2:].min() > 0  # every dose unit holds powder at the start of discharge
    assert summary["floor_covered_area_mm2"] > 0
    for name in ("bin_mass", "flow_rate", "floor_contacts", "layer_force"):
        assert (run_dir / "analysis" / f"{name}.png").is_file()
    # the command prints each bin's reduction rates, as bin_reduction.csv holds them
    capsys.readouterr()
    assert main(["dosing", "analyse", str(run_dir)]) == 0
    out = capsys.readouterr().out
    assert "first pass %" in out
    for row in pd.read_csv(run_dir / "analysis" / "bin_reduction.csv").itertuples():
        assert f"{row.reduction_rate_pct:.1f}" in out and f"{row.net_change_pct:.1f}" in out


def test_material_toml_errors_name_file_and_field(tmp_path):
    p = tmp_path / "calibrated.toml"
    p.write_text('contact_model = "hertz_sjkr2"\n[material]\nfriction = 0.4\ndensity = "heavy"\n')
    with pytest.raises(CalibError) as exc:
        load_material_toml(p)
    assert str(p) in str(exc.value) and "material.density" in str(exc.value)
    p.write_text('contact_model = "eepa"\n[material]\nfriction = 9.0\n')
    with pytest.raises(CalibError, match="friction"):
        load_material_toml(p)
    p.write_text('contact_model = "eepa"\n[material]\nfriction = 0.3\nplasticity_ratio = 4\n')
    m = load_material_toml(p)
    assert m.model == "eepa" and m["friction"] == 0.3 and m["plasticity_ratio"] == 4.0


def test_dosing_seed_is_the_insertion_seed_and_is_checked(tmp_path, monkeypatch, capsys):
    """``calib dosing run --seed N`` makes a replicate: the same physics, another insertion (its own
    run directory); ``--replicates K`` runs seeds N .. N+K-1, each once (a finished run is resumed);
    a bad seed is one line naming --seed, exit 2."""
    import calib.runner.backends.local as backends
    from calib.runner.execute import record_failure

    exe = tmp_path / "fake-liggghts"
    exe.write_text("#!/bin/sh\necho 'LIGGGHTS (Version fake)'\n")
    exe.chmod(0o755)
    toml = tmp_path / "calibrated.toml"
    toml.write_text('contact_model = "hertz_sjkr2"\n[material]\nfriction = 0.4\n')
    seen = []

    def fake(run_dir, spec, binary, **kw):
        seen.append((run_dir, spec))
        return record_failure(run_dir, spec, RuntimeError("not run (test)"))

    monkeypatch.setattr(backends, "execute_spec", fake)
    for seed in (None, 7):
        run_dosing(
            material_source(toml),
            speed_rpm=None,
            time_s=None,
            preset="tiny",
            workspace=tmp_path / "ws",
            binary=str(exe),
            timeout_s=10,
            seed=seed,
        )
    (dir_1, spec_1), (dir_7, spec_7) = seen
    assert (spec_1["seed"], spec_7["seed"]) == (1, 7) and dir_1 != dir_7
    capsys.readouterr()
    # seeds 6, 7, 8: 7 is done (a recorded failure is a result), so 6 and 8 run
    assert (
        main(
            [
                "dosing",
                "run",
                "--material",
                str(toml),
                "--seed",
                "6",
                "--replicates",
                "3",
                "--liggghts",
                str(exe),
                "--workspace",
                str(tmp_path / "ws"),
                "--no-progress",
            ]
        )
        == 1
    )  # the runs "failed"
    assert sorted(s["seed"] for _, s in seen[2:]) == [6, 8]
    out = capsys.readouterr().out
    assert out.count("run directory") == 3 and out.count("not run (test)") == 3
    assert (
        main(["dosing", "run", "--material", str(toml), "--seed", "-1", "--liggghts", str(exe)])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seed" in err[0] and "Traceback" not in err[0]
    assert (
        main(
            ["dosing", "run", "--material", str(toml), "--replicates", "0", "--liggghts", str(exe)]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--replicates" in err[0]


@pytest.mark.liggghts
def test_dosing_predict_runs_posterior_points_and_resumes(tmp_path, liggghts_bin, capsys):
    """``calib dosing predict`` on a three-row posterior of the quickstart: two samples (rows 1 and
    2 with seed 3; row 1 is the median in every parameter) and two replicates at the median, the
    first of which is row 1's run: three real dosing runs, each analysed.  A rerun simulates
    nothing."""
    ws = tmp_path / "ws"
    ws.mkdir()
    pd.DataFrame(
        {
            "friction": [0.5, 0.6, 0.7],
            "friction_wall": [0.25, 0.3, 0.35],
            "rolling_friction": [0.08, 0.1, 0.12],
            "cohesion_energy_density_kJ_m3": [12.0, 15.0, 18.0],
        }
    ).to_csv(ws / "posterior.csv", index=False)
    argv = [
        "dosing",
        "predict",
        str(EXPERIMENTS / "quickstart"),
        "--workspace",
        str(ws),
        "--samples",
        "2",
        "--seed",
        "3",
        "--replicates",
        "2",
        "--time-s",
        "0.5",
        "--jobs",
        "2",
        "--liggghts",
        liggghts_bin,
        "--no-progress",
    ]
    capsys.readouterr()
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0, out
    assert "samples         2 ok, 0 failed" in out and "bodies_out             median" in out
    folder = ws / "predict" / "dosing_tiny"
    table = pd.read_csv(folder / "predictive.csv")
    reps = pd.read_csv(folder / "replicates.csv")
    assert list(table["posterior_row"]) == [1, 2] and (table["status"] == "ok").all()
    assert list(reps["insertion_seed"]) == [1, 2] and (reps["status"] == "ok").all()
    assert reps["run_id"].iloc[0] == table["run_id"].iloc[0]
    assert len(list((ws / "runs").iterdir())) == 3
    for row in table.itertuples():
        run = ws / "runs" / row.run_id
        spec = json.loads((run / "spec.json").read_text())
        assert spec["dosing"]["time_s"] == 0.5
        # the table's figures are the run's own analysis and result
        result = json.loads((run / "result.json").read_text())
        assert row.bodies_out == pytest.approx(result["particles_out"], abs=1e-6)
        flow = pd.read_csv(run / "analysis" / "flow_rate.csv")
        assert row.mass_out_g == pytest.approx(flow["outlet_mass_g"].iloc[-1], rel=1e-9)
        assert row.bodies_out > 0 and row.floor_covered_area_mm2 >= 0
    spec = json.loads((ws / "runs" / table["run_id"].iloc[1] / "spec.json").read_text())
    assert spec["material"]["friction"] == pytest.approx(0.7)
    record = json.loads((folder / "predictive.json").read_text())
    assert record["target"] == "dosing_wheel" and record["preset"] == "tiny"
    # the calibration's particle size (the tiny calibration preset's 1 mm), the tiny wheel's own
    assert record["sphere_radius_mm"] == 1.0 and "sphere_radius" not in spec["dosing"]
    e = record["observables"]["bodies_out"]
    assert e["predictive"]["n"] == 2 and e["runs"]["replicates"] == 2
    assert (folder / "predictive.png").is_file()
    before = sorted(p.name for p in (ws / "runs").iterdir())
    assert main(argv) == 0
    assert sorted(p.name for p in (ws / "runs").iterdir()) == before
    assert pd.read_csv(folder / "predictive.csv").equals(table)


def test_dosing_predict_refuses_bad_input_before_running(tmp_path, capsys):
    """No posterior, one sample, nothing to run: one line naming what is wrong, exit 2, nothing
    written."""
    ws = tmp_path / "ws"
    base = ["dosing", "predict", str(EXPERIMENTS / "quickstart"), "--workspace", str(ws)]
    for extra, what in (
        ([], "posterior.csv"),
        (["--samples", "1"], "--samples"),
        (["--samples", "0", "--replicates", "0"], "nothing to run"),
        (["--replicates", "1"], "--replicates"),
    ):
        capsys.readouterr()
        assert main([*base, *extra, "--liggghts", "/bin/true"]) == 2
        err = capsys.readouterr().err.strip()
        assert what in err and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert not (ws / "predict").exists() and not (ws / "runs").exists()
