"""One run, whatever its deck: dispatch to the deck's ``execute`` and make every failure a file.

``execute_spec`` is what every backend runs.  It looks the rig up by ``spec["deck"]``
(``calib.rigs.get_rig``) and calls its ``execute(run_dir, spec, binary, timeout_s=..., mpi=...,
cancel=...)``, which renders, runs LIGGGHTS and parses.  Whatever goes wrong inside (an exception
in rendering, running or parsing: a bug, a cut-off output file, a full disk) ends as a failed
``result.json`` with the reason, and the traceback in ``calib_error.txt``: a run never stops a
study and never stays without a result to be submitted again.  Two things are not a run's failure
and are re-raised: ``Cancelled`` (the study was interrupted: no result, the run is resumed)
and ``calib.errors.SetupError`` (LIGGGHTS cannot start on this machine at all: the same for
every run).
"""

from __future__ import annotations

import time
import traceback
from pathlib import Path

from .. import __version__
from ..errors import CalibError, SetupError
from ..rigs import get_rig
from ..runs.liggghts import Cancelled
from ..runs.spec import run_id
from ..runs.workspace import RESULT, atomic_write_json, atomic_write_text, read_result

ERROR_FILE = "calib_error.txt"


def execute_spec(
    run_dir: Path,
    spec: dict,
    binary: str,
    *,
    timeout_s: float | None = None,
    mpi: int = 1,
    cancel=None,
) -> dict:
    """Run one spec in its directory; always returns (and has written) its result, or raises
    Cancelled / SetupError."""
    run_dir = Path(run_dir)
    started = time.time()
    (run_dir / ERROR_FILE).unlink(missing_ok=True)  # an earlier attempt's
    try:
        try:
            rig = get_rig(str(spec.get("deck")))
        except CalibError as exc:  # a spec of a rig this installation lacks: that run's failure
            raise ValueError(exc.detail) from None
        return rig.execute(run_dir, spec, binary, timeout_s=timeout_s, mpi=mpi, cancel=cancel)
    except (Cancelled, SetupError, KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:
        return record_failure(run_dir, spec, exc, started)


def record_failure(
    run_dir: Path, spec: dict, exc: BaseException, started: float | None = None
) -> dict:
    """Write a failed ``result.json`` for a run that ended in an exception (keeps a finished
    one)."""
    run_dir = Path(run_dir)
    done = read_result(run_dir)
    if done is not None:
        return done
    reason = f"calib failed inside the run: {type(exc).__name__}: {exc}"
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(
        run_dir / ERROR_FILE, "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    )
    result = {
        "status": "failed",
        "reason": reason.splitlines()[0],
        "run_id": run_id(spec),
        "calib_version": __version__,
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(started or time.time())),
    }
    atomic_write_json(run_dir / RESULT, result)
    return result
