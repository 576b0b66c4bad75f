"""The packaged templates, inputs and experiments are found from an installed calib too."""

from pathlib import Path

import calib
from calib.resources import data_dir


def test_data_directories_are_found():
    templates = data_dir("templates")
    assert (templates / "ft4_bfe.liggghts.j2").is_file()
    assert (templates / "partials" / "material.j2").is_file()
    assert (data_dir("experiments") / "quickstart" / "experiment.toml").is_file()
    assert (data_dir("experiments") / "quickstart" / "measured_ft4.csv").is_file()
    assert data_dir("liggghts_inputs").is_dir()


def test_installed_wheel_carries_its_data():
    pkg = Path(calib.__file__).resolve().parent
    if "site-packages" in pkg.parts:  # `make test` installs the wheel (pip install ".[test]")
        assert data_dir("templates") == pkg / "_data" / "templates"


def test_shipped_experiments_load_and_say_what_is_measured():
    from calib.experiment import load_experiment

    for name, bulk in (("powder1_free_flowing", 2.85), ("powder2_cohesive", 4.30)):
        exp = load_experiment(data_dir("experiments") / name)
        assert exp.measured.bulk_density_g_ml == bulk  # the paper's Table 1
        assert exp.material_model == "eepa" and exp.ft4.particle_shape == "bisphere"
        assert "STAND-IN" in exp.measured.curve_path.read_text().splitlines()[0]
    quick = load_experiment(data_dir("experiments") / "quickstart")
    assert "twin" in quick.measured.source
