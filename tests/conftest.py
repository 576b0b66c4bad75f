"""Shared fixtures.

Tests marked ``liggghts`` run the real binary.  On a user's machine without LIGGGHTS they skip;
under CI (``CI`` set) a missing binary is a failure, never a skip.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _find_liggghts() -> str | None:
    env = os.environ.get("CALIB_LIGGGHTS")
    if env:
        return env if Path(env).exists() or shutil.which(env) else None
    return shutil.which("liggghts")


@pytest.fixture(scope="session")
def liggghts_bin() -> str:
    """Path of the real LIGGGHTS binary (skips off CI when absent, fails under CI)."""
    found = _find_liggghts()
    if found is None:
        if os.environ.get("CI"):
            pytest.fail("LIGGGHTS is not installed but CI is set: the liggghts tests must run")
        pytest.skip("LIGGGHTS not installed (apt-get install -y --no-install-recommends liggghts)")
    return found


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


EEPA_MATERIAL = """[material]
youngs_modulus = { value = 5, unit = "MPa" }
poisson_ratio = 0.3
restitution = 0.5
density = 6000
friction_wall = 0.3
rolling_friction = 0.1
rolling_friction_wall = 0.1

[parameters.plasticity_ratio]
low = 1.5
high = 10
scale = "log"

[parameters.friction]
low = 0.2
high = 0.8
"""


@pytest.fixture
def eepa_compressibility(tmp_path) -> Path:
    """The shipped compressibility experiment with an EEPA material near powder 1's (k2/k1 and
    friction its parameters), without measured data: a directory in tmp_path."""
    exp = tmp_path / "eepa_compressibility"
    shutil.copytree(REPO / "experiments" / "quickstart_compressibility", exp)
    text = (exp / "experiment.toml").read_text()
    head = text[:text.index("[material]")].replace('contact_model = "hertz_sjkr2"', 'contact_model = "eepa"')
    (exp / "experiment.toml").write_text(head + EEPA_MATERIAL)
    return exp
