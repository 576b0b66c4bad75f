"""The LIGGGHTS binary on this machine: where it is, how to launch it, why a run died.

The binary comes from ``--liggghts PATH``, else ``$CALIB_LIGGGHTS``, else ``liggghts`` on PATH.
A run is one process (or ``mpirun -np N``) in its run directory, argv only, stdout and stderr to
files there.  LIGGGHTS loses its buffered output when it aborts on an error, so the process runs
under ``stdbuf -o0 -e0`` (coreutils) where available: the ``ERROR ...`` line reaches the screen
file, and this module hands it back as the reason.

No LIGGGHTS outlives calib.  Each process runs in its own process group and, on Linux, with a
parent-death signal (``PR_SET_PDEATHSIG`` = SIGKILL, kept across ``exec``): when the thread that
launched it dies, however (``kill -9`` of calib included), the kernel kills it.  Each run
directory also records its running process (``liggghts.pid``: pid, process group, host, boot,
start time); before a directory is used again, ``reap_stale`` kills a recorded process that
is still alive (an ``mpirun`` rank the signal did not reach, a platform without it) and says so.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import functools
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import CalibError, SetupError

INSTALL_HINT = "install it with: sudo apt-get install -y --no-install-recommends liggghts"
SCREEN = "liggghts.out"
STDERR = "liggghts.err"
LOG = "log.liggghts"
PIDFILE = "liggghts.pid"
PR_SET_PDEATHSIG = 1


def find_liggghts(explicit: str | os.PathLike | None = None) -> str:
    """Absolute path of the LIGGGHTS binary, or a CalibError saying how to get one."""
    for source, candidate in (
        ("--liggghts", explicit),
        ("CALIB_LIGGGHTS", os.environ.get("CALIB_LIGGGHTS")),
    ):
        if candidate:
            found = shutil.which(str(candidate))
            if found is None:
                raise CalibError(
                    f"{source} points to {candidate}, which is not an executable; {INSTALL_HINT}"
                )
            return os.path.abspath(found)
    found = shutil.which("liggghts")
    if found is None:
        raise CalibError(
            "LIGGGHTS not found (no --liggghts, no CALIB_LIGGGHTS, "
            f"no liggghts on PATH); {INSTALL_HINT}"
        )
    return found


@functools.lru_cache(maxsize=8)
def _build_id(path: str, mtime_ns: int, size: int) -> str:
    try:
        # "-log none" and a scratch directory: asking for the version must not write a log.liggghts
        with tempfile.TemporaryDirectory() as scratch:
            proc = None
            try:
                with launching():  # a Ctrl-C in the fork must not be lost (see there)
                    proc = subprocess.Popen(
                        [path, "-log", "none", "-h"],
                        stdin=subprocess.PIPE,
                        stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE,
                        cwd=scratch,
                        preexec_fn=_die_with_parent(),
                    )
                out = proc.communicate(b"", timeout=60)[0]
            finally:
                if proc is not None and proc.poll() is None:
                    proc.kill()
                    proc.wait()
    except (OSError, subprocess.SubprocessError):
        out = b""
    for line in out.decode(errors="replace").splitlines():
        if line.startswith("LIGGGHTS (Version"):
            return line.strip()
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return f"unversioned binary sha256:{h.hexdigest()[:16]}"


def build_id(binary: str | os.PathLike) -> str:
    """The LIGGGHTS build a run is made with: its version line (``liggghts -h``), else a digest of
    the binary.  Part of every run's identity; cached per binary file."""
    path = os.path.realpath(shutil.which(str(binary)) or str(binary))
    st = os.stat(path)
    return _build_id(path, st.st_mtime_ns, st.st_size)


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


#: the slowest a deck may run, in sphere-steps per second, for the stall limit (this machine does
#: about 2.2e6 on one core; 20 times slower still counts as progress)
SLOWEST_SPHERE_STEPS_PER_S = 1.0e5
STALL_MIN_S = 120.0
STALL_CHECK_S = 5.0


def stall_limit(silent_steps: int, spheres: int) -> float:
    """Seconds without any file of the run directory changing after which a run counts as hung: the
    time its longest silent stretch (``silent_steps`` between two outputs) takes at the slowest
    speed a deck runs at, and at least two minutes.  LIGGGHTS 3.8.0's EEPA model can loop for ever
    inside one step; this ends such a run long before its time-out."""
    return max(STALL_MIN_S, silent_steps * spheres / SLOWEST_SPHERE_STEPS_PER_S)


def _last_change(run_dir: Path) -> float:
    """The latest modification time (s since the epoch) of the files in ``run_dir``."""
    latest = 0.0
    with os.scandir(run_dir) as entries:
        for entry in entries:
            if entry.is_file(follow_symlinks=False):
                latest = max(latest, entry.stat(follow_symlinks=False).st_mtime)
    return latest


def run(
    binary: str,
    run_dir: Path,
    deck: str = "in.liggghts",
    *,
    timeout_s: float | None = None,
    mpi: int = 1,
    mpirun: str | None = None,
    cancel: threading.Event | None = None,
    stall_s: float | None = None,
) -> Outcome:
    """Run LIGGGHTS in ``run_dir``; never raises for a failed simulation.

    ``cancel`` (set by another thread, e.g. on Ctrl-C) kills the process and raises
    ``Cancelled``, so an interrupted run leaves no result behind.  With ``stall_s``, a run
    during which no file of ``run_dir`` changed for that long is killed as hung (see
    ``stall_limit``).
    """
    run_dir = Path(run_dir)
    if shutil.which(binary) is None:  # a path: an executable file; a name: one on PATH
        raise LaunchError(
            f"cannot start LIGGGHTS ({binary}): not an executable file; {INSTALL_HINT}"
        )
    argv = command(binary, deck, mpi, mpirun)
    start = time.monotonic()
    env = dict(os.environ)
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    if cancel is not None and cancel.is_set():
        raise Cancelled(str(run_dir))
    notice = reap_stale(run_dir)
    if notice:
        print(f"calib: {notice}", file=sys.stderr)
    timed_out = stalled = False
    deadline = None if timeout_s is None else start + timeout_s
    next_check, changed = start + STALL_CHECK_S, time.time()
    with open(run_dir / SCREEN, "wb") as out, open(run_dir / STDERR, "wb") as err:
        proc = None
        try:
            with launching():  # a stop signal meanwhile is raised at its end, with proc known
                try:
                    proc = subprocess.Popen(
                        argv,
                        cwd=run_dir,
                        stdout=out,
                        stderr=err,
                        stdin=subprocess.DEVNULL,
                        start_new_session=True,
                        env=env,
                        preexec_fn=_die_with_parent(),
                    )
                except OSError as exc:
                    if exc.errno in (errno.ENOENT, errno.EACCES, errno.ENOEXEC):
                        raise LaunchError(
                            f"cannot start LIGGGHTS ({argv[0]}): {exc.strerror}; {INSTALL_HINT}"
                        ) from None
                    # a failure of this launch (no memory, too many files): the run's failure, not
                    # the machine's
                    raise
                _record(run_dir, proc.pid)
            while True:
                try:
                    proc.wait(timeout=0.2)
                    break
                except subprocess.TimeoutExpired:
                    if cancel is not None and cancel.is_set():
                        _kill(proc)
                        raise Cancelled(str(run_dir)) from None
                    now = time.monotonic()
                    if deadline is not None and now > deadline:
                        timed_out = True
                        _kill(proc)
                        break
                    if stall_s is not None and now > next_check:
                        next_check = now + STALL_CHECK_S
                        changed = max(changed, _last_change(run_dir))
                        if time.time() - changed > stall_s:
                            stalled = True
                            _kill(proc)
                            break
        except BaseException:
            if proc is not None:
                _kill(proc)  # Ctrl-C: take the simulation down with us
            raise
        finally:
            if proc is not None and proc.poll() is not None:
                (run_dir / PIDFILE).unlink(missing_ok=True)
    wall = time.monotonic() - start
    error = extract_error(run_dir)
    if timed_out:
        error = f"timed out after {timeout_s:g} s" + (f" ({error})" if error else "")
    elif stalled:
        error = (
            f"LIGGGHTS hung: no output for {stall_s:.0f} s (no file of the run directory changed), "
            "so it was stopped; LIGGGHTS 3.8.0's EEPA model can loop for ever inside one step"
        )
    elif proc.returncode != 0 and error is None:
        error = f"LIGGGHTS exited with code {proc.returncode} and printed no ERROR line"
    return Outcome(proc.returncode, wall, timed_out, error)


class LaunchError(SetupError):
    """LIGGGHTS could not be started at all: the machine's set-up, the same for every run."""


_LIBC = None
if sys.platform.startswith("linux"):
    try:
        _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        _PRCTL = _LIBC.prctl
    except (OSError, AttributeError):  # pragma: no cover - no usable libc
        _LIBC = None


class _Launching:
    """How deep the main thread is in ``launching`` sections, and the exception a stop signal's
    handler deferred meanwhile."""

    depth = 0
    deferred: BaseException | None = None


@contextlib.contextmanager
def launching():
    """A section of the main thread in which a stop signal's exception must wait: the fork of a
    child.

    CPython runs a signal's Python handler in the main thread at its next bytecode, whichever
    thread the kernel gave the signal to (blocking it in this thread does not help: numpy's BLAS
    threads, a Dask client's loop take it).  Inside a fork that bytecode can be in an at-fork hook
    (logging's ``_releaseLock``), where the handler's exception is swallowed, or in ``Popen`` after
    the fork, where it leaves the child running with no handle to kill it by.  calib's handler
    (cli._on_signal) asks ``defer`` first; a deferred exception is raised when the outermost
    section ends, once the caller knows its child and can stop it."""
    if threading.current_thread() is not threading.main_thread():
        yield  # a handler never runs in another thread
        return
    _Launching.depth += 1
    exc = None
    try:
        yield
    finally:
        _Launching.depth -= 1
        if (
            _Launching.depth == 0
        ):  # (when the section raised, its own exception goes on: the signal is on record)
            exc, _Launching.deferred = _Launching.deferred, None
    if exc is not None:
        raise exc


def defer(exc: BaseException) -> bool:
    """For a signal handler: keep ``exc`` for the end of the ``launching`` section the main
    thread is in (True), or say that it is in none (False: raise it now)."""
    if _Launching.depth == 0:
        return False
    if _Launching.deferred is None:
        _Launching.deferred = exc
    return True


def _die_with_parent():
    """``preexec_fn`` for Popen: the child gets SIGKILL when the launching thread dies (Linux).

    The function only calls the already-resolved ``prctl`` and ``getppid`` (no imports, no locks,
    safe between fork and exec); if the parent died before the signal was armed, it exits."""
    if _LIBC is None:
        return None
    parent = os.getpid()

    def arm() -> None:
        _PRCTL(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent:
            os._exit(137)

    return arm


def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def _stat_fields(pid: int | str) -> list[str] | None:
    """/proc/PID/stat from field 3 (state) on: [state, ppid, pgrp, ...]; None if gone or a zombie
    (a zombie has finished)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()
    return None if fields[0] == "Z" else fields


def _start_ticks(pid: int) -> int | None:
    """The process's start time in clock ticks since boot (/proc/PID/stat field 22), None if
    gone."""
    fields = _stat_fields(pid)
    return None if fields is None else int(fields[19])


def _record(run_dir: Path, pid: int) -> None:
    record = {
        "pid": pid,
        "pgid": pid,
        "host": socket.gethostname(),
        "boot_id": _boot_id(),
        "start_ticks": _start_ticks(pid),
        "calib_pid": os.getpid(),
        "calib_start_ticks": _start_ticks(os.getpid()),
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    tmp = run_dir / f".{PIDFILE}.tmp"
    tmp.write_text(json.dumps(record) + "\n")
    os.replace(tmp, run_dir / PIDFILE)


class RunDirBusy(SetupError):
    """A run directory is in use by a LIGGGHTS this calib must not kill (another live calib's, or
    one on another host): running it again would put two writers in one directory."""


def _alive(pid: int) -> bool:
    if Path("/proc").is_dir():
        return _start_ticks(pid) is not None
    try:  # pragma: no cover - no /proc: liveness only, no start time to tell a reused pid
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _group_alive(pgid: int) -> bool:
    """A live (not zombie) process is in the process group ``pgid``."""
    proc = Path("/proc")
    if not proc.is_dir():  # pragma: no cover - no /proc: a zombie member counts as alive
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    for entry in proc.iterdir():
        fields = _stat_fields(entry.name) if entry.name.isdigit() else None
        if fields is not None and int(fields[2]) == pgid:
            return True
    return False


def _same_process(pid: int, ticks: int | None) -> bool:
    """The process ``pid`` is alive and is the one recorded: the same start time (without /proc
    there is none to compare, and liveness is all that can be told)."""
    if not Path("/proc").is_dir():
        return _alive(pid)
    now = _start_ticks(pid)
    return now is not None and now == ticks


def reap_stale(run_dir: Path) -> str | None:
    """Kill what an earlier, dead calib left running in ``run_dir`` (the whole process group: an
    ``mpirun`` and its ranks, a LIGGGHTS and its ``orted``); say what was done.

    Returns None when the directory holds no live process of an earlier launch.  Raises
    ``RunDirBusy`` when the recorded run belongs to a calib that is still alive, or to another
    host (it cannot be checked from here): it must not be killed, nor run a second time beside
    it."""
    path = Path(run_dir) / PIDFILE
    try:
        rec = json.loads(path.read_text())
        pid, pgid = int(rec["pid"]), int(rec["pgid"])
    except (OSError, ValueError, KeyError, TypeError):
        path.unlink(missing_ok=True)
        return None
    if rec.get("host") != socket.gethostname():
        raise RunDirBusy(
            f"a run may still be going on host {rec.get('host')} (pid {pid}, started "
            f"{rec.get('started_at')}); wait for it, or delete {PIDFILE} there if it is gone",
            path=run_dir,
        )
    if rec.get("boot_id", "") != _boot_id():
        path.unlink(missing_ok=True)  # the machine rebooted since: nothing of it is alive
        return None
    leader_alive = _alive(pid)
    if leader_alive and not _same_process(pid, rec.get("start_ticks")):
        path.unlink(missing_ok=True)  # the pid now names another process: not ours to kill
        return None
    if not leader_alive and not _group_alive(pgid):
        path.unlink(missing_ok=True)  # finished, nothing of it left
        return None
    owner = rec.get("calib_pid")
    if owner is not None and (
        int(owner) == os.getpid() or _same_process(int(owner), rec.get("calib_start_ticks"))
    ):
        raise RunDirBusy(
            f"LIGGGHTS (pid {pid}) of a calib that is still running (pid {owner}) is using "
            "this run directory",
            path=run_dir,
        )
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            break
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and _group_alive(pgid):
            time.sleep(0.05)
        if not _group_alive(pgid):
            break
    path.unlink(missing_ok=True)
    return (
        f"{run_dir}: killed a LIGGGHTS (pid {pid}) that an earlier calib (pid {owner}) left "
        "running there, before using the directory again"
    )


def running_in(root: Path, name: str | None = None) -> list[tuple[int, Path]]:
    """Live processes (pid, working directory) whose working directory is ``root`` or below it
    (Linux /proc): the LIGGGHTS runs of a workspace and their helpers (a singleton LIGGGHTS starts
    an Open MPI ``orted``), whoever started them; ``name`` keeps only that command name."""
    root = Path(root).resolve()
    found = []
    for entry in Path("/proc").iterdir() if Path("/proc").is_dir() else ():
        if not entry.name.isdigit():
            continue
        try:
            cwd = Path(os.readlink(entry / "cwd"))
        except OSError:
            continue
        if not (cwd == root or root in cwd.parents) or _start_ticks(int(entry.name)) is None:
            continue
        if name is not None:
            try:
                if (entry / "comm").read_text().strip() != name:
                    continue
            except OSError:
                continue
        found.append((int(entry.name), cwd))
    return found


def _kill(proc: subprocess.Popen) -> None:
    """Stop the run's whole process group (its leader may be gone while ranks or helpers live
    on)."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        pass
    deadline = time.monotonic() + 5
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    if _group_alive(proc.pid):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait()
