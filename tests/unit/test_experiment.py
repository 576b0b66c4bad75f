"""experiment.toml: every bad input is one clear CalibError naming the file and the field."""

import dataclasses
import textwrap
from pathlib import Path

import pytest

from calib.calibrate.loop import max_runs_of
from calib.cli import main
from calib.config.experiment import load_experiment
from calib.errors import CalibError
from calib.material.catalogue import CATALOGUE
from calib.material.particles import MAX_SEED, MAX_STREAM, PRIME_GAP, check_seed, prime_seed
from calib.rigs.dosing.deck import _pocket_regions
from calib.rigs.dosing.geometry import DosingGeometry
from calib.rigs.ft4.deck import plan_ft4, write_ft4_deck
from calib.rigs.ft4.presets import get_preset
from calib.rigs.ft4.rig import RIG as FT4_RIG
from calib.study.screening import pb_design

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


@pytest.mark.parametrize(
    "text, field, words",
    [
        (
            BASE + "\n[parameters.friction_wall]\nlow = 0.5\n",
            "parameters.friction_wall.high",
            "missing",
        ),
        (BASE.replace("low = 0.2", "low = 0.9"), "parameters.friction", "must be greater"),
        (BASE + "\nbogus = 1\n", "bogus", "unknown field"),
        (
            BASE.replace('unit = "kJ/m3"', 'unit = "psi"'),
            "parameters.cohesion_energy_density.unit",
            "'psi'",
        ),
        (
            BASE.replace("[material]", "[material]\npoisson_ratio = 0.7"),
            "material.poisson_ratio",
            "outside its physical range",
        ),
        (
            BASE.replace("[material]", "[material]\nsurface_energy = 0.1"),
            "material.surface_energy",
            "not a property of contact model",
        ),
        (BASE.replace('preset = "tiny"', 'preset = "huge"'), "preset", "tiny, quick, paper"),
        (BASE + '\n[measured]\ncurve = "nope.csv"\n', "measured.curve", "does not exist"),
        (
            BASE.replace("[ft4]", "[ft4]\nhelix_angle_deg = 5"),
            "ft4.helix_angle_deg",
            "must be negative",
        ),
        (BASE + "\n[numerics]\ntimestep_scale = 2\n", "numerics.timestep_scale", "[0.05, 1]"),
        (
            BASE + '\n[numerics]\ntangential_damping = "off"\n',
            "numerics.tangential_damping",
            "true or false",
        ),
        (BASE + "\n[numerics]\nstep = 1\n", "numerics.step", "unknown field"),
        (
            BASE + "\n[parameters.cohesion_bond]\nlow = 0\nhigh = 1\n",
            "parameters.cohesion_energy_density",
            "cohesion_bond in [parameters] sets the same property",
        ),
        (
            'preset = "tiny"\n[ft4]\ncontact_model = "eepa"\n[parameters.pull_off_bond]\nlow = 0\n'
            "high = 500\n",
            "parameters.pull_off_bond",
            "is pull_off_force = -2 N for spheres of 1 mm, outside its range [-1, 0] N",
        ),
        (
            'preset = "tiny"\n[ft4]\ncontact_model = "eepa"\n[material]\npull_off_force = -1e-4\n'
            "[parameters.pull_off_bond]\nlow = 0\nhigh = 1\n",
            "parameters.pull_off_bond",
            "pull_off_force in [material] sets the same property",
        ),
    ],
)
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
    assert (
        "LIGGGHTS not found" in err and "apt-get install -y --no-install-recommends liggghts" in err
    )
    assert not (tmp_path / "ws").exists()  # nothing half-written


# --- one schema: unknown keys (with the nearest name), types, [targets], [calibration], seeds ---

EXPERIMENTS = sorted(Path(__file__).resolve().parents[2].glob("experiments/*/experiment.toml"))


CED = "parameters.cohesion_energy_density"


def top(line: str) -> str:
    """BASE with a top-level line."""
    return BASE.replace('name = "t"', f'name = "t"\n{line}')


def table(name: str, line: str) -> str:
    """BASE with a table of one line appended."""
    return f"{BASE}\n[{name}]\n{line}\n"


@pytest.mark.parametrize(
    "text, field, suggestion",
    [
        (top("seeed = 2"), "seeed", "seed"),
        (top('descripton = "x"'), "descripton", "description"),
        (BASE.replace("[ft4]", "[ft4]\ntip_speed_mm = 100"), "ft4.tip_speed_mm", "tip_speed_mm_s"),
        (BASE.replace("[material]", "[material]\nfrction = 0.3"), "material.frction", "friction"),
        (BASE.replace("value = 5,", "valeu = 5,"), "material.youngs_modulus.valeu", "value"),
        (
            BASE.replace("[parameters.friction]", "[parameters.frction_wall]"),
            "parameters.frction_wall",
            "friction_wall",
        ),
        (BASE.replace("high = 0.8", "hihg = 0.8"), "parameters.friction.hihg", "high"),
        (BASE.replace('scale = "log"', 'scal = "log"'), f"{CED}.scal", "scale"),
        (table("measured", 'sorce = "x"'), "measured.sorce", "source"),
        (table("targets", "bfe_tolerence = 0.1"), "targets.bfe_tolerence", "bfe_tolerance"),
        (table("calibration", "max_run = 12"), "calibration.max_run", "max_runs"),
        (table("calibration", "smallest = true"), "calibration.smallest", "smallest_design"),
    ],
)
def test_unknown_keys_name_the_field_and_the_nearest_name(tmp_path, text, field, suggestion):
    path = write(tmp_path, text)
    with pytest.raises(CalibError) as info:
        load_experiment(path)
    assert info.value.field == field
    key = field.rsplit(".", 1)[-1]
    assert f"{key!r}; did you mean {suggestion!r}? known: " in info.value.detail
    assert str(path) in str(info.value)


def test_unknown_key_lists_the_known_ones(tmp_path):
    path = write(tmp_path, BASE + "\n[calibration]\nzzz = 1\n")
    with pytest.raises(CalibError) as info:
        load_experiment(path)
    assert info.value.detail == (
        "unknown field 'zzz'; known: max_runs, seeds, smallest_design, strategy"
    )


@pytest.mark.parametrize(
    "text, field, words",
    [
        (
            table("calibration", 'smallest_design = "false"'),
            "calibration.smallest_design",
            "TOML boolean",
        ),
        (
            table("calibration", "smallest_design = 0"),
            "calibration.smallest_design",
            "TOML boolean",
        ),
        (
            table("calibration", "max_runs = 12.0"),
            "calibration.max_runs",
            "positive integer, got 12.0",
        ),
        (table("calibration", "max_runs = 0"), "calibration.max_runs", "positive integer, got 0"),
        (
            table("calibration", "max_runs = true"),
            "calibration.max_runs",
            "positive integer, got True",
        ),
        (
            table("calibration", 'strategy = "fast"'),
            "calibration.strategy",
            "must be one of paper, feasibility, space-filling",
        ),
        (top("calibration = 3"), "calibration", "must be a table"),
        (top("seed = true"), "seed", "got True"),
        (top("seed = 2.0"), "seed", "got 2.0"),
        (top("seed = -1"), "seed", "got -1"),
        (BASE.replace('name = "t"', "name = 3"), "name", "must be a string"),
        (top("description = ['a']"), "description", "must be a string"),
        (top("timeout_s = nan"), "timeout_s", "finite number"),
        (top("timeout_s = 0"), "timeout_s", "must be positive"),
        (BASE.replace('= "hertz_sjkr2"', "= 1"), "ft4.contact_model", "must be a string"),
        (
            BASE.replace("[ft4]", "[ft4]\nparticle_shape = true"),
            "ft4.particle_shape",
            "must be a string",
        ),
        (BASE.replace("[ft4]", '[ft4]\nfill_factor = "2"'), "ft4.fill_factor", "finite number"),
        (
            BASE.replace('unit = "MPa"', "unit = 6"),
            "material.youngs_modulus.unit",
            "must be a string",
        ),
        (BASE.replace('unit = "kJ/m3"', "unit = 1000"), f"{CED}.unit", "must be a string"),
        (BASE.replace('scale = "log"', "scale = 1"), f"{CED}.scale", "must be a string"),
        (BASE.replace('scale = "log"', 'scale = "ln"'), f"{CED}.scale", "linear, log"),
        (BASE.replace("high = 0.8", "high = inf"), "parameters.friction.high", "finite number"),
        (
            BASE.replace("high = 0.8", "high = 0.8\ndescription = 2"),
            "parameters.friction.description",
            "string",
        ),
        (table("measured", "source = 1"), "measured.source", "must be a string"),
        (table("measured", "curve = 1"), "measured.curve", "must be a string"),
        (table("measured", "bfe_mJ = -2"), "measured.bfe_mJ", "must be positive"),
        (table("targets", "bfe_tolerance = 10"), "targets.bfe_tolerance", "(0, 10)"),
        (table("targets", "bfe_tolerance = 0"), "targets.bfe_tolerance", "(0, 10)"),
        (table("targets", 'bfe_tolerance = "0.1"'), "targets.bfe_tolerance", "finite number"),
        (
            table("targets", "torque_nrmse_tolerance = true"),
            "targets.torque_nrmse_tolerance",
            "finite number",
        ),
    ],
)
def test_wrong_types_are_refused(tmp_path, text, field, words):
    path = write(tmp_path, text)
    with pytest.raises(CalibError) as info:
        load_experiment(path)
    assert info.value.field == field and words in info.value.detail, str(info.value)
    assert str(info.value).startswith(f"{path}: {field}: ")


def test_targets_and_calibration_are_parsed(tmp_path):
    text = BASE + (
        "\n[targets]\nbfe_tolerance = 0.25\ntorque_nrmse_tolerance = 1\n"
        "\n[calibration]\nmax_runs = 12\nsmallest_design = true\n"
    )
    exp = load_experiment(write(tmp_path, text))
    assert exp.tolerances == {"bfe": 0.25, "bulk_density": 0.02, "torque_nrmse": 1.0}
    assert (exp.max_runs, exp.smallest_design) == (12, True)
    assert max_runs_of(exp, None) == 12 and max_runs_of(exp, 30) == 30
    with pytest.raises(CalibError) as info:
        max_runs_of(exp, 0)
    assert info.value.field == "--max-runs" and info.value.path is None
    # two parameters: the smallest Plackett-Burman design has 4 runs, the default 12
    assert len(pb_design(exp)) == 4
    assert len(pb_design(dataclasses.replace(exp, smallest_design=False))) == 12


def test_targets_and_calibration_defaults(tmp_path):
    exp = load_experiment(write(tmp_path, BASE))
    assert exp.tolerances == FT4_RIG.default_tolerances
    assert FT4_RIG.default_tolerances == {"bfe": 0.05, "bulk_density": 0.02, "torque_nrmse": 0.10}
    assert exp.tolerances is not FT4_RIG.default_tolerances
    assert (exp.max_runs, exp.smallest_design, max_runs_of(exp, None)) == (24, False, 24)
    assert len(pb_design(exp)) == 12


def test_seed_limit(tmp_path):
    exp = load_experiment(write(tmp_path, BASE.replace('name = "t"', f"seed = {MAX_SEED}")))
    assert exp.seed == MAX_SEED == 271171
    path = write(tmp_path, BASE.replace('name = "t"', f"seed = {MAX_SEED + 1}"))
    with pytest.raises(CalibError) as info:
        load_experiment(path)
    assert info.value.field == "seed"
    assert info.value.detail == f"must be an integer in [0, 271171], got {MAX_SEED + 1}"
    assert check_seed(0, "--seed") == 0
    with pytest.raises(CalibError) as info:
        check_seed(True, "--seed")
    assert info.value.field == "--seed" and info.value.path is None


def _is_prime_mr(n: int) -> bool:
    """Miller-Rabin with bases 2, 3, 5, 7: exact below 3.2e9."""
    if n < 2 or n % 2 == 0:
        return n == 2
    d, r = n - 1, 0
    while d % 2 == 0:
        d, r = d // 2, r + 1
    for a in (2, 3, 5, 7):
        if n == a:
            return True
        x = pow(a, d, n)
        if x in (1, n - 1):
            continue
        for _ in range(r - 1):
            x = x * x % n
            if x == n - 1:
                break
        else:
            return False
    return True


def test_largest_seed_primes_fit_in_a_32_bit_int():
    int32_max = 2**31 - 1
    for stream in range(MAX_STREAM + 1):
        base = 10007 + 1000 * stream + 7919 * MAX_SEED
        p = prime_seed(MAX_SEED, stream)
        assert _is_prime_mr(p) and not any(_is_prime_mr(n) for n in range(base, p))
        assert 10000 < p < int32_max
    # the dosing deck's pocket streams (4 + pocket index) stay inside the reserved ones
    assert max(r["seed"] for r in _pocket_regions(DosingGeometry(), MAX_SEED)) < int32_max
    # MAX_SEED is the largest seed with the prime-gap margin: one more leaves less than 292
    assert 10007 + 1000 * MAX_STREAM + 7919 * (MAX_SEED + 1) + PRIME_GAP >= int32_max
    # the margin is a real gap: no prime between 1453168141 and 1453168141 + 292
    p = 1453168141
    assert [n for n in range(p, p + PRIME_GAP + 1) if _is_prime_mr(n)] == [p, p + PRIME_GAP]
    with pytest.raises(ValueError):
        prime_seed(1, MAX_STREAM + 1)


NO_PARAMETERS = """
name = "fixed"
preset = "tiny"
[ft4]
contact_model = "hertz_sjkr2"
[material]
density = { value = 1.5, unit = "g/cm3" }
youngs_modulus = { value = 5, unit = "MPa" }
friction = 0.3
cohesion_energy_density = { value = 10, unit = "kJ/m3" }
"""


def test_experiment_without_parameters_is_simulable(tmp_path):
    exp = load_experiment(write(tmp_path, NO_PARAMETERS))
    assert len(exp.space) == 0 and exp.space.names == [] and exp.values_at() == {}
    mat = exp.material(exp.values_at())
    # every property of the contact model: the fixed ones, the wall twins following them, defaults
    assert set(mat.values) == {
        n for n, p in CATALOGUE.items() if "hertz_sjkr2" in p.models and p.sets is None
    }
    assert (mat["density"], mat["youngs_modulus"], mat["youngs_modulus_wall"]) == (1500.0, 5e6, 5e6)
    assert (mat["friction"], mat["friction_wall"]) == (0.3, 0.3)
    assert mat["cohesion_energy_density_wall"] == mat["cohesion_energy_density"] == 1e4
    assert mat["restitution"] == CATALOGUE["restitution"].default == 0.5
    plan = plan_ft4(exp.measurements[0].settings, mat, get_preset(exp.preset), exp.seed)
    deck = write_ft4_deck(tmp_path / "run", plan)
    text = deck.read_text()
    assert "density constant 1500 " in text and f"insert/pack seed {prime_seed(1, 2)} " in text
    with pytest.raises(CalibError) as info:
        pb_design(exp)
    assert info.value.field == "parameters"


def test_shipped_experiments_load():
    names = [p.parent.name for p in EXPERIMENTS]
    assert names == [
        "powder1_free_flowing",
        "powder2_cohesive",
        "quickstart",
        "quickstart_compressibility",
        "quickstart_cycle",
        "quickstart_heap",
        "quickstart_joint",
        "quickstart_shear_cell",
        "quickstart_two_beds",
    ]
    # the heap's and the compressibility's tolerances are their decks' replicate scatter
    assert load_experiment(EXPERIMENTS[5].parent).tolerances == {"angle_of_repose": 0.15}
    assert load_experiment(EXPERIMENTS[3].parent).tolerances == {"compressibility_nrmse": 0.25}
    assert load_experiment(EXPERIMENTS[7].parent).tolerances == {"shear_nrmse": 0.25}
    # the cycle's tolerances are its own deck's replicate scatter (see its [targets])
    cycle = {
        "bfe": 0.45,
        "bulk_density": 0.025,
        "torque_nrmse": 0.50,
        "specific_energy": 0.60,
        "conditioned_bulk_density": 0.02,
    }
    for path in EXPERIMENTS:
        exp = load_experiment(path)
        for name in [m.name for m in exp.measurements if m.rig_name == "ft4_bfe"]:
            prefix = f"{name}." if name else ""
            expected = (
                cycle
                if exp.name == "quickstart_cycle"
                else {"bfe": 0.25, "bulk_density": 0.02, "torque_nrmse": 0.60}
            )
            assert {k: exp.tolerances[prefix + k] for k in expected} == expected, path
        assert (exp.seed, exp.max_runs, exp.smallest_design) == (1, 24, False), path
        # powder 1's surface-energy Bond number is fixed: it moved nothing in its screening study
        assert (
            len(exp.space)
            == {
                "quickstart": 4,
                "quickstart_two_beds": 4,
                "quickstart_cycle": 4,
                "quickstart_heap": 4,
                "quickstart_compressibility": 4,
                "quickstart_shear_cell": 4,
                "quickstart_joint": 4,
                "powder1_free_flowing": 6,
                "powder2_cohesive": 7,
            }[exp.name]
        ), path
        exp.material(exp.values_at())


def test_per_trial_seeds_differ_by_point_and_repeat_on_resume(tmp_path):
    from calib.study.trial import PER_TRIAL_BASE, insertion_seed

    common = load_experiment(write(tmp_path, BASE))
    assert common.seeds == "common"
    assert insertion_seed(common, common.values_at()) == common.seed
    exp = load_experiment(write(tmp_path, BASE + '\n[calibration]\nseeds = "per-trial"\n'))
    a, b = exp.values_at(), exp.values_at({"friction": 0.3})
    sa, sb = insertion_seed(exp, a), insertion_seed(exp, b)
    assert sa != sb and sa == insertion_seed(exp, dict(a)) and MAX_SEED >= sa >= PER_TRIAL_BASE
    # calib noise's replicates at one point (seeds S, S + 1) are other realisations
    assert insertion_seed(dataclasses.replace(exp, seed=2), a) != sa
    with pytest.raises(CalibError, match="calibration.seeds"):
        load_experiment(write(tmp_path, BASE + '\n[calibration]\nseeds = "each"\n'))
