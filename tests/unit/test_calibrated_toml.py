"""``calibrated.toml`` as calib optimise writes it, read back by tomllib and by calib dosing run."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from calib.config.experiment import load_experiment
from calib.resources import data_dir
from calib.study.calibrated import Band, load_material_toml, replace_band, write_calibrated
from calib.study.trial import first_spec

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

RUN_ID = "0123456789abcdef"


def _inputs(tmp_path):
    """What optimise hands over: the best history row, its result, the bands, the tolerances."""
    exp = load_experiment(data_dir("experiments") / "quickstart")
    # awkward values: the shortest repr of each is long, so a %g writer would lose digits
    values = exp.values_at({"friction": 0.1 + 0.2, "cohesion_energy_density": 12345.678901234567})
    material = exp.material(values)
    spec = {
        "contact_model": material.model,
        "preset": "tiny",
        "material": dict(sorted(material.values.items())),
    }
    run = tmp_path / "runs" / RUN_ID
    run.mkdir(parents=True)
    (run / "spec.json").write_text(json.dumps(spec))
    best = pd.Series(
        {
            "run_id": RUN_ID,
            "bfe_error": math.nan,
            "bulk_density_error": 1 / 3 * 1e-2,
            "torque_nrmse": 0.41000000000000003,
        }
    )
    result = {"bfe_mJ": 3.1943597287416146, "bulk_density_g_ml": 1.2676739999999995}
    band = Band(
        "screening estimate",
        0.95,
        {
            "friction": (0.2, 0.4000000000000001),
            "cohesion_energy_density": (1000.0, 33333.33333333333),
        },
        ("rolling_friction", "friction_wall"),
    )
    return exp, spec, best, result, band, dict(exp.tolerances)


def _write(path, exp, best, result, run_dirs, converged, band, tol):
    write_calibrated(
        path,
        exp,
        run_id=str(best["run_id"]),
        run_dirs=run_dirs,
        converged=converged,
        errors=best,
        responses=result,
        tolerances=tol,
        band=band,
    )


def test_calibrated_toml_parses_and_keeps_every_float(tmp_path):
    exp, spec, best, result, band, tol = _inputs(tmp_path)
    path = tmp_path / "calibrated.toml"
    _write(path, exp, best, result, [tmp_path / "runs" / RUN_ID], True, band, tol)
    text = path.read_text()
    data = tomllib.loads(text)
    assert data["contact_model"] == "hertz_sjkr2"
    assert data["run_id"] == RUN_ID and data["converged"] is True and data["preset"] == "tiny"
    assert data["material"] == spec["material"]  # exact: every float as its repr
    assert data["material"]["cohesion_energy_density"] == 12345.678901234567
    assert data["parameters"] == {
        "friction": 0.30000000000000004,
        "friction_wall": 0.35,
        "rolling_friction": spec["material"]["rolling_friction"],
        "cohesion_energy_density": 12345.678901234567 / 1000,
    }
    # one band per parameter and one verdict, labelled by where they came from
    assert data["uncertainty"] == {
        "source": "screening estimate",
        "level": 0.95,
        "friction": [0.2, 0.4000000000000001],
        "cohesion_energy_density": [1.0, 33333.33333333333 / 1000],
        "not_identified": ["rolling_friction", "friction_wall"],
    }
    assert "identifiability" not in data and "posterior" not in data
    # the posterior replaces the screening estimate with its interval, median and verdict
    replace_band(
        path,
        exp,
        Band(
            "posterior",
            0.9,
            {p.name: (p.low, p.high) for p in exp.space},
            ("friction",),
            {p.name: p.low for p in exp.space},
        ),
    )
    after = tomllib.loads(path.read_text())
    assert after["uncertainty"]["source"] == "posterior" and after["uncertainty"]["level"] == 0.9
    assert after["uncertainty"]["cohesion_energy_density"] == [1.0, 50.0]
    assert after["uncertainty"]["median"]["cohesion_energy_density"] == 1.0
    assert after["uncertainty"]["not_identified"] == ["friction"]
    assert {k: v for k, v in after.items() if k != "uncertainty"} == {
        k: v for k, v in data.items() if k != "uncertainty"
    }
    # a missing target is said in a comment, not written as nan
    assert "bfe_error" not in data["fit"] and "# bfe_error: no target" in text
    assert data["fit"] == {
        "bulk_density_error": 1 / 3 * 1e-2,
        "torque_nrmse": 0.41000000000000003,
        "tolerance_bfe": 0.25,
        "tolerance_bulk_density": 0.02,
        "tolerance_torque_nrmse": 0.6,
        "bfe_mJ": 3.1943597287416146,
        "bulk_density_g_ml": 1.2676739999999995,
    }
    # the unit comments survive
    assert "cohesion_energy_density = 12.345678901234567 # kJ/m3" in text
    assert "[material] # SI units" in text
    assert text.startswith("# calibrated by calib optimise")
    assert f"# experiment {exp.path}\n" in text


def test_calibrated_toml_is_read_by_calib_dosing(tmp_path):
    exp, spec, best, result, _, tol = _inputs(tmp_path)
    path = tmp_path / "calibrated.toml"
    _write(path, exp, best, result, [tmp_path / "runs" / RUN_ID], False, None, tol)
    material = load_material_toml(path)
    assert material.model == "hertz_sjkr2"
    assert material.values == spec["material"]
    data = tomllib.loads(path.read_text())
    assert data["converged"] is False and data["uncertainty"] == {}


def test_calibrated_bond_numbers_stay_bond_numbers_and_scale_with_the_particle(tmp_path):
    """A calibrated stress Bond number is written as itself, so a dosing run at another particle
    size
    gets the adhesion that number means there; the SI values it set at the FT4 preset come back."""
    from calib.study.calibrated import load_numerics_toml

    exp = load_experiment(data_dir("experiments") / "powder2_cohesive")
    values = exp.values_at({"surface_energy_bond": 0.3, "pull_off_bond": 0.2})
    spec = first_spec(exp, values, build="LIGGGHTS (Version test build)")
    run = tmp_path / "runs" / RUN_ID
    run.mkdir(parents=True)
    (run / "spec.json").write_text(json.dumps(spec))
    best = pd.Series(
        {"run_id": RUN_ID, "bfe_error": 0.1, "bulk_density_error": 0.01, "torque_nrmse": 0.3}
    )
    path = tmp_path / "calibrated.toml"
    _write(
        path,
        exp,
        best,
        {"bfe_mJ": 10.0, "bulk_density_g_ml": 4.3},
        [run],
        True,
        None,
        dict(exp.tolerances),
    )
    data = tomllib.loads(path.read_text())
    assert data["parameters"]["surface_energy_bond"] == pytest.approx(0.3, rel=1e-12)
    assert data["parameters"]["pull_off_bond"] == pytest.approx(0.2, rel=1e-12)
    for si in ("surface_energy", "surface_energy_wall", "pull_off_force"):
        assert si not in data["material"]
    assert data["material"]["surface_energy_bond"] == data["parameters"]["surface_energy_bond"]
    assert data["numerics"] == {"timestep_scale": 1.0, "tangential_damping": False}
    assert load_numerics_toml(path) == exp.numerics
    material = load_material_toml(path)
    assert not material.resolved
    back = material.at_size(1e-3)  # the FT4 tiny preset's spheres: the run's own SI values
    for name, value in spec["material"].items():
        assert back[name] == pytest.approx(value, rel=1e-9), name
    smaller = material.at_size(0.7e-3)  # the dosing quick preset's
    assert smaller["pull_off_force"] == pytest.approx(spec["material"]["pull_off_force"] * 0.49)
