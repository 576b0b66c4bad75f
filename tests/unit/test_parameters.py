"""ParameterSpace: coded <-> physical, including a space without parameters."""

from __future__ import annotations

import numpy as np
import pytest

from calib.parameters import Parameter, ParameterSpace


def test_empty_space_maps_n_rows_to_n_rows_of_nothing():
    space = ParameterSpace()
    assert len(space) == 0 and space.names == []
    assert space.center() == {}
    assert space.to_physical(np.zeros((5, 0))).shape == (5, 0)
    assert space.to_coded(np.zeros((3, 0))).shape == (3, 0)
    assert space.to_physical(np.zeros(0)).shape == (1, 0)  # one row, as for a 1-D row of k values
    assert space.as_dict(space.to_physical(np.zeros((1, 0)))[0]) == {}
    assert space.from_dict({"friction": 0.3}).shape == (0,)


def test_center_and_round_trip():
    space = ParameterSpace(
        (Parameter("friction", 0.2, 0.8), Parameter("surface_energy", 1e-4, 1e-2, scale="log"))
    )
    center = space.center()
    assert center["friction"] == pytest.approx(0.5)
    assert center["surface_energy"] == pytest.approx(1e-3)  # the geometric mean
    coded = np.array([[-1.0, 1.0], [0.5, -0.5]])
    physical = space.to_physical(coded)
    np.testing.assert_allclose(physical, [[0.2, 1e-2], [0.65, 10**-3.5]], rtol=1e-12)
    np.testing.assert_allclose(space.to_coded(physical), coded, atol=1e-12)
