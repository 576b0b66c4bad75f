"""Shared fixtures.

Tests marked ``liggghts`` run the real binary.  On a user's machine without LIGGGHTS they skip;
under CI (``CI`` set) a missing binary is a failure, never a skip.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

import calib  # noqa: F401  (first: it keeps numpy's BLAS to one thread; see calib/__init__.py)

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


@pytest.fixture(scope="session")
def sphere_quickstart(tmp_path_factory) -> Path:
    """The quickstart as a cheaper deck for the driver's logic on real runs: spheres (no fix
    multisphere) and the blade at twice the standard tip speed (half the descent's steps), a run in
    about 45 % of the quickstart's time.  Copy it before editing it."""
    exp = tmp_path_factory.mktemp("sphere_quickstart") / "quickstart"
    shutil.copytree(REPO / "experiments" / "quickstart", exp)
    text = (exp / "experiment.toml").read_text()
    text = (text.replace('particle_shape = "bisphere"', 'particle_shape = "sphere"')
            .replace("aspect_ratio = 1.25\n", "").replace("tip_speed_mm_s = 100", "tip_speed_mm_s = 200"))
    assert 'particle_shape = "sphere"' in text and "tip_speed_mm_s = 200" in text and "aspect_ratio" not in text
    (exp / "experiment.toml").write_text(text)
    return exp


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
