"""The dosing deck's fastest-particle check: a discharge that throws a body faster than anything can
fall in the deck fails, with the reason."""

import json

import pytest

from calib.material.properties import Material
from calib.material.timestep import Numerics
from calib.rigs.dosing.run import RAW, dosing_spec, max_speed, parse, plan_from_spec
from calib.runs import liggghts

HEADER = (
    "# time_s atoms outlet_mass_kg outlet_count sink_mass_kg sink_count wheel_fx_N wheel_fy_N "
    "wheel_fz_N "
    "wheel_ty_Nm floor_fx_N floor_fy_N floor_fz_N max_particle_speed_m_s\n"
)


def fake_run(tmp_path, speeds):
    spec = dosing_spec(
        Material.build("hertz_sjkr2", {}), build="fake", speed_rpm=60, time_s=1, preset="tiny"
    )
    (tmp_path / liggghts.SCREEN).write_text("CALIB done\n")
    rows = "".join(
        f"{0.02 * (k + 1)} 600 0 0 0 0 0 0 0 0 0 0 0 {v}\n" for k, v in enumerate(speeds)
    )
    (tmp_path / RAW).write_text(HEADER + rows)
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    return spec


def test_a_body_faster_than_free_fall_fails_the_run(tmp_path):
    spec = fake_run(tmp_path, [0.3, 0.5])
    limit = max_speed(plan_from_spec(spec))
    assert 1.0 < limit < 5.0  # free fall over the tiny deck's height plus the rim, with the margin
    ok = parse(tmp_path, spec)
    assert ok["status"] == "ok" and ok["max_speed_m_s"] == 0.5
    spec = fake_run(tmp_path, [0.3, 1.2 * limit])
    bad = parse(tmp_path, spec)
    assert bad["status"] == "failed"
    assert "the contact model went unstable at this time step" in bad["reason"]
    assert bad["max_speed_m_s"] == 1.2 * limit


def test_a_run_planned_by_another_version_is_not_analysed_with_todays_plan(tmp_path):
    import pytest

    from calib.errors import CalibError
    from calib.rigs.dosing.run import analyse_run
    from calib.runs.spec import normalise

    spec = normalise(fake_run(tmp_path, [0.3]))
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    (tmp_path / liggghts.SCREEN).write_text("CALIB done\n")
    with pytest.raises(
        CalibError, match="discharge"
    ):  # the plan calib makes: gets as far as the missing marker
        analyse_run(tmp_path)
    spec["plan"]["timestep_s"] = 1.3e-5  # a step another time-step rule plans
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    with pytest.raises(CalibError, match=r"planned by another calib version \(.*timestep_s"):
        analyse_run(tmp_path)


def test_a_plan_that_differs_in_the_twelfth_digit_only_is_todays(tmp_path):
    """A plan derived again from a spec's rounded material may differ from the stored one in its
    twelfth significant digit (a damping bound, 6.99625703122e-06 against ...121e-06): the same
    plan, analysed."""
    import pytest

    from calib.errors import CalibError
    from calib.rigs.dosing.run import analyse_run
    from calib.runs.spec import normalise

    spec = normalise(fake_run(tmp_path, [0.3]))
    step = spec["plan"]["timestep_s"]
    spec["plan"]["timestep_s"] = float(f"{step * (1 + 1e-11):.12g}")
    assert spec["plan"]["timestep_s"] != step
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    (tmp_path / liggghts.SCREEN).write_text("CALIB done\n")
    with pytest.raises(CalibError, match="discharge"):  # past the plan's check
        analyse_run(tmp_path)


def test_another_particle_size_keeps_the_powder_volume_and_converts_bonds_at_that_size():
    """``--sphere-radius-mm``: the quick wheel with the calibration rigs' 1 mm spheres inserts the
    preset's powder volume in fewer bodies, and a stress Bond number becomes its SI value at the
    size the run's particles have; the preset's own size keeps the spec it always had."""
    from calib.rigs import get_rig

    rig = get_rig("dosing_wheel")
    material = Material.build("eepa", {"pull_off_bond": 0.1})

    def spec(radius):
        s = rig.settings("quick", sphere_radius=radius)
        return rig.spec(s, material, preset="quick", seed=1, numerics=Numerics(), build="fake")

    own, big = spec(None), spec(1.0e-3)
    assert "sphere_radius" not in own["dosing"]  # the preset's size: the id it always had
    assert big["dosing"]["sphere_radius"] == 1.0e-3
    p_own, p_big = plan_from_spec(own), plan_from_spec(big)
    assert p_own.n_particles == 3000 and p_own.sphere_radius == 0.7e-3
    # (0.7 / 1)^3 of the bodies, each (1 / 0.7)^3 the volume: the same powder volume
    assert p_big.n_particles == round(3000 * 0.7**3)
    assert (
        abs(p_big.n_particles * p_big.particle_volume / (3000 * p_own.particle_volume) - 1) < 1e-3
    )
    assert p_big.summary()["sphere_radius_mm"] == 1.0
    # the pull-off force scales with the particle's area: (1 / 0.7)^2 between the two sizes
    f_own, f_big = (p.material["pull_off_force"] for p in (p_own, p_big))
    assert f_big / f_own == pytest.approx((1 / 0.7) ** 2, rel=1e-9)


def test_a_particle_size_out_of_range_is_refused_in_one_line(tmp_path, capsys):
    from calib.cli import main

    code = main(
        [
            "dosing",
            "run",
            "experiments/quickstart",
            "--sphere-radius-mm",
            "0",
            "--workspace",
            str(tmp_path / "ws"),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "--sphere-radius-mm" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "ws").exists()


def test_the_presets_own_size_is_the_presets_run_and_a_prediction_has_a_directory_per_size():
    """Asked for by its value, a preset's own sphere size is the preset's run (the same spec and
    run id, the same prediction directory); another size gets a directory of its own, so that a
    prediction at the calibration's 1 mm and one at the quick preset's 0.7 mm never mix."""
    from pathlib import Path

    from calib.rigs import get_rig
    from calib.study.dosing import prediction_dir

    rig = get_rig("dosing_wheel")
    assert rig.settings("tiny", sphere_radius=1.0e-3).sphere_radius is None
    assert rig.settings("quick", sphere_radius=0.7e-3).sphere_radius is None
    assert rig.settings("quick", sphere_radius=1.0e-3).sphere_radius == 1.0e-3
    ws = Path("ws")
    assert prediction_dir(ws, "quick") == ws / "predict" / "dosing_quick"
    assert prediction_dir(ws, "quick", 1.0e-3) == ws / "predict" / "dosing_quick_r1mm"
