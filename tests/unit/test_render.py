"""Rendered decks against golden files; template overrides (the timestep rule: test_timestep.py).

Regenerate the golden files after a deliberate template change with
``CALIB_UPDATE_GOLDEN=1 pytest tests/unit/test_render.py``.
"""

import math
import os
from pathlib import Path

import pytest

from calib.config.experiment import load_experiment
from calib.errors import CalibError
from calib.material.properties import Material
from calib.rigs.ft4 import deck
from calib.rigs.ft4.presets import get_preset
from calib.rigs.ft4.spec import plan_from_spec
from calib.study.trial import first_spec

BUILD = "LIGGGHTS (Version test build)"  # run ids name a LIGGGHTS build; any fixed string

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"
QUICKSTART = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"


def rendered(tmp_path, spec):
    path = deck.write_ft4_deck(tmp_path, plan_from_spec(spec))
    return path.read_text()


@pytest.mark.parametrize(
    "name, model",
    [("ft4_tiny_hertz_sjkr2.liggghts", "hertz_sjkr2"), ("ft4_tiny_eepa.liggghts", "eepa")],
)
def test_golden(tmp_path, name, model):
    exp = load_experiment(QUICKSTART)
    spec = first_spec(exp, exp.values_at(), build=BUILD)
    if model == "eepa":
        spec["contact_model"] = "eepa"
        spec["ft4"]["contact_model"] = "eepa"
        spec["material"] = Material.build(
            "eepa", {"surface_energy": 0.01, "plasticity_ratio": 5.0}
        ).values
    text = rendered(tmp_path, spec)
    golden = GOLDEN / name
    if os.environ.get("CALIB_UPDATE_GOLDEN"):
        golden.write_text(text)
    assert text == golden.read_text()
    # and it is byte-identical when rendered again
    assert rendered(tmp_path / "again", spec) == text


def test_deck_holds_the_ft4_kinematics(tmp_path):
    exp = load_experiment(QUICKSTART)
    plan = plan_from_spec(first_spec(exp, exp.values_at(), build=BUILD))
    v_rot = plan.kin.omega * plan.blade.radius
    assert math.hypot(v_rot, plan.kin.descent_speed) == pytest.approx(0.1)  # tip speed 100 mm/s
    assert math.degrees(math.atan2(plan.kin.descent_speed, v_rot)) == pytest.approx(5.0)
    text = deck.write_ft4_deck(tmp_path, plan).read_text()
    assert f"period {plan.kin.period:.9g}" in text
    assert f"linear 0 0 {-plan.kin.descent_speed:.9g}" in text
    assert (
        "pair_style gran model hertz tangential history cohesion sjkr2 rolling_friction epsd2"
        in text
    )
    assert "particletemplate/multisphere" in text and "nspheres 2" in text


def test_presets_scale_the_bed_not_the_kinematics():
    exp = load_experiment(QUICKSTART)
    plans = {
        p: plan_from_spec(first_spec(exp, exp.values_at(), build=BUILD, preset=p))
        for p in ("tiny", "quick", "paper")
    }
    for plan in plans.values():  # the tip keeps the FT4 speed and helix angle on every blade
        v_rot = plan.kin.omega * plan.blade.radius
        assert math.hypot(v_rot, plan.kin.descent_speed) == pytest.approx(0.1)
        assert math.degrees(math.atan2(plan.kin.descent_speed, v_rot)) == pytest.approx(5.0)
    assert plans["tiny"].vessel.split < plans["quick"].vessel.split < plans["paper"].vessel.split
    assert plans["tiny"].n_particles < plans["quick"].n_particles < plans["paper"].n_particles


def test_coarse_presets_narrow_the_blade_until_the_longest_particle_passes_the_gap():
    exp = load_experiment(QUICKSTART)
    for name in ("tiny", "quick", "paper"):
        plan = plan_from_spec(first_spec(exp, exp.values_at(), build=BUILD, preset=name))
        gap = 0.5 * (plan.vessel.bore - plan.blade.diameter)
        length = 2 * plan.bounding_radius
        if name == "paper":  # the FT4 blade itself
            assert plan.blade.diameter == pytest.approx(0.0235)
        else:
            assert gap == pytest.approx(1.1 * length)
            assert gap > 0.75e-3
        assert plan.summary()["blade_diameter_mm"] == pytest.approx(plan.blade.diameter * 1e3)


def test_user_template_overrides_a_partial(tmp_path):
    (tmp_path / "partials").mkdir()
    (tmp_path / "partials" / "settle.j2").write_text("# my own settling {{ check_steps }}\n")
    exp = load_experiment(QUICKSTART)
    spec = first_spec(exp, exp.values_at(), build=BUILD, template_dir=tmp_path)
    text = deck.write_ft4_deck(tmp_path / "run", plan_from_spec(spec), tmp_path).read_text()
    assert "# my own settling" in text and "label settle_loop" not in text
    assert (
        spec["template_version"]
        != first_spec(exp, exp.values_at(), build=BUILD)["template_version"]
    )


def test_undefined_template_variable_is_an_error(tmp_path):
    (tmp_path / "partials").mkdir()
    (tmp_path / "partials" / "settle.j2").write_text("{{ no_such_variable }}\n")
    exp = load_experiment(QUICKSTART)
    with pytest.raises(CalibError, match="no_such_variable"):
        deck.write_ft4_deck(
            tmp_path / "run",
            plan_from_spec(first_spec(exp, exp.values_at(), build=BUILD)),
            tmp_path,
        )


def test_parameter_out_of_physical_range_is_refused():
    with pytest.raises(CalibError, match=r"restitution = 1.2 - is outside its physical range"):
        Material.build("eepa", {"restitution": 1.2})


def test_preset_unknown():
    with pytest.raises(CalibError, match="unknown preset"):
        get_preset("huge")


@pytest.mark.parametrize(
    "moduli, switch", [((1e6, None), "soft_particles"), ((5e6, 2e11), "hard_particles")]
)
def test_a_modulus_outside_liggghts_si_limits_switches_it_on_and_only_then_changes_the_run(
    tmp_path, moduli, switch
):
    """LIGGGHTS refuses a Young's modulus below 5 MPa or above 1 GPa in SI units unless told
    (soft_particles / hard_particles yes); the deck says so before its properties, and such a
    deck's plan (hashed into the run id) says so too.  Between the limits the deck is unchanged."""
    from calib.runs.spec import run_id

    exp = load_experiment(QUICKSTART)
    base = first_spec(exp, exp.values_at(), build=BUILD)
    assert not any(k in base["plan"] for k in ("soft_particles", "hard_particles"))
    assert "_particles yes" not in rendered(tmp_path / "base", base)
    particle, wall = moduli
    values = {
        **exp.values_at(),
        "youngs_modulus": particle,
        **({"youngs_modulus_wall": wall} if wall else {}),
    }
    spec = first_spec(exp, values, build=BUILD)
    assert spec["plan"][switch] is True
    text = rendered(tmp_path / "switched", spec)
    assert text.index(f"{switch} yes") < text.index("property/global youngsModulus")
    unswitched = {**spec, "plan": {k: v for k, v in spec["plan"].items() if k != switch}}
    assert run_id(spec) != run_id(unswitched)
