"""Kill a tiny study at random moments, resume it each time, and count what went wrong.

    python benchmarks/faults.py [--kills 9] [--seed 1] [--jobs 2] [--keep DIR]

The study is ``calib run plackett-burman`` on the quickstart (tiny preset, 11 distinct runs), run
as a user runs it: a ``calib`` process.  Each round starts it (resuming whatever is there), waits a
random time (long enough that some runs finish between kills, so the study progresses), sends calib
alone a signal (SIGINT, SIGTERM and SIGKILL in equal shares, shuffled: LIGGGHTS runs in its own
session, so only calib's own handling can take it down), and waits for calib to exit.  Then:

* orphans: LIGGGHTS (or its Open MPI ``orted``) processes still alive in the workspace 5 s after
  calib exited;
* runs twice: a run directory with two live LIGGGHTS at once (polled every 0.1 s), or a finished
  result that changed after it was written;
* results lost: a finished result that disappeared or stopped parsing.

After the last kill, one uninterrupted resume finishes the study; it must end with a result for
every run of the design.  Goal: every kill survived, 0 orphans, 0 runs twice, 0 results lost.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import pandas as pd

from calib.runs.liggghts import running_in
from calib.runs.workspace import read_result

REPO = Path(__file__).resolve().parents[1]
QUICKSTART = REPO / "experiments" / "quickstart"
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


def finished(ws: Path) -> dict[str, bytes]:
    return {p.parent.name: p.read_bytes() for p in ws.glob("runs/*/result.json")}


def double_writers(ws: Path) -> list[Path]:
    dirs = Counter(cwd for _, cwd in running_in(ws, "liggghts"))
    return [d for d, n in dirs.items() if n > 1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=9)
    ap.add_argument("--seed", type=int, default=1, help="seed of the kill times and signals")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--min-wait", type=float, default=3.0, help="shortest wait before a kill (s)")
    ap.add_argument("--max-wait", type=float, default=40.0, help="longest wait before a kill (s)")
    ap.add_argument(
        "--keep", type=Path, help="keep the workspace here (default: a temporary directory)"
    )
    args = ap.parse_args()
    rng = random.Random(args.seed)
    signals = (list(SIGNALS) * (args.kills // len(SIGNALS) + 1))[: args.kills]
    rng.shuffle(signals)
    root = args.keep or Path(tempfile.mkdtemp(prefix="calib-faults-"))
    if root.exists() and args.keep:
        shutil.rmtree(root)
    root.mkdir(parents=True, exist_ok=True)
    ws = root / "ws"
    argv = [
        sys.executable,
        "-m",
        "calib.cli",
        "run",
        "plackett-burman",
        str(QUICKSTART),
        "--workspace",
        str(ws),
        "--jobs",
        str(args.jobs),
        "--no-progress",
    ]
    rows, orphans, twice, lost, reaped = [], 0, 0, 0, 0
    start = time.monotonic()
    for k in range(1, args.kills + 1):
        before = finished(ws)
        wait = rng.uniform(args.min_wait, args.max_wait)
        sig = signals[k - 1]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        t0 = time.monotonic()
        while time.monotonic() - t0 < wait and proc.poll() is None:
            twice += len(double_writers(ws))
            time.sleep(0.1)
        running = len(running_in(ws, "liggghts"))
        exited_before = proc.poll() is not None
        if not exited_before:
            os.kill(proc.pid, sig)
        out, _ = proc.communicate(timeout=120)
        time.sleep(5.0)
        alive = running_in(ws)
        orphans += len(alive)
        for pid, _ in alive:  # leave nothing behind for the next round's count
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        after = finished(ws)
        gone = [r for r in before if r not in after or read_result(ws / "runs" / r) is None]
        changed = [r for r in before if r in after and after[r] != before[r]]
        lost += len(gone)
        twice += len(changed)
        reaped += out.count("killed a LIGGGHTS")
        rows.append(
            {
                "kill": k,
                "signal": "none (study ended)" if exited_before else signal.Signals(sig).name,
                "after_s": round(wait, 1),
                "liggghts_running": running,
                "calib_exit": proc.returncode,
                "results": len(after),
                "orphans": len(alive),
                "lost": len(gone),
                "changed": len(changed),
            }
        )
        print(
            f"kill {k}: {rows[-1]['signal']} after {wait:.1f} s with {running} LIGGGHTS running; "
            f"calib exit {proc.returncode}; {len(after)} results; orphans {len(alive)}, "
            f"lost {len(gone)}, changed {len(changed)}",
            flush=True,
        )
    before = finished(ws)
    final = subprocess.run(argv, capture_output=True, text=True)
    after = finished(ws)
    lost += len([r for r in before if r not in after])
    twice += len([r for r in before if r in after and after[r] != before[r]])
    reaped += (final.stdout + final.stderr).count("killed a LIGGGHTS")  # the notice goes to stderr
    design = pd.read_csv(ws / "design.csv")
    complete = all(read_result(ws / "runs" / rid) is not None for rid in design["run_id"].unique())
    delivered = [r for r in rows if not r["signal"].startswith("none")]
    survived = len(delivered) if complete else 0
    shares = Counter(r["signal"] for r in delivered)
    print()
    print(pd.DataFrame(rows).to_string(index=False))
    print()
    print(
        f"faults benchmark: {args.kills} kills (seed {args.seed}), "
        f"{design['run_id'].nunique()} distinct runs, "
        f"{args.jobs} jobs, {time.monotonic() - start:.0f} s in all"
    )
    print(
        f"kills survived   {survived} of {len(delivered)} delivered ("
        + ", ".join(f"{n} {name}" for name, n in sorted(shares.items()))
        + f"; the final resume completed the study: {complete}, exit {final.returncode})"
    )
    print(f"orphans found    {orphans}")
    print(f"runs run twice   {twice}")
    print(f"results lost     {lost}")
    print(f"stale LIGGGHTS reaped by calib before reusing a directory: {reaped}")
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    ok = complete and survived == len(delivered) and orphans == 0 and twice == 0 and lost == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
