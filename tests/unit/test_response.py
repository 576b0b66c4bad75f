from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from calib.doe.designs import design_table, plackett_burman
from calib.doe.estimate import Estimate, estimate_toml, first_estimate, write_estimate_toml
from calib.doe.response import LinearResponseModel, ranking, sensitivity_matrix, t_critical
from calib.errors import CalibError
from calib.parameters import Parameter, ParameterSpace

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

NAMES = ["restitution", "friction", "rolling_friction", "surface_energy", "youngs_modulus"]
COEF = np.array(
    [
        [12.0, -30.0, 4.0, 55.0, 0.5],  # bfe_mJ
        [-0.02, -0.05, -0.01, -0.2, 0.0],  # bulk_density_g_ml
        [0.3, 0.8, 0.1, 1.5, 0.05],  # torque_mNm_at_50pct
    ]
)
INTERCEPT = np.array([400.0, 2.5, 6.0])
RESPONSES = ["bfe_mJ", "bulk_density_g_ml", "torque_mNm_at_50pct"]


def _space() -> ParameterSpace:
    return ParameterSpace(
        (
            Parameter("restitution", 0.2, 0.8),
            Parameter("friction", 0.1, 0.9),
            Parameter("rolling_friction", 0.01, 0.5),
            Parameter("surface_energy", 1e-4, 1e-1, unit="J/m2", scale="log"),
            Parameter(
                "youngs_modulus",
                5e6,
                5e8,
                unit="Pa",
                scale="log",
                display_unit="MPa",
                display_factor=1e6,
            ),
        )
    )


def _data(noise: float = 0.0, seed: int = 7):
    design = plackett_burman(len(NAMES))
    x = design.factors
    y = x @ COEF.T + INTERCEPT
    if noise:
        y = y + np.random.default_rng(seed).normal(0.0, noise, size=y.shape)
    return design, pd.DataFrame(x, columns=NAMES), pd.DataFrame(y, columns=RESPONSES)


def _model(noise: float = 0.0) -> LinearResponseModel:
    design, x, y = _data(noise)
    return LinearResponseModel().fit(x, y, dummies=design.dummies)


def test_recovers_known_coefficients_exactly():
    model = _model()
    np.testing.assert_allclose(model.coef_, COEF, atol=1e-10)
    np.testing.assert_allclose(model.intercept_, INTERCEPT, atol=1e-10)
    np.testing.assert_allclose(model.effects_, 2 * COEF, atol=1e-10)
    np.testing.assert_allclose(model.r2_, 1.0, atol=1e-12)
    np.testing.assert_array_equal(model.n_used_, [12, 12, 12])
    assert list(model.feature_names_in_) == NAMES
    assert model.response_names_ == RESPONSES
    np.testing.assert_allclose(model.noise_, 0.0, atol=1e-10)
    np.testing.assert_array_equal(sensitivity_matrix(model), model.coef_)
    x = np.array([[0.5, -0.25, 0.0, 1.0, -1.0]])
    np.testing.assert_allclose(model.predict(x), x @ COEF.T + INTERCEPT, atol=1e-10)
    assert model.get_params() == {"fit_intercept": True}


def test_fit_on_a_design_table_uses_parameter_names():
    space = _space()
    design = plackett_burman(len(space))
    df = design_table(space, design)
    y = design.factors @ COEF.T + INTERCEPT
    model = LinearResponseModel().fit(df[[f"coded_{n}" for n in NAMES]], y)
    assert model.parameter_names_ == NAMES
    assert model.response_names_ == ["y0", "y1", "y2"]
    assert np.all(np.isnan(model.noise_))


def test_ranking_orders_effects():
    table = ranking(_model())
    bfe = table[table["response"] == "bfe_mJ"]
    assert bfe["parameter"].tolist() == [
        "surface_energy",
        "friction",
        "restitution",
        "rolling_friction",
        "youngs_modulus",
    ]
    assert bfe["rank"].tolist() == [1, 2, 3, 4, 5]
    np.testing.assert_allclose(bfe["effect"], [110.0, -60.0, 24.0, 8.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(bfe["abs_effect"], [110.0, 60.0, 24.0, 8.0, 1.0], atol=1e-9)
    density = table[table["response"] == "bulk_density_g_ml"]
    assert density["parameter"].iloc[0] == "surface_energy"
    # A zero effect is never significant, even with noise at round-off.
    assert not density.loc[density["parameter"] == "youngs_modulus", "significant"].item()
    assert list(table.columns) == [
        "response",
        "rank",
        "parameter",
        "effect",
        "coefficient",
        "abs_effect",
        "t_value",
        "significant",
        "r2",
        "noise",
    ]
    assert len(table) == 15


def test_noise_from_dummies_has_the_right_order():
    sigma = 0.5
    # Standard error of an effect in a 12-run design: 2 sigma / sqrt(12) = 0.289.
    expected = 2 * sigma / np.sqrt(12)
    noises = np.array(
        [
            LinearResponseModel().fit(x, y, dummies=d.dummies).noise_
            for d, x, y in (_data(sigma, seed) for seed in range(60))
        ]
    )
    assert np.sqrt(np.mean(noises**2)) == pytest.approx(expected, rel=0.15)

    design, x, y = _data(sigma, seed=3)
    model = LinearResponseModel().fit(x, y, dummies=design.dummies)
    # Dummy effect = mean(y at +1) - mean(y at -1) of an unused column.
    d0 = design.dummies[:, 0]
    direct = y.to_numpy()[d0 > 0].mean(axis=0) - y.to_numpy()[d0 < 0].mean(axis=0)
    np.testing.assert_allclose(model.dummy_effects_[:, 0], direct, atol=1e-12)
    np.testing.assert_allclose(model.noise_, np.sqrt(np.mean(model.dummy_effects_**2, axis=1)))
    np.testing.assert_allclose(model.t_, model.effects_ / model.noise_[:, None])
    table = ranking(model)
    bfe = table[table["response"] == "bfe_mJ"].set_index("parameter")
    threshold = t_critical(6)
    assert threshold == pytest.approx(2.4469, abs=1e-4)
    assert bfe.loc["surface_energy", "significant"]
    assert bool(bfe.loc["youngs_modulus", "significant"]) == (
        abs(bfe.loc["youngs_modulus", "t_value"]) > threshold
    )
    assert (bfe["significant"] == (bfe["t_value"].abs() > threshold)).all()


def test_nan_rows_are_excluded_per_response():
    design, x, y = _data()
    y.iloc[[2, 5], 0] = np.nan
    y.iloc[9, 2] = np.nan
    model = LinearResponseModel().fit(x, y, dummies=design.dummies)
    np.testing.assert_array_equal(model.n_used_, [10, 12, 11])
    np.testing.assert_allclose(model.coef_, COEF, atol=1e-10)
    np.testing.assert_allclose(model.noise_, 0.0, atol=1e-10)


def test_weighted_fit_follows_the_heavy_rows():
    design, x, y = _data()
    y = y.copy()
    y.iloc[0, 0] += 100.0
    w = np.ones(12)
    w[0] = 1e-12
    model = LinearResponseModel().fit(x, y, sample_weight=w)
    np.testing.assert_allclose(model.coef_[0], COEF[0], atol=1e-6)
    unweighted = LinearResponseModel().fit(x, y)
    # An outlier of 100 in one of 12 runs moves every coefficient by 100/12 in size.
    np.testing.assert_allclose(np.abs(unweighted.coef_[0] - COEF[0]), 100.0 / 12.0, atol=1e-9)


def test_too_few_finished_runs_is_a_user_error():
    design, x, y = _data()
    y.iloc[:7, 1] = np.nan  # 5 rows left, 6 unknowns
    with pytest.raises(CalibError, match="not enough finished runs.*bulk_density_g_ml"):
        LinearResponseModel().fit(x, y)


def test_first_estimate_recovers_a_known_point():
    # Five responses fix five parameters: the three above and two more.
    coef = np.vstack([COEF, [[1.0, 0.0, 0.0, 0.0, 2.0], [0.0, 1.0, -3.0, 0.0, 0.0]]])
    names = [*RESPONSES, "height_mm", "time_s"]
    x = plackett_burman(5).factors
    y = pd.DataFrame(x @ coef.T + [*INTERCEPT, 10.0, 20.0], columns=names)
    model = LinearResponseModel().fit(pd.DataFrame(x, columns=NAMES), y)
    space = _space()
    truth = np.array([0.3, -0.45, 0.1, 0.6, -0.2])
    targets = dict(zip(names, model.predict(truth)[0], strict=True))
    est = first_estimate(model, space, targets)
    np.testing.assert_allclose(est.coded, truth, atol=1e-6)
    assert est.success
    assert est.at_bounds == []
    assert est.cost < 1e-20
    assert est.values["surface_energy"] == pytest.approx(10 ** (-2.5 + 1.5 * 0.6))
    assert est.predicted["bfe_mJ"] == pytest.approx(targets["bfe_mJ"], rel=1e-10)
    assert max(abs(v) for v in est.residuals.values()) < 1e-9


def test_first_estimate_reports_unreachable_targets_at_bounds():
    model = _model()
    space = _space()
    # BFE above its largest modelled value (400 + 12 + 30 + 4 + 55 + 0.5 = 501.5 mJ).
    est = first_estimate(model, space, {"bfe_mJ": 1000.0, "unknown_N": 3.0})
    np.testing.assert_allclose(est.coded, [1, -1, 1, 1, 1])
    assert est.at_bounds == NAMES
    assert est.predicted["bfe_mJ"] == pytest.approx(501.5)
    assert est.residuals == {"bfe_mJ": pytest.approx((501.5 - 1000.0) / 1000.0)}
    assert est.ignored_targets == ["unknown_N"]
    # cost = 0.5 * residual^2
    assert est.cost == pytest.approx(0.5 * (498.5 / 1000.0) ** 2)


def test_first_estimate_scales_weights_and_errors():
    model = _model()
    space = _space()
    with pytest.raises(CalibError, match="no target matches"):
        first_estimate(model, space, {"dosing_mass_g": 1.0})
    with pytest.raises(CalibError, match="scale"):
        first_estimate(model, space, {"bfe_mJ": 450.0}, scales={"bfe_mJ": 0.0})
    with pytest.raises(CalibError, match="target"):
        first_estimate(model, space, {"bfe_mJ": float("nan")})
    est = first_estimate(model, space, {"bfe_mJ": 450.0}, scales={"bfe_mJ": 10.0})
    assert est.scales == {"bfe_mJ": 10.0}
    assert est.predicted["bfe_mJ"] == pytest.approx(450.0, abs=1e-6)
    # A zero target is scaled by the modelled half-range of the response, 101.5 mJ.
    zero = first_estimate(model, space, {"bfe_mJ": 0.0})
    assert zero.scales == {"bfe_mJ": pytest.approx(101.5)}


def test_estimate_toml_round_trips(tmp_path):
    model = _model()
    space = _space()
    est = first_estimate(model, space, {"bfe_mJ": 1000.0, "bulk_density_g_ml": 2.45})
    path = write_estimate_toml(tmp_path / "out" / "estimate.toml", est, space)
    assert path.read_text() == estimate_toml(est, space)
    assert [p.name for p in path.parent.iterdir()] == ["estimate.toml"]
    with path.open("rb") as fh:
        data = tomllib.load(fh)
    assert data["estimate"]["success"] is est.success
    assert data["estimate"]["at_bounds"] == est.at_bounds
    assert data["estimate"]["cost"] == est.cost
    assert data["units"] == {
        "restitution": "-",
        "friction": "-",
        "rolling_friction": "-",
        "surface_energy": "J/m2",
        "youngs_modulus": "MPa",
    }
    assert data["parameters"]["youngs_modulus"] == est.values["youngs_modulus"] / 1e6
    for j, name in enumerate(NAMES):
        assert data["coded"][name] == est.coded[j]
    assert data["predicted"] == est.predicted
    assert data["residuals"] == est.residuals
    assert data["targets"] == {"bfe_mJ": 1000.0, "bulk_density_g_ml": 2.45}


# floats whose shortest repr is long, subnormal, huge, negative zero: each must come back bit for
# bit
AWKWARD = [
    0.1 + 0.2,
    1 / 3,
    5e-324,
    2.2250738585072014e-308,
    1e22,
    1.7976931348623157e308,
    -0.0,
    123456789.12345679,
]


def test_estimate_toml_floats_round_trip_exactly_and_non_finite_as_toml_nan_inf():
    space = _space()
    coded = np.array([AWKWARD[0], -AWKWARD[1], 1.0, -1.0, AWKWARD[6]])
    values = space.as_dict(space.to_physical(coded[None, :])[0])
    predicted = {f"r{i}": v for i, v in enumerate(AWKWARD)} | {
        "nan": float("nan"),
        "up": np.inf,
        "down": -np.inf,
    }
    est = Estimate(
        coded=coded,
        values=values,
        predicted=predicted,
        residuals={"torque at 50 %": np.float64(AWKWARD[1])},  # a key TOML must quote
        success=np.bool_(False),
        cost=AWKWARD[0],
        at_bounds=["friction"],
        targets={"bfe_mJ": AWKWARD[7]},
    )
    text = estimate_toml(est, space)
    data = tomllib.loads(text)
    assert data["estimate"] == {
        "success": False,
        "cost": 0.30000000000000004,
        "at_bounds": ["friction"],
    }
    for i, v in enumerate(AWKWARD):
        got = data["predicted"][f"r{i}"]
        assert got.hex() == v.hex(), (got, v)
    assert str(data["predicted"]["r6"]) == "-0.0"
    assert math.isnan(data["predicted"]["nan"])
    assert data["predicted"]["up"] == math.inf and data["predicted"]["down"] == -math.inf
    assert "nan = nan\nup = inf\ndown = -inf\n" in text
    assert data["residuals"] == {"torque at 50 %": 1 / 3}
    assert '"torque at 50 %" = ' in text
    assert data["targets"] == {"bfe_mJ": 123456789.12345679}
    for j, p in enumerate(space):
        assert data["coded"][p.name].hex() == float(coded[j]).hex()
        assert data["parameters"][p.name] == values[p.name] / p.display_factor
    # the comments that say what the numbers mean are kept
    assert "[parameters] # in the units of [units]" in text
    assert "[coded] # -1 = lower bound, +1 = upper bound" in text
    assert text.startswith("# First estimate of the parameters")
