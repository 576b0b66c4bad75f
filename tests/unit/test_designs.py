from __future__ import annotations

import numpy as np
import pytest

from calib.doe.designs import (
    coded_from_table,
    design_table,
    dummies_from_table,
    pb_runs,
    physical_from_table,
    plackett_burman,
)
from calib.errors import CalibError
from calib.parameters import Parameter, ParameterSpace


def _space() -> ParameterSpace:
    return ParameterSpace(
        (
            Parameter("restitution", 0.2, 0.8),
            Parameter("surface_energy", 1e-4, 1e-2, unit="J/m2", scale="log"),
            Parameter(
                "youngs_modulus",
                5e6,
                5e8,
                unit="Pa",
                scale="log",
                display_unit="MPa",
                display_factor=1e6,
            ),
            Parameter("friction", 0.1, 0.9),
        )
    )


def test_twelve_run_design_is_balanced_and_orthogonal():
    design = plackett_burman(11)
    x = design.coded
    assert x.shape == (12, 11)
    assert set(np.unique(x)) == {-1.0, 1.0}
    np.testing.assert_array_equal(x.sum(axis=0), np.zeros(11))
    np.testing.assert_array_equal(x.T @ x, 12 * np.eye(11))
    assert design.factor_columns == 11
    assert design.dummy_names == []


def test_fewer_factors_keep_twelve_runs_with_dummies():
    design = plackett_burman(5)
    assert design.coded.shape == (12, 11)
    assert design.factors.shape == (12, 5)
    assert design.dummy_names == [f"dummy_{i}" for i in range(1, 7)]
    np.testing.assert_array_equal(design.dummies, design.coded[:, 5:])


@pytest.mark.parametrize(("n", "runs"), [(1, 4), (3, 4), (4, 8), (7, 8), (8, 12), (11, 12)])
def test_smallest_design_that_fits(n, runs):
    design = plackett_burman(n, smallest=True)
    assert design.coded.shape == (runs, runs - 1)
    np.testing.assert_array_equal(design.coded.T @ design.coded, runs * np.eye(runs - 1))
    assert len(design.dummy_names) == runs - 1 - n


def test_more_than_eleven_factors_take_the_next_size():
    assert pb_runs(12) == 16
    assert pb_runs(16) == 20
    design = plackett_burman(13)
    assert design.coded.shape == (16, 15)
    np.testing.assert_array_equal(design.coded.T @ design.coded, 16 * np.eye(15))


@pytest.mark.parametrize("bad", [0, -2, 2.5, True])
def test_bad_factor_count_is_a_user_error(bad):
    with pytest.raises(CalibError):
        plackett_burman(bad)


def test_seed_permutes_runs_reproducibly():
    standard = plackett_burman(7, seed=None).coded
    a = plackett_burman(7, seed=1).coded
    np.testing.assert_array_equal(a, plackett_burman(7, seed=1).coded)
    b = plackett_burman(7, seed=2).coded
    assert not np.array_equal(a, b)
    assert not np.array_equal(a, standard)

    # The same rows, in another order: sort rows lexicographically to compare.
    def rows(m):
        return sorted(map(tuple, m))

    assert rows(a) == rows(b) == rows(standard)
    # The permutation is numpy's default_rng(seed).
    np.testing.assert_array_equal(a, standard[np.random.default_rng(1).permutation(12)])


def test_design_is_read_only():
    design = plackett_burman(3)
    with pytest.raises(ValueError):
        design.coded[0, 0] = 5.0


def test_coded_physical_linear_and_log():
    lin = Parameter("restitution", 0.2, 0.8)
    log = Parameter("surface_energy", 1e-4, 1e-2, unit="J/m2", scale="log")
    assert lin.to_physical(-1.0) == pytest.approx(0.2)
    assert lin.to_physical(0.0) == pytest.approx(0.5)
    assert lin.to_physical(1.0) == pytest.approx(0.8)
    assert log.to_physical(-1.0) == pytest.approx(1e-4)
    assert log.to_physical(0.0) == pytest.approx(1e-3)  # geometric mean
    assert log.to_physical(1.0) == pytest.approx(1e-2)
    assert log.to_coded(1e-3) == pytest.approx(0.0, abs=1e-12)
    assert lin.to_coded(0.35) == pytest.approx(-0.5)


def test_design_table_columns_and_values():
    space = _space()
    design = plackett_burman(4, seed=None)
    df = design_table(space, design)
    assert list(df.columns) == [
        "run",
        "coded_restitution",
        "coded_surface_energy",
        "coded_youngs_modulus",
        "coded_friction",
        *[f"coded_dummy_{i}" for i in range(1, 8)],
        "restitution",
        "surface_energy_J_m2",
        "youngs_modulus_MPa",
        "friction",
    ]
    np.testing.assert_array_equal(df["run"], np.arange(1, 13))
    high = df["coded_youngs_modulus"] > 0
    np.testing.assert_allclose(df.loc[high, "youngs_modulus_MPa"], 500.0)
    np.testing.assert_allclose(df.loc[~high, "youngs_modulus_MPa"], 5.0)
    low = df["coded_surface_energy"] < 0
    np.testing.assert_allclose(df.loc[low, "surface_energy_J_m2"], 1e-4)
    np.testing.assert_array_equal(dummies_from_table(df), design.dummies)

    si = physical_from_table(space, df)
    np.testing.assert_allclose(si[high.to_numpy(), 2], 5e8)
    np.testing.assert_allclose(si, space.to_physical(design.factors), rtol=1e-12)
    np.testing.assert_allclose(coded_from_table(space, df), design.factors, atol=1e-12)


def test_physical_from_table_falls_back_to_coded_and_reports_missing():
    space = _space()
    df = design_table(space, plackett_burman(4))
    only_coded = df.drop(columns=["youngs_modulus_MPa"])
    np.testing.assert_allclose(
        physical_from_table(space, only_coded), physical_from_table(space, df), rtol=1e-12
    )
    with pytest.raises(CalibError, match="youngs_modulus"):
        physical_from_table(space, only_coded.drop(columns=["coded_youngs_modulus"]))


def test_design_table_rejects_a_mismatched_space():
    with pytest.raises(CalibError, match="4 parameters"):
        design_table(_space(), plackett_burman(5))
