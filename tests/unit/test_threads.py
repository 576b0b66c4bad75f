"""calib keeps numpy's BLAS and OpenMP to one thread unless the user set them
(calib/__init__.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PROBE = (
    "import calib, numpy, scipy.linalg, sklearn.gaussian_process, threadpoolctl, json; "
    "print(json.dumps([i['num_threads'] for i in threadpoolctl.threadpool_info()]))"
)


def _threads(**env) -> list[int]:
    clean = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    clean["PYTHONPATH"] = str(REPO)
    out = subprocess.run(
        [sys.executable, "-c", PROBE],
        env={**clean, **env},
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout)


def test_one_blas_thread_by_default_and_the_users_choice_kept():
    assert _threads() and set(_threads()) == {1}
    assert 2 in _threads(OPENBLAS_NUM_THREADS="2")
