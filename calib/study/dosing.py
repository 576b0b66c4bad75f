"""``calib dosing run``: a powder in the dosing wheel (hopper, wheel with dose units, vibrating
floor), one run per insertion seed, through the runner like every other run."""

from __future__ import annotations

from pathlib import Path

from ..errors import CalibError
from ..material.particles import MAX_SEED, check_seed
from ..material.properties import Material
from ..rigs import get_rig
from ..runner.backends.local import Backend
from ..runner.batch import run_specs
from ..runs.liggghts import build_id
from ..runs.workspace import Workspace
from .calibrated import MaterialSource

DOSING = "dosing_wheel"


def run_dosing(
    source: MaterialSource | Material,
    *,
    preset: str,
    workspace: Path,
    binary: str,
    speed_rpm: float | None = None,
    time_s: float | None = None,
    timeout_s: float | None = None,
    seed: int | None = None,
    replicates: int = 1,
    force: bool = False,
    backend: Backend | None = None,
    progress: bool = False,
) -> list[tuple[Path, dict]]:
    """Run the dosing wheel in ``workspace`` (or reuse its finished results): one run per insertion
    seed ``seed``, ``seed + 1``, ... (``replicates`` of them, differing only in the seed).

    ``speed_rpm`` and ``time_s`` of None take the preset's values (tiny: 60 rpm for 1 s); the first
    insertion seed is ``seed``, else the source's.  The runs go through the runner on ``backend``
    (default: local processes): resumed, locked, shown with progress, on Dask when asked.  With
    ``force`` a finished result is archived and the run made again.
    """
    if isinstance(source, Material):
        source = MaterialSource(source)
    if isinstance(replicates, bool) or not isinstance(replicates, int) or replicates < 1:
        raise CalibError(f"must be a positive integer, got {replicates!r}", field="--replicates")
    first = source.seed if seed is None else check_seed(seed, "--seed")
    if first + replicates - 1 > MAX_SEED:
        raise CalibError(
            f"the last insertion seed, {first + replicates - 1}, is above {MAX_SEED}",
            field="--replicates",
        )
    rig = get_rig(DOSING)
    settings = rig.settings(preset, speed_rpm=speed_rpm, time_s=time_s)
    build = build_id(binary)
    specs = [
        rig.spec(
            settings,
            source.material,
            preset=preset,
            seed=first + k,
            numerics=source.numerics,
            build=build,
        )
        for k in range(replicates)
    ]
    with Workspace(workspace) as ws:
        if force:
            for spec in specs:
                ws.archive_result(ws.prepare(spec))
        report = run_specs(
            ws,
            specs,
            binary=binary,
            backend=backend,
            timeout_s=timeout_s,
            progress=progress,
            label="dosing",
        )
    return list(zip(report.run_dirs, report.results, strict=True))
