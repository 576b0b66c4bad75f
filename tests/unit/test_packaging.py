"""The packaged templates, inputs and experiments are found from an installed calib too."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from calib.resources import data_dir


def test_data_directories_are_found():
    templates = data_dir("templates")
    assert (templates / "ft4_bfe.liggghts.j2").is_file()
    assert (templates / "partials" / "material.j2").is_file()
    assert (data_dir("experiments") / "quickstart" / "experiment.toml").is_file()
    assert (data_dir("experiments") / "quickstart" / "measured_ft4.csv").is_file()
    assert data_dir("liggghts_inputs").is_dir()


# run by a fresh interpreter in isolated mode (-I: no PYTHONPATH, no current directory on sys.path),
# so it sees the installed distribution, never this checkout
_PROBE = """
import importlib.metadata as md, json, sys
from pathlib import Path
try:
    dist = md.distribution("calib")
    import calib
except (ImportError, md.PackageNotFoundError) as exc:
    print(json.dumps({"installed": False, "why": repr(exc)})); sys.exit()
from calib.resources import data_dir
from calib.rigs.ft4.deck import TEMPLATE as FT4
from calib.rigs.dosing.deck import TEMPLATE as DOSING
files = [str(f) for f in dist.files or []]
print(json.dumps({
    "installed": "calib/__init__.py" in files,  # an editable install lists a .pth file instead
    "why": "editable install" if "calib/__init__.py" not in files else "",
    "pkg": str(Path(calib.__file__).resolve().parent),
    "init": str(Path(dist.locate_file("calib/__init__.py")).resolve()),
    "dirs": {name: str(data_dir(name)) for name in ("templates", "experiments", "liggghts_inputs")},
    "decks": [FT4, DOSING],
    "data": sorted(f for f in files if f.startswith("calib/_data/")),
    "missing": [f for f in files
                if f.startswith("calib/_data/") and not Path(dist.locate_file(f)).is_file()],
}))
"""
SHIPPED = [
    "templates/partials/material.j2",
    "templates/partials/particles.j2",
    "templates/partials/settle.j2",
    "experiments/quickstart/experiment.toml",
    "experiments/quickstart/measured_ft4.csv",
    "experiments/quickstart/truth.toml",
    "experiments/powder1_free_flowing/experiment.toml",
    "experiments/powder1_free_flowing/stand_in_ft4.csv",
    "experiments/powder2_cohesive/experiment.toml",
    "experiments/powder2_cohesive/stand_in_ft4.csv",
    "experiments/dosing_quickstart/calibrated.toml",
    "experiments/quickstart_two_beds/experiment.toml",
    "experiments/quickstart_two_beds/bed_a_ft4.csv",
    "experiments/quickstart_two_beds/bed_b_ft4.csv",
    "experiments/quickstart_cycle/experiment.toml",
    "experiments/quickstart_cycle/bfe_ft4.csv",
    "experiments/quickstart_cycle/truth.toml",
    "experiments/cluster.example.toml",
    "liggghts_inputs/README.md",
]


def _installed(tmp_path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-I", "-c", _PROBE],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    info = json.loads(proc.stdout)
    if not info["installed"]:
        message = (
            f"calib is not installed from a wheel in {sys.executable} ({info['why']}); "
            "run pip install ."
        )
        if os.environ.get("CI"):
            pytest.fail(message + " (CI is set: the packaging test must run)")
        pytest.skip(message)
    return info


def test_installed_wheel_carries_its_data(tmp_path):
    info = _installed(tmp_path)
    pkg = Path(info["pkg"])
    assert Path(info["init"]) == pkg / "__init__.py"  # the imported calib is the installed one
    for name, found in info["dirs"].items():
        assert Path(found) == pkg / "_data" / name  # inside the package, not a checkout next to it
    expected = {f"calib/_data/templates/{t}" for t in info["decks"]} | {
        f"calib/_data/{f}" for f in SHIPPED
    }
    assert expected <= set(info["data"]), sorted(expected - set(info["data"]))
    assert info["missing"] == []  # every file the wheel lists is on disk


def test_shipped_experiments_load_and_say_what_is_measured():
    from calib.config.experiment import load_experiment

    for name, bulk in (("powder1_free_flowing", 2.85), ("powder2_cohesive", 4.30)):
        exp = load_experiment(data_dir("experiments") / name)
        assert exp.measurements[0].measured.bulk_density_g_ml == bulk  # the paper's Table 1
        assert (
            exp.material_model == "eepa"
            and exp.measurements[0].settings.particle_shape == "bisphere"
        )
        assert "STAND-IN" in exp.measurements[0].measured.curve_path.read_text().splitlines()[0]
    quick = load_experiment(data_dir("experiments") / "quickstart")
    assert "twin" in quick.measurements[0].measured.source
