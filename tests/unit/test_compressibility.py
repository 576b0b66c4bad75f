"""The compressibility rig: its settings' checks, the measured curve's reading and interpolation,
the plan (forces, servo gains), and the parse of a hand-written run directory."""

import math
from pathlib import Path

import numpy as np
import pytest

from calib.config.experiment import load_experiment
from calib.errors import CalibError
from calib.rigs.compressibility import deck
from calib.rigs.compressibility.parse import parse
from calib.rigs.compressibility.rig import curve_targets, read_curve
from calib.rigs.compressibility.spec import plan_from_spec
from calib.runs import liggghts
from calib.study.trial import first_spec

BUILD = "LIGGGHTS (Version test build)"
SHIPPED = Path(__file__).resolve().parents[2] / "experiments" / "quickstart_compressibility"


def _experiment(tmp_path: Path, old: str = "", new: str = "") -> Path:
    for f in SHIPPED.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    text = (SHIPPED / "experiment.toml").read_text()
    if old:
        assert old in text
        text = text.replace(old, new, 1)
    (tmp_path / "experiment.toml").write_text(text)
    return tmp_path


def test_the_plan_presses_with_the_stress_times_the_bore():
    exp = load_experiment(SHIPPED)
    plan = plan_from_spec(first_spec(exp, exp.values_at(), build=BUILD))
    area = math.pi * 0.0125**2
    assert plan.forces[0] == pytest.approx(50 * area)  # the touch
    assert plan.forces[-1] == pytest.approx(15e3 * area)
    # kp = G F / vel_max: the same gain per newton at every step
    assert np.allclose(np.array(plan.gains) / np.array(plan.forces), plan.gains[0] / plan.forces[0])
    assert plan.piston_radius < plan.vessel.radius - 0.4 * plan.preset.sphere_radius
    rig = exp.measurements[0].rig
    assert list(rig.observables) == [
        deck.stress_key(s) for s in exp.measurements[0].settings.normal_stresses
    ]
    assert set(
        rig.targets(exp.measurements[0].measured, exp.measurements[0].settings, exp.preset)
    ) == set(rig.observables)  # the twin's curve covers every stress


def test_a_stiffer_hertz_material_or_a_shorter_step_gets_its_gain_by_the_rule():
    exp = load_experiment(SHIPPED)
    soft = exp.material(exp.values_at())
    g = deck.servo_gain(soft, 2e-5)
    assert g == pytest.approx(deck.SERVO_GAIN * 5e6 / soft["youngs_modulus"])
    assert deck.servo_gain(soft, 1e-5) == pytest.approx(2 * g)


def test_an_eepa_bed_is_pressed_at_a_fixed_low_gain_and_held_only_once_the_force_is_near(
    eepa_compressibility,
):
    hertz = load_experiment(SHIPPED)
    hp = plan_from_spec(first_spec(hertz, hertz.values_at(), build=BUILD))
    check = hp.preset.check_interval
    # Hertz: the hold speed binds at every step (the servo is fast: its P error there is under 1 %)
    assert hp.hold_dz == pytest.approx((hp.settings.hold_speed * check,) * len(hp.forces))
    eepa = load_experiment(eepa_compressibility)
    ep = plan_from_spec(first_spec(eepa, eepa.values_at({"plasticity_ratio": 10.0}), build=BUILD))
    per_newton = np.array(ep.gains) / np.array(ep.forces)
    assert np.allclose(per_newton[1:], deck.EEPA_PRESSING_GAIN / deck.EEPA_GAIN * per_newton[0])
    # the EEPA gains are fixed: neither k2/k1 nor the time step raises them (k2/k1 = 1.5 chattered)
    low = plan_from_spec(first_spec(eepa, eepa.values_at({"plasticity_ratio": 1.5}), build=BUILD))
    assert low.gains == pytest.approx(ep.gains)
    g_touch = ep.gains[0] * ep.settings.approach_speed / ep.forces[0]  # G, (m/s)/N
    # a P servo following a creep v holds v / G short: the touch holds below 1 % of its force's
    # worth
    assert ep.hold_dz[0] == pytest.approx(check * 0.5 * 0.02 * g_touch * ep.forces[0])
    assert ep.hold_dz[0] < ep.settings.hold_speed * check
    assert max(ep.hold_dz) == pytest.approx(
        ep.settings.hold_speed * check
    )  # the high steps: the hold speed


@pytest.mark.parametrize(
    "old, new, field",
    [
        (
            "normal_stresses_kPa = [0.5, 1, 2, 4, 6, 8, 10, 12, 15]",
            "normal_stresses_kPa = [1, 0.5]",
            "compressibility.normal_stresses_kPa",
        ),
        (
            "normal_stresses_kPa = [0.5, 1, 2, 4, 6, 8, 10, 12, 15]",
            "normal_stresses_kPa = 15",
            "compressibility.normal_stresses_kPa",
        ),
        (
            'contact_model = "hertz_sjkr2"',
            'contact_model = "hertz_sjkr2"\ntouch_stress_kPa = 0.6',
            "compressibility.touch_stress_kPa",
        ),
        (
            'contact_model = "hertz_sjkr2"',
            'contact_model = "hertz_sjkr2"\npiston_speed = 1',
            "compressibility.piston_speed",
        ),
    ],
)
def test_bad_settings_name_their_field(tmp_path, old, new, field):
    with pytest.raises(CalibError) as info:
        load_experiment(_experiment(tmp_path, old, new))
    assert info.value.field == field


def test_the_measured_curve_is_read_and_interpolated_at_the_stresses(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("# an FT4 export\nnormal_stress_kPa,compressibility_pct\n1,2\n3,6\n")
    curve = read_curve(path, "measured.curve")
    targets = curve_targets(curve, (500.0, 1000.0, 2000.0, 3000.0, 4000.0))
    assert targets == {
        deck.stress_key(1000.0): 2.0,
        deck.stress_key(2000.0): 4.0,
        deck.stress_key(3000.0): 6.0,
    }
    path.write_text("normal_stress_kPa,cps\n1,2\n3,6\n")
    with pytest.raises(CalibError, match="compressibility_pct"):
        read_curve(path, "measured.curve")


@pytest.mark.parametrize(
    "measured, message",
    [
        ("normal_stress_kPa = [1, 2]\ncompressibility_pct = [1]", "differ in length"),
        ("normal_stress_kPa = [2, 1]\ncompressibility_pct = [1, 2]", "rising"),
        ("normal_stress_kPa = [1, 2]", "both"),
        ("normal_stress_kPa = [20, 30]\ncompressibility_pct = [1, 2]", "covers none"),
    ],
)
def test_bad_measured_lists_say_what_is_wrong(tmp_path, measured, message):
    text = (SHIPPED / "experiment.toml").read_text()
    head = text.split("[measured]")[0]
    (tmp_path / "experiment.toml").write_text(head + "[measured]\n" + measured + "\n")
    with pytest.raises(CalibError, match=message):
        load_experiment(tmp_path)


def _run_dir(tmp_path: Path, plan, heights, forces=None, held=None) -> Path:
    """A run directory as the deck leaves it: the marks on the screen, the averaged piston file."""
    run = tmp_path / "run"
    run.mkdir(parents=True)
    n_steps = len(plan.forces)
    forces = forces or list(plan.forces)
    held = held or [1] * n_steps
    lines = [
        f"CALIB inserted_atoms {2 * plan.n_particles}",
        "CALIB settled 1 time 0.2 ke 1e-9",
        "CALIB split_atoms 700",
        "CALIB piston_start 0.0095",
    ]
    raw = ["# Time-averaged data for fix record", "# TimeStep v_t v_zp v_fz v_vmax"]
    t = 0.3
    for k in range(n_steps):
        for j in range(5):
            raw.append(
                f"{1000 * k + j} {t - 0.008 + 0.002 * j:.6f} {heights[k]:.9g} {forces[k]:.9g} 0.01"
            )
        lines.append(f"CALIB step_{k} {held[k]} time {t:.6f} z {heights[k]} force {forces[k]}")
        t += 0.1
    lines += ["CALIB final_atoms 700", "CALIB done"]
    (run / liggghts.SCREEN).write_text("\n".join(lines) + "\n")
    (run / deck.RAW).write_text("\n".join(raw) + "\n")
    return run


def test_parse_reads_each_held_step_against_the_touch(tmp_path):
    exp = load_experiment(SHIPPED)
    plan = plan_from_spec(first_spec(exp, exp.values_at(), build=BUILD))
    heights = [0.0090 - 0.0001 * k for k in range(len(plan.forces))]
    result = parse(_run_dir(tmp_path, plan, heights), {}, plan)
    assert result["status"] == "ok", result["reason"]
    assert result["touch_height_mm"] == pytest.approx(9.0)
    last = deck.stress_key(plan.settings.normal_stresses[-1])
    assert result[last] == pytest.approx(100 * 0.0009 / 0.009)
    assert (tmp_path / "run" / "compressibility.csv").is_file()


def test_a_step_that_never_held_or_a_wrong_force_fails_the_run(tmp_path):
    exp = load_experiment(SHIPPED)
    plan = plan_from_spec(first_spec(exp, exp.values_at(), build=BUILD))
    n = len(plan.forces)
    heights = [0.0090 - 0.0001 * k for k in range(n)]
    held = [1] * n
    held[3] = 0
    result = parse(_run_dir(tmp_path / "a", plan, heights, held=held), {}, plan)
    assert (
        result["status"] == "failed"
        and "still moved" in result["reason"]
        and "2 kPa" in result["reason"]
    )
    forces = list(plan.forces)
    forces[5] *= 0.9
    result = parse(_run_dir(tmp_path / "b", plan, heights, forces=forces), {}, plan)
    assert result["status"] == "failed" and "servo" in result["reason"]


def test_the_first_step_waits_for_the_servo_to_come_down_on_a_stiff_material():
    """The servo approaches at min(kp, 1) x vel_max and kp falls with the Young's modulus: the
    touch's hold budget grows with it, the other steps' does not."""
    exp = load_experiment(SHIPPED)
    spec = first_spec(exp, exp.values_at(), build=BUILD)
    soft = plan_from_spec(spec)
    stiff_spec = dict(spec, material={**spec["material"], "youngs_modulus": 2e8})
    stiff = plan_from_spec(stiff_spec)
    assert deck.hold_checks(stiff, first=False) == deck.hold_checks(soft, first=False)
    assert deck.hold_checks(stiff, first=True) > deck.hold_checks(soft, first=True)
    time = deck.hold_checks(stiff, first=True) * stiff.preset.check_interval
    assert time >= stiff.preset.max_hold_time + deck.approach_time(
        stiff.settings.piston_clearance,
        2 * stiff.bounding_radius,
        stiff.gains[0],
        stiff.settings.approach_speed,
    )


def test_every_point_of_the_curve_is_a_column_and_modelled_by_the_posterior():
    rig = load_experiment(SHIPPED).measurements[0].rig
    assert list(rig.main_responses) == list(rig.observables)
    assert set(rig.relative_tolerances) == set(rig.observables)
    assert {key for key, _ in rig.relative_tolerances.values()} == {"compressibility_nrmse"}
