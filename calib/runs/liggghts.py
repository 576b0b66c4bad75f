"""The LIGGGHTS binary on this machine: where it is, how to launch it, why a run died.

The binary comes from ``--liggghts PATH``, else ``$CALIB_LIGGGHTS``, else ``liggghts`` on PATH.
A run is one process (or ``mpirun -np N``) in its run directory, argv only, stdout and stderr to
files there.  LIGGGHTS loses its buffered output when it aborts on an error, so the process runs
under ``stdbuf -o0 -e0`` (coreutils) where available: the ``ERROR ...`` line reaches the screen
file, and this module hands it back as the reason.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import CalibError

INSTALL_HINT = "install it with: sudo apt-get install -y --no-install-recommends liggghts"
SCREEN = "liggghts.out"
STDERR = "liggghts.err"
LOG = "log.liggghts"


def find_liggghts(explicit: str | os.PathLike | None = None) -> str:
    """Absolute path of the LIGGGHTS binary, or a CalibError saying how to get one."""
    for source, candidate in (("--liggghts", explicit), ("CALIB_LIGGGHTS", os.environ.get("CALIB_LIGGGHTS"))):
        if candidate:
            found = shutil.which(str(candidate))
            if found is None:
                raise CalibError(f"{source} points to {candidate}, which is not an executable; {INSTALL_HINT}")
            return os.path.abspath(found)
    found = shutil.which("liggghts")
    if found is None:
        raise CalibError(f"LIGGGHTS not found (no --liggghts, no CALIB_LIGGGHTS, no liggghts on PATH); {INSTALL_HINT}")
    return found


class Cancelled(Exception):
    """The run was stopped because the study was interrupted; it has no result."""


@dataclass(frozen=True)
class Outcome:
    returncode: int | None
    wall_time_s: float
    timed_out: bool
    error: str | None  # the first ERROR line, or another one-line reason

    @property
    def ok(self) -> bool:
        return self.returncode == 0 and not self.timed_out and self.error is None


def command(binary: str, deck: str, mpi: int = 1, mpirun: str | None = None) -> list[str]:
    """argv of one run; ``mpirun`` (else ``$CALIB_MPIRUN``, else ``mpirun``) may carry arguments."""
    argv = [binary, "-in", deck, "-log", LOG]
    if mpi > 1:
        launcher = shlex.split(mpirun or os.environ.get("CALIB_MPIRUN", "mpirun"))
        flag = "-n" if os.path.basename(launcher[0]) == "srun" else "-np"
        extra = ["--oversubscribe"] if _is_openmpi(launcher[0]) else []
        argv = [*launcher, *extra, flag, str(mpi), *argv]
    stdbuf = shutil.which("stdbuf")
    if stdbuf:
        argv = [stdbuf, "-o0", "-e0", *argv]
    return argv


def _is_openmpi(mpirun: str) -> bool:
    path = shutil.which(mpirun)
    return bool(path) and "openmpi" in os.path.realpath(path).lower()


_ERROR = re.compile(r"^(ERROR.*|.*Lost atoms.*|.*MPI_ABORT.*)$", re.MULTILINE)


def extract_error(run_dir: Path) -> str | None:
    """The first ERROR line of the screen file, stderr or log (in that order)."""
    for name in (SCREEN, STDERR, LOG):
        path = Path(run_dir) / name
        if path.is_file():
            text = path.read_text(errors="replace")
            m = _ERROR.search(text)
            if m:
                return m.group(1).strip()
    return None


def run(binary: str, run_dir: Path, deck: str = "in.liggghts", *, timeout_s: float | None = None,
        mpi: int = 1, mpirun: str | None = None, cancel: threading.Event | None = None) -> Outcome:
    """Run LIGGGHTS in ``run_dir``; never raises for a failed simulation.

    ``cancel`` (set by another thread, e.g. on Ctrl-C) kills the process and raises
    :class:`Cancelled`, so an interrupted run leaves no result behind.
    """
    run_dir = Path(run_dir)
    argv = command(binary, deck, mpi, mpirun)
    start = time.monotonic()
    env = dict(os.environ)
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    with open(run_dir / SCREEN, "wb") as out, open(run_dir / STDERR, "wb") as err:
        try:
            proc = subprocess.Popen(argv, cwd=run_dir, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                    start_new_session=True, env=env)
        except OSError as exc:
            raise CalibError(f"cannot start LIGGGHTS ({argv[0]}): {exc.strerror}; {INSTALL_HINT}") from None
        timed_out = False
        deadline = None if timeout_s is None else start + timeout_s
        try:
            while True:
                try:
                    proc.wait(timeout=0.2)
                    break
                except subprocess.TimeoutExpired:
                    if cancel is not None and cancel.is_set():
                        _kill(proc)
                        raise Cancelled(str(run_dir)) from None
                    if deadline is not None and time.monotonic() > deadline:
                        timed_out = True
                        _kill(proc)
                        break
        except BaseException:
            _kill(proc)  # Ctrl-C: take the simulation down with us
            raise
    wall = time.monotonic() - start
    error = extract_error(run_dir)
    if timed_out:
        error = f"timed out after {timeout_s:g} s" + (f" ({error})" if error else "")
    elif proc.returncode != 0 and error is None:
        error = f"LIGGGHTS exited with code {proc.returncode} and printed no ERROR line"
    return Outcome(proc.returncode, wall, timed_out, error)


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=5)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
