"""Shared fixtures.

Tests marked ``liggghts`` run the real binary.  On a user's machine without LIGGGHTS they skip;
under CI (``CI`` set) a missing binary is a failure, never a skip.

The driver's tests run on a fake backend (``fake_backend``): synthetic FT4 results, no LIGGGHTS,
with a stand-in binary (``binary``) whose version line is ``fake_build``.
"""

from __future__ import annotations

import math
import os
import shutil
import stat
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pytest

import calib  # noqa: F401  (first: it keeps numpy's BLAS to one thread; see calib/__init__.py)
from calib.rigs.ft4 import analysis as ft4_results
from calib.runs.spec import run_id
from calib.runs.workspace import RESULT, atomic_write_json

REPO = Path(__file__).resolve().parents[1]
QUICKSTART = REPO / "experiments" / "quickstart"
#: the LIGGGHTS build the specs of tests name (a run id names a build; any fixed string)
BUILD = "LIGGGHTS (Version test build)"
#: the version line of the stand-in binary, so the build of every run the fake backend answers
FAKE_BUILD = "LIGGGHTS (Version fake build for the loop tests)"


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
def quickstart() -> Path:
    """The shipped quickstart experiment's directory (copy it before editing it)."""
    return QUICKSTART


@pytest.fixture(scope="session")
def build() -> str:
    """A fixed LIGGGHTS build for specs made without a binary."""
    return BUILD


@pytest.fixture(scope="session")
def fake_build() -> str:
    """The build the stand-in binary (``binary``) reports: the build of the fake backend's runs."""
    return FAKE_BUILD


@pytest.fixture
def binary(tmp_path) -> str:
    """A stand-in binary: only its version line is ever asked for (the fake backend runs
    nothing)."""
    path = tmp_path / "liggghts"
    path.write_text(f"#!/bin/sh\necho '{FAKE_BUILD}'\n")
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return str(path)


class FakeBackend:
    """Synchronous backend: each submit writes a synthetic result (or raises) and returns a done
    future.

    The result is a smooth function of the material: the measured curve of the experiment's first
    measurement scaled by how far the run's parameters are from a hidden truth (coded units),
    written as ``result.json`` like a real run's.  It counts its submissions per run directory;
    it can raise for chosen submissions, or interrupt the study after N of them.
    """

    def __init__(
        self,
        experiment,
        truth_coded,
        *,
        raise_for: set[int] = frozenset(),
        interrupt_after: int | None = None,
        jobs: int = 1,
    ):
        self.experiment = experiment
        self.truth = np.asarray(truth_coded, dtype=float)
        self.jobs = jobs
        self.raise_for = set(raise_for)  # submission numbers (1-based) that raise
        self.interrupt_after = interrupt_after
        self.submits: dict[str, int] = {}
        self.n = 0
        curve = experiment.measurements[0].measured.curve
        self.curve = curve

    def submit(self, run_dir, spec, *, binary, timeout_s, mpi):
        if self.interrupt_after is not None and self.n >= self.interrupt_after:
            raise KeyboardInterrupt
        self.n += 1
        self.submits[Path(run_dir).name] = self.submits.get(Path(run_dir).name, 0) + 1
        fut: Future = Future()
        if self.n in self.raise_for:
            fut.set_exception(RuntimeError(f"boom in submission {self.n}"))
            return fut
        fut.set_result(self._result(Path(run_dir), spec))
        return fut

    def _result(self, run_dir: Path, spec: dict) -> dict:
        space = self.experiment.space
        x = space.to_coded(space.from_dict(spec["material"])[None, :])[0]
        d = x - self.truth
        curve = self.curve.copy()
        scale = math.exp(1.2 * d[0] + 0.8 * d[1] + 0.3 * d[2] + 0.6 * d[3])
        curve["torque_mNm"] = curve["torque_mNm"] * scale
        curve["force_N"] = curve["force_N"] * scale
        curve.to_csv(run_dir / "ft4.csv", index=False)
        blade = 19.5e-3
        first = self.experiment.measurements[0]
        result = {
            "status": "ok",
            "reason": None,
            "run_id": run_id(spec),
            "bfe_mJ": ft4_results.bfe_from_curve(curve, blade, first.settings.helix_angle) * 1e3,
            "bulk_density_g_ml": first.measured.bulk_density_g_ml
            * (1 + 0.02 * d[0] + 0.03 * d[2] - 0.04 * d[3]),
            "torque_curve": ft4_results.torque_at_fractions(curve),
        }
        atomic_write_json(run_dir / RESULT, result)
        return result

    def cancel(self):
        pass

    def close(self):
        pass


@pytest.fixture
def fake_backend() -> type[FakeBackend]:
    """The fake backend's class: ``fake_backend(experiment, truth_coded, ...)`` makes one (see
    :class:`FakeBackend`); a test may subclass it to change its results."""
    return FakeBackend


@pytest.fixture(scope="session")
def sphere_quickstart(tmp_path_factory) -> Path:
    """The quickstart as a cheaper deck for the driver's logic on real runs: spheres (no fix
    multisphere) and the blade at twice the standard tip speed (half the descent's steps), a run in
    about 45 % of the quickstart's time.  Copy it before editing it."""
    exp = tmp_path_factory.mktemp("sphere_quickstart") / "quickstart"
    shutil.copytree(REPO / "experiments" / "quickstart", exp)
    text = (exp / "experiment.toml").read_text()
    text = (
        text.replace('particle_shape = "bisphere"', 'particle_shape = "sphere"')
        .replace("aspect_ratio = 1.25\n", "")
        .replace("tip_speed_mm_s = 100", "tip_speed_mm_s = 200")
    )
    assert (
        'particle_shape = "sphere"' in text
        and "tip_speed_mm_s = 200" in text
        and "aspect_ratio" not in text
    )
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
    head = text[: text.index("[material]")].replace(
        'contact_model = "hertz_sjkr2"', 'contact_model = "eepa"'
    )
    (exp / "experiment.toml").write_text(head + EEPA_MATERIAL)
    return exp


class Png:
    """A plot a test checks: the file decodes as a PNG, its size in pixels is its figure's
    (``figsize`` inches times ``dpi``; ``figsize=None``: a square of any size), and it is not one
    flat colour.  ``share(colour)`` is the fraction of its pixels of that colour (a matplotlib
    colour, within ``tol`` per channel), of the whole image or of a part (``columns``, a slice of
    its width): whether a curve of that colour was drawn there."""

    def __init__(self, path: Path, figsize: tuple[float, float] | None, dpi: float):
        from matplotlib import image

        assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
        self.rgb = image.imread(path)[..., :3]
        height, width = self.rgb.shape[:2]
        if figsize is None:
            assert width == height, f"{path}: {width} x {height} px, not square"
        else:
            expected = (round(figsize[0] * dpi), round(figsize[1] * dpi))
            assert (width, height) == expected, f"{path}: {width} x {height} px, not {expected}"
        assert np.ptp(self.rgb.reshape(-1, 3), axis=0).max() > 0.5, f"{path} is one flat colour"

    def share(self, colour, columns: slice = slice(None), tol: float = 0.08) -> float:
        from matplotlib.colors import to_rgb

        part = self.rgb[:, columns]
        return float(np.mean(np.all(np.abs(part - np.array(to_rgb(colour))) <= tol, axis=-1)))


@pytest.fixture(scope="session")
def png() -> type[Png]:
    """``png(path, figsize, dpi)``: a checked plot (see :class:`Png`)."""
    return Png
