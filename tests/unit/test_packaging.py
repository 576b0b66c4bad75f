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
