"""experiment.toml: every bad input is one clear CalibError naming the file and the field."""

import textwrap

import pytest

from calib.cli import main
from calib.errors import CalibError
from calib.experiment import load_experiment

BASE = """
name = "t"
preset = "tiny"
[ft4]
contact_model = "hertz_sjkr2"
[material]
youngs_modulus = { value = 5, unit = "MPa" }
[parameters.friction]
low = 0.2
high = 0.8
[parameters.cohesion_energy_density]
low = 1
high = 50
unit = "kJ/m3"
scale = "log"
"""


def write(tmp_path, text, name="experiment.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_loads_and_converts_units(tmp_path):
    exp = load_experiment(write(tmp_path, BASE).parent)
    assert exp.fixed["youngs_modulus"] == 5e6
    ced = exp.space["cohesion_energy_density"]
    assert (ced.low, ced.high, ced.scale, ced.display_unit) == (1e3, 5e4, "log", "kJ/m3")
    # the centre of a log parameter is the geometric mean
    assert exp.space.center()["cohesion_energy_density"] == pytest.approx((1e3 * 5e4) ** 0.5)
    # --set values are in the unit the experiment uses
    assert exp.parse_set(["cohesion_energy_density=20"]) == {"cohesion_energy_density": 2e4}
    mat = exp.material(exp.values_at({"friction": 0.3}))
    assert mat["friction"] == 0.3 and mat["friction_wall"] == 0.3  # the wall twin follows


@pytest.mark.parametrize("text, field, words", [
    (BASE + "\n[parameters.friction_wall]\nlow = 0.5\n", "parameters.friction_wall.high", "missing"),
    (BASE.replace('low = 0.2', 'low = 0.9'), "parameters.friction", "must be greater"),
    (BASE + "\nbogus = 1\n", "bogus", "unknown field"),
    (BASE.replace('unit = "kJ/m3"', 'unit = "psi"'), "parameters.cohesion_energy_density.unit", "'psi'"),
    (BASE.replace('[material]', '[material]\npoisson_ratio = 0.7'), "material.poisson_ratio", "outside its physical range"),
    (BASE.replace('[material]', '[material]\nsurface_energy = 0.1'), "material.surface_energy", "not a property of contact model"),
    (BASE.replace('preset = "tiny"', 'preset = "huge"'), "preset", "tiny, quick, paper"),
    (BASE + '\n[measured]\ncurve = "nope.csv"\n', "measured.curve", "does not exist"),
    (BASE.replace('[ft4]', '[ft4]\nhelix_angle_deg = 5'), "ft4.helix_angle_deg", "must be negative"),
])
def test_bad_fields_are_named(tmp_path, text, field, words):
    path = write(tmp_path, text)
    with pytest.raises(CalibError) as info:
        load_experiment(path)
    message = str(info.value)
    assert str(path) in message and field in message and words in message, message


def test_malformed_toml_via_cli(tmp_path, capsys):
    path = write(tmp_path, 'name = "x"\n[ft4\n')
    assert main(["simulate", str(path.parent)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("calib: error: ") and "malformed TOML" in err and str(path) in err
    assert err.count("\n") == 1


def test_unknown_set_parameter_via_cli(tmp_path, capsys):
    write(tmp_path, BASE)
    assert main(["simulate", str(tmp_path), "--set", "frction=0.3"]) == 2
    err = capsys.readouterr().err
    assert "unknown parameter 'frction'" in err and "friction, cohesion_energy_density" in err


def test_out_of_range_set_is_refused(tmp_path, capsys):
    write(tmp_path, BASE)
    assert main(["simulate", str(tmp_path), "--set", "friction=-1"]) == 2
    assert "outside its physical range" in capsys.readouterr().err


def test_missing_measured_file_via_cli(tmp_path, capsys):
    write(tmp_path, BASE + '\n[measured]\nbulk_density_g_ml = 1.2\ncurve = "curve.csv"\n')
    assert main(["simulate", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "measured.curve" in err and "curve.csv" in err and "does not exist" in err


def test_missing_liggghts(tmp_path, capsys, monkeypatch):
    write(tmp_path, BASE)
    monkeypatch.delenv("CALIB_LIGGGHTS", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert main(["simulate", str(tmp_path), "--workspace", str(tmp_path / "ws")]) == 2
    err = capsys.readouterr().err
    assert "LIGGGHTS not found" in err and "apt-get install -y --no-install-recommends liggghts" in err
    assert not (tmp_path / "ws").exists()  # nothing half-written
