"""Wall time, steps per second and particle count of each FT4 preset on this machine.

    python benchmarks/ft4_presets.py [--presets tiny quick paper] [--paper-seconds 300]

Each preset runs the quickstart experiment at the centre of its parameter space on one core.
The paper preset takes hours; it is run for --paper-seconds only and its throughput (steps per
second over the part that ran) extrapolated to the whole run, which the output says.
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

from calib.config.experiment import load_experiment
from calib.material.particles import spheres_per_body
from calib.rigs.ft4.rig import RIG
from calib.rigs.ft4.spec import plan_from_spec
from calib.runs.liggghts import SCREEN, build_id, find_liggghts
from calib.runs.workspace import Workspace
from calib.study.trial import first_spec

REPO = Path(__file__).resolve().parents[1]
LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms")
THERMO = re.compile(r"^\s*(\d+)\s+(\d+)\s+\S+\s+\S+", re.MULTILINE)


def steps_done(run_dir: Path) -> tuple[int, float]:
    text = (run_dir / SCREEN).read_text(errors="replace")
    loops = LOOP.findall(text)
    steps = sum(int(n) for _, n, _ in loops)
    sphere_steps = sum(int(n) * int(a) for _, n, a in loops)
    last = THERMO.findall(text)
    if last:
        total = int(last[-1][0])
        if total > steps:  # a run cut short inside its last `run` command
            atoms = int(last[-1][1])
            sphere_steps += (total - steps) * atoms
            steps = total
    return steps, sphere_steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", nargs="+", default=["tiny", "quick", "paper"])
    ap.add_argument("--paper-seconds", type=float, default=300.0)
    ap.add_argument("--experiment", default=str(REPO / "experiments" / "quickstart"))
    args = ap.parse_args()
    exp = load_experiment(args.experiment)
    binary = find_liggghts()
    print(
        f"experiment {exp.name} ({exp.material_model}, "
        f"{exp.measurements[0].settings.particle_shape}), one core per run"
    )
    print(
        f"{'preset':<7} {'particles':>9} {'spheres':>8} {'dt (s)':>8} {'steps':>9} {'wall (s)':>9} "
        f"{'steps/s':>8} {'sphere-steps/s':>15}  note"
    )
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace(Path(tmp))
        for preset in args.presets:
            spec = first_spec(exp, exp.values_at(), build=build_id(binary), preset=preset)
            plan = plan_from_spec(spec)
            run_dir = ws.prepare(spec)
            limit = args.paper_seconds if preset == "paper" else None
            t0 = time.monotonic()
            result = RIG.execute(run_dir, spec, binary, timeout_s=limit)
            wall = time.monotonic() - t0
            steps, sphere_steps = steps_done(run_dir)
            per_body = spheres_per_body(plan.settings.particle_shape)
            particles = result.get("particles", plan.n_particles)
            note = result["status"]
            if result["status"] != "ok":
                note = result["reason"]
            if limit is not None and result["status"] != "ok":
                total = plan.traverse_steps + steps  # fill and settle done or nearly: a lower bound
                note = (
                    f"cut after {limit:g} s; the whole run needs about {total:,} steps: "
                    f"~{total / (steps / wall) / 3600:.1f} h at this rate"
                )
            print(
                f"{preset:<7} {particles:>9} {particles * per_body:>8} "
                f"{plan.timestep['timestep_s']:>8.2g} "
                f"{steps:>9} {wall:>9.1f} {steps / wall:>8.0f} {sphere_steps / wall:>15.3g}  {note}"
            )


if __name__ == "__main__":
    main()
