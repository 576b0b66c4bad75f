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
