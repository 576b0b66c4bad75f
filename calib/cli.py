"""The ``calib`` command line: parses arguments and calls the library, nothing else.

Every user mistake is a :class:`~calib.errors.CalibError`: one line on stderr, exit code 2, no
traceback.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Literal

import typer

from .cliopts import (
    BackendOpt,
    ClusterConfigOpt,
    ClusterOpt,
    JobsOpt,
    LiggghtsOpt,
    RetryOpt,
    SchedulerOpt,
    TimeoutOpt,
    WorkspaceOpt,
    _backend,
    _echo,
    _workspace,
)
from .contact.cli import contact_command
from .errors import CalibError
from .runs.liggghts import defer  # at import: the signal handler must not import

# plain help (no rich markup: it would eat "[cluster.slurm]" and other bracketed words in help texts)
app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="Calibrate LIGGGHTS powder models against the FT4 rheometer, and run them.")
run_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Designed studies (many runs).")
app.add_typer(run_app, name="run")

@app.command()
def simulate(
    experiment_dir: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)")],
    set_: Annotated[list[str] | None, typer.Option("--set", metavar="NAME=VALUE", help="NAME=VALUE, in the unit the experiment uses for NAME; repeatable")] = None,
    preset: Annotated[Literal["tiny", "quick", "paper"] | None, typer.Option(help="particle size and bed of the deck (default: the experiment's)")] = None,
    workspace: WorkspaceOpt = None,
    liggghts: LiggghtsOpt = None,
    timeout: Annotated[float | None, typer.Option(metavar="SECONDS", help="time-out of the run (s)")] = None,
    mpi: Annotated[int, typer.Option(metavar="N", help="MPI ranks for the run")] = 1,
    templates: Annotated[Path | None, typer.Option(metavar="DIR", help="user template directory overriding the packaged templates")] = None,
    force: Annotated[bool, typer.Option(help="re-run even when a finished result exists")] = False,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress display")] = False,
) -> None:
    """Render, run and parse one simulation of the experiment's rig (FT4: BFE and bulk density)."""
    from .experiment import load_experiment
    from .runs.liggghts import find_liggghts
    from .simulate import simulate as run_one

    exp = load_experiment(experiment_dir)
    overrides = exp.parse_set(set_ or [])
    values = exp.values_at(overrides)
    binary = find_liggghts(liggghts)
    ws = _workspace(workspace, exp.name)
    _echo(f"calib simulate: {exp.name}, preset {preset or exp.preset}, workspace {ws}")
    run_dir, result = run_one(exp, values, ws, binary, preset=preset, timeout_s=timeout, mpi=mpi,
                              template_dir=templates, force=force, progress=not no_progress)
    _print_result(run_dir, result, exp)
    if result.get("status") != "ok":
        raise typer.Exit(1)


def _print_result(run_dir: Path, r: dict, experiment) -> None:
    _echo(f"run directory   {run_dir}")
    for line in experiment.rig.describe(r):
        _echo(line)
    if r.get("status") == "ok":
        _echo(f"wall time       {r.get('wall_time_s', float('nan')):.1f} s")
    else:
        _echo(f"FAILED          {r.get('reason')}")


@run_app.command("plackett-burman")
def plackett_burman(
    experiment_dir: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)")],
    workspace: WorkspaceOpt = None,
    jobs: Annotated[int | None, typer.Option(metavar="N", help="LIGGGHTS processes at once (default: the number of cores)")] = None,
    mpi: Annotated[int, typer.Option(metavar="N", help="MPI ranks per run (through mpirun)")] = 1,
    timeout: Annotated[float | None, typer.Option(metavar="SECONDS", help="time-out per run (s; default: the experiment's timeout_s)")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="write the design and the rendered decks only")] = False,
    preset: Annotated[Literal["tiny", "quick", "paper"] | None, typer.Option(help="particle size and bed of the deck (default: the experiment's)")] = None,
    liggghts: LiggghtsOpt = None,
    templates: Annotated[Path | None, typer.Option(metavar="DIR", help="user template directory")] = None,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress display")] = False,
    retry_failed: RetryOpt = False,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """The 12-run Plackett-Burman screening study, its linear response model and first estimates."""
    from .experiment import load_experiment
    from .runs.liggghts import find_liggghts
    from .study import run_plackett_burman

    exp = load_experiment(experiment_dir)
    if jobs is not None and jobs < 1:
        raise CalibError("must be at least 1", field="--jobs")
    if mpi < 1:
        raise CalibError("must be at least 1", field="--mpi")
    binary = None if dry_run else find_liggghts(liggghts)
    ws = _workspace(workspace, exp.name)
    backend = None if dry_run else _backend(backend_kind, jobs, scheduler, cluster, cluster_config, ws)
    _echo(f"calib run plackett-burman: {exp.name}, {len(exp.space)} parameters, preset {preset or exp.preset}, "
          f"workspace {ws}" + ("" if dry_run else f", {backend.jobs} job(s) at once"))
    try:
        study = run_plackett_burman(exp, ws, binary=binary, backend=backend, timeout_s=timeout, mpi=mpi,
                                    dry_run=dry_run, preset=preset, template_dir=templates,
                                    progress=not no_progress, retry_failed=retry_failed)
    finally:
        if backend is not None:
            backend.close()
    _print_study(study, exp)
    if study.responses is not None and (study.responses["status"] != "ok").any():
        raise typer.Exit(1)


def _print_study(study, exp) -> None:
    root = study.workspace
    _echo(f"design          {root / 'design.csv'} ({len(study.design)} runs)")
    if study.report is not None:
        r = study.report
        _echo(f"runs            {r.executed} run now, {r.reused} reused from earlier, {len(r.failed)} failed")
        if r.failed:
            _echo("failed runs:")
            for run_dir, reason in r.failed:
                _echo(f"  {run_dir.name}  {reason}")
    if study.responses is not None:
        _echo(f"responses       {root / 'responses.csv'}")
    if study.effects is not None:
        _echo(f"effects         {root / 'effects.csv'}, {root / 'effects.png'}, {root / 'main_effects.png'}")
        top = study.effects[study.effects["rank"] == 1]
        for _, row in top.iterrows():
            _echo(f"  {row['response']:<24} most sensitive to {row['parameter']} (effect {row['effect']:+.4g}, R2 {row['r2']:.3f})")
    if study.estimate is not None:
        est = study.estimate
        _echo(f"first estimate  {root / 'estimate.toml'}")
        for name, value in est.values.items():
            par = exp.space[name]
            _echo(f"  {name:<28} {value / par.display_factor:.4g} {par.display_unit or par.unit}")
    for note in study.notes:
        _echo(f"note: {note}")


@app.command("optimise")
def optimise_cmd(
    experiment_dir: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)")],
    workspace: WorkspaceOpt = None,
    jobs: Annotated[int | None, typer.Option(metavar="N", help="runs at once; above 1 the loop proposes several points per iteration")] = None,
    max_runs: Annotated[int | None, typer.Option(metavar="N", help="budget of simulations, screening included (default 24)")] = None,
    timeout: TimeoutOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress display")] = False,
    retry_failed: RetryOpt = False,
    identify: Annotated[int, typer.Option(metavar="N", help="once a run meets every target, N more runs (beyond --max-runs), each where it shrinks the posterior most")] = 0,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """Calibrate: the screening study, then iterations until BFE, bulk density and torque curve match."""
    from . import trials
    from .calibrate import optimise
    from .experiment import load_experiment
    from .runs.liggghts import find_liggghts

    exp = load_experiment(experiment_dir)
    if jobs is not None and jobs < 1:
        raise CalibError("must be at least 1", field="--jobs")
    binary = find_liggghts(liggghts)
    ws = _workspace(workspace, exp.name)
    _echo(f"calib optimise: {exp.name}, {len(exp.space)} parameters, preset {exp.preset}, workspace {ws}")
    backend = _backend(backend_kind, jobs, scheduler, cluster, cluster_config, ws)
    try:
        cal = optimise(exp, ws, binary=binary, jobs=jobs, max_runs=max_runs, timeout_s=timeout, backend=backend,
                       progress=not no_progress, retry_failed=retry_failed, identify=identify)
    finally:
        backend.close()
    h = cal.history
    n = h["run_id"].nunique()
    tol = cal.tolerances
    if cal.best is not None:
        b = cal.best
        verdict = f"converged after {n} runs" if cal.converged else f"not converged: the budget ran out after {n} runs"
        _echo(verdict + f"; best run {b['run']} ({b['run_id']}, {b['source']})")
        # an error without a target (a measurement of the SE alone has no BFE) is not shown
        shown = {col: kl for col, kl in trials.error_tolerances(exp).items() if math.isfinite(float(b[col]))}
        width = max((len(label) for _, label in shown.values()), default=20)
        for col, (key, label) in shown.items():
            v = b[col]
            mark = "ok" if v <= tol[key] else "MISSED"
            _echo(f"  {label:<{width}} error {v * 100:6.2f} %   tolerance {tol[key] * 100:g} %   {mark}")
        _echo(f"calibrated      {cal.workspace / 'calibrated.toml'}")
        for name, (lo, hi) in cal.uncertainty.items():
            p = exp.space[name]
            value = b[p.label]
            _echo(f"  {name:<28} {value:.4g}  95 % band [{lo / p.display_factor:.4g}, {hi / p.display_factor:.4g}] {p.display_unit or p.unit}")
        if cal.poorly_determined:
            _echo("not pinned down by these targets: " + ", ".join(cal.poorly_determined))
    _echo(f"history         {cal.workspace / 'history.csv'}")
    for note in cal.notes:
        _echo(f"note: {note}")
    raise typer.Exit(cal.exit_code)


@app.command("twin")
def twin_cmd(
    experiment_dir: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)")],
    out: Annotated[Path, typer.Option("--out", metavar="DIR", help="the new experiment directory")],
    set_: Annotated[list[str] | None, typer.Option("--set", metavar="NAME=VALUE", help="NAME=VALUE; the others are drawn with --seed")] = None,
    seed: Annotated[int, typer.Option(metavar="N", help="seed of the drawn parameters")] = 0,
    insertion_seed: Annotated[int | None, typer.Option(metavar="N",
        help="particle insertion seed of the twin run (default: the experiment's seed + 1, so the "
             "target is another realisation than the calibration's runs)")] = None,
    workspace: WorkspaceOpt = None,
    liggghts: LiggghtsOpt = None,
) -> None:
    """A twin experiment: one simulation whose outputs become the measured data (truth in truth.toml)."""
    from . import trials
    from .decks.particles import check_seed
    from .experiment import load_experiment
    from .runs.liggghts import find_liggghts
    from .twin import draw_values, make_twin

    exp = load_experiment(experiment_dir)
    if insertion_seed is not None:
        check_seed(insertion_seed, "--insertion-seed")
    if seed < 0:
        raise CalibError(f"must be a non-negative integer, got {seed}", field="--seed")
    values = draw_values(exp, exp.parse_set(set_ or []), seed)
    binary = find_liggghts(liggghts)
    path, result = make_twin(exp, out, values, _workspace(workspace, exp.name), binary,
                             insertion_seed=insertion_seed)
    labels = {n: label for n, (_, label) in trials.relative_tolerances(exp).items()}
    units = trials.observable_units(exp)
    shown = ", ".join(f"{labels.get(n, n)} {result[n]:.4g} {units.get(n, '')}".rstrip()
                      for n in trials.main_responses(exp) if n in result)
    _echo(f"twin experiment {path}: {shown}")
    for p in exp.space:
        _echo(f"  {p.name:<28} {values[p.name] / p.display_factor:.4g} {p.display_unit or p.unit}")


@app.command("evaluate")
def evaluate_cmd(
    experiment_dir: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)")],
    points: Annotated[Path, typer.Argument(metavar="POINTS", help="CSV with one column per parameter (the experiment's units), a row per point")],
    out: Annotated[Path | None, typer.Option("--out", metavar="FILE", help="the table written (default: WORKSPACE/evaluations.csv)")] = None,
    workspace: WorkspaceOpt = None,
    jobs: JobsOpt = None,
    timeout: TimeoutOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress display")] = False,
) -> None:
    """Run one trial per point of a table and write its responses, errors and verdict (for samplers calib does not drive)."""
    from .evaluate import evaluate, read_points
    from .experiment import load_experiment
    from .runs.backends import LocalBackend
    from .runs.liggghts import find_liggghts

    exp = load_experiment(experiment_dir)
    if jobs is not None and jobs < 1:
        raise CalibError("must be at least 1", field="--jobs")
    values = read_points(exp, points)
    ws = _workspace(workspace, exp.name)
    binary = find_liggghts(liggghts)
    _echo(f"calib evaluate: {exp.name}, {len(values)} points from {points}, workspace {ws}")
    backend = LocalBackend(jobs)
    try:
        table = evaluate(exp, ws, values, binary=binary, backend=backend, timeout_s=timeout,
                         progress=not no_progress, out=out)
    finally:
        backend.close()
    failed = table[table["status"] != "ok"]
    _echo(f"points          {len(table) - len(failed)} ok, {len(failed)} failed, "
          f"{int(table['meets_targets'].sum())} meeting every target"
          + "".join(f"\n  {r.run_id}: {r.reason}" for r in failed.itertuples()))
    _echo(f"written         {out or ws / 'evaluations.csv'}")
    if len(failed) == len(table):
        raise typer.Exit(1)


app.command("contact")(contact_command)


@app.command("noise")
def noise_cmd(
    experiment_dir: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)")],
    seeds: Annotated[int, typer.Option(metavar="N", help="replicates: the experiment's seed and the next N-1")] = 8,
    at: Annotated[list[str] | None, typer.Option("--at", metavar="POINT", help="centre (default), truth (truth.toml), best (the workspace's calibrated.toml) or NAME=VALUE (repeatable; the experiment's units)")] = None,
    preset: Annotated[Literal["tiny", "quick", "paper"] | None, typer.Option(help="particle size and bed of the deck (default: the experiment's)")] = None,
    workspace: WorkspaceOpt = None,
    jobs: JobsOpt = None,
    timeout: TimeoutOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress display")] = False,
) -> None:
    """Run-to-run scatter of every observable: replicates at one point, differing only in the insertion seed."""
    from . import trials
    from .calibrate import tolerances_of
    from .experiment import load_experiment
    from .noise import noise_study, point_at
    from .runs.backends import LocalBackend
    from .runs.liggghts import find_liggghts

    exp = load_experiment(experiment_dir)
    if jobs is not None and jobs < 1:
        raise CalibError("must be at least 1", field="--jobs")
    ws = _workspace(workspace, exp.name)
    values, where = point_at(exp, at or [], ws)
    binary = find_liggghts(liggghts)
    _echo(f"calib noise: {exp.name} at {where}, preset {preset or exp.preset}, {seeds} replicates, workspace {ws}")
    backend = LocalBackend(jobs)
    try:
        rep = noise_study(exp, ws, values, where, seeds=seeds, binary=binary, tolerances=tolerances_of(exp),
                          backend=backend, preset=preset, timeout_s=timeout, progress=not no_progress)
    finally:
        backend.close()
    ok = len(rep.seeds) - len(rep.failed)
    _echo(f"replicates      {ok} ok, {len(rep.failed)} failed" + "".join(f"\n  seed {s}: {r}" for s, r in rep.failed))
    # a measurement sharing its runs with an earlier one repeats its rows: each is shown once
    for row in rep.table.itertuples():
        if row.observable in trials.plotted_responses(exp) and not row.repeat:
            _echo(f"  {row.observable:<22} mean {row.mean:.4g} {row.unit}, std {row.std:.3g}, CV {row.cv_pct:.2f} %")
    if len(rep.pair_errors):
        _echo("replicate against replicate (every ordered pair), as the loop measures a run against its target:")
        for row in rep.pair_errors.itertuples():
            if row.repeat:
                continue
            flag = "  (above the tolerance: a match within it may be chance)" if row.p90 > row.tolerance else ""
            _echo(f"  {row.label:<20} median {row.median * 100:5.1f} %   p90 {row.p90 * 100:5.1f} %   "
                  f"tolerance {row.tolerance * 100:g} %{flag}")
        _echo(f"pairs meeting every tolerance: {rep.pairs_meeting * 100:.0f} %")
    _echo(f"written         {ws / 'noise.csv'}, {ws / 'noise.json'}")
    if ok < 2:
        raise typer.Exit(1)


@app.command("posterior")
def posterior_cmd(
    experiment_dir: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)")],
    workspace: WorkspaceOpt = None,
    steps: Annotated[int, typer.Option(metavar="N", help="sampler steps per walker")] = 10000,
    burn: Annotated[int, typer.Option(metavar="N", help="steps discarded at the start of each walker")] = 2000,
    seed: Annotated[int, typer.Option(metavar="N", help="seed of the sampler")] = 0,
) -> None:
    """The parameters' posterior from a finished calibration's runs (GP emulators, replicate noise, emcee)."""
    from .experiment import load_experiment
    from .posterior import posterior, write_posterior

    exp = load_experiment(experiment_dir)
    if steps < 100 or not 0 <= burn < steps:
        raise CalibError("give --steps of at least 100 and a --burn between 0 and --steps", field="--steps/--burn")
    ws = _workspace(workspace, exp.name)
    _echo(f"calib posterior: {exp.name}, {len(exp.space)} parameters, workspace {ws}")
    result = posterior(exp, ws, steps=steps, burn=burn, seed=seed)
    written = write_posterior(exp, ws, result)
    _echo(f"samples         {len(result.coded)} (acceptance {result.acceptance:.2f}, "
          f"autocorrelation {result.autocorr_steps:.0f} steps)")
    _echo(f"{'parameter':<28} {'median':>10} {'90 % interval':>25} {'of range':>9}")
    for r in result.summary.itertuples():
        flag = "" if r.identified else "  not identified"
        _echo(f"  {r.parameter:<26} {r.median:>10.4g} [{r.low90:>10.4g}, {r.high90:>10.4g}] {r.unit:<6} "
              f"{r.width_of_range:>6.0%}{flag}")
    pair = result.strongest_pair
    if pair is not None:
        _echo(f"strongest pair  {pair[0]} and {pair[1]}: correlation {pair[2]:+.2f}")
    for r in result.predictive.itertuples():
        _echo(f"  {r.observable:<20} target {r.target:.4g}, predictive {r.predictive_median:.4g} "
              f"[{r.predictive_low90:.4g}, {r.predictive_high90:.4g}], {r.within_tolerance:.0%} within tolerance; "
              f"scatter {r.noise_cv:.1%} (CV) from {r.noise_from}")
    for note in result.notes:
        _echo(f"note: {note}")
    _echo("written         " + ", ".join(str(w) for w in written))


@app.command("cg")
def coarse_grain(
    dumps: Annotated[list[Path], typer.Argument(metavar="DUMP...", help="LIGGGHTS particle dumps (dump custom; .gz too), in time order")],
    out: Annotated[Path, typer.Option("-o", "--out", metavar="FILE", help="HDF5 file to write")],
    contacts: Annotated[list[Path] | None, typer.Option("--contacts", metavar="FILE", help="contact dumps (dump local of compute pair/gran/local); repeatable")] = None,
    spacing_mm: Annotated[float | None, typer.Option("--spacing-mm", metavar="MM", help="grid spacing (mm)")] = None,
    cells: Annotated[tuple[int, int, int] | None, typer.Option("--cells", metavar="NX NY NZ", help="cell counts along x, y and z")] = None,
    width_factor: Annotated[float, typer.Option(metavar="K", help="kernel width w = K x mean particle radius")] = 3.0,
    average: Annotated[bool, typer.Option("--average", help="also write the time average over all frames")] = False,
    vtk: Annotated[Path | None, typer.Option("--vtk", metavar="DIR", help="directory for VTK rectilinear grids (.vtr)")] = None,
    plots: Annotated[Path | None, typer.Option("--plots", metavar="DIR", help="directory for PNG slices")] = None,
    contact_mode: Annotated[Literal["line", "point"], typer.Option(help="line (Eq. 2, weighted along the branch) or point (faster)")] = "line",
) -> None:
    """Coarse-grained continuum fields (Eqs. 2-6) from LIGGGHTS dumps."""
    from .fields.command import coarse_grain_files

    if (spacing_mm is None) == (cells is None):
        raise CalibError("give exactly one of --spacing-mm or --cells", field="--spacing-mm/--cells")
    if spacing_mm is not None and not spacing_mm > 0:
        raise CalibError("must be positive", field="--spacing-mm")
    if contact_mode not in ("line", "point"):
        raise CalibError("must be line or point", field="--contact-mode")
    for path in [*dumps, *(contacts or [])]:
        if not path.is_file():
            raise CalibError("no such dump file", path=path)
    summary = coarse_grain_files(list(dumps), list(contacts) if contacts else None,
                                 spacing=None if spacing_mm is None else spacing_mm * 1e-3,
                                 cells=tuple(cells) if cells else None, width_factor=width_factor,
                                 average=average, out=out, vtk_dir=vtk, plots_dir=plots,
                                 contact_mode=contact_mode)
    shape = "x".join(str(n) for n in summary["grid_shape"])
    _echo(f"wrote {out}: {summary['frames']} frame(s) on a {shape} grid, spacing "
          + " x ".join(f"{s * 1e3:.3g}" for s in summary["spacing_m"]) + " mm")
    if summary["mass_total_kg"]:
        kept = summary["mass_in_grid_kg"][-1] / summary["mass_total_kg"][-1] if summary["mass_total_kg"][-1] else float("nan")
        _echo(f"mass in the grid / particle mass (last frame): {kept:.6f}; particles outside the box (max): {summary['particles_outside_max']}")
    if contacts:
        _echo(f"contacts used: {summary['contacts_used']}")


def _add_rig_commands() -> None:
    """Each rig's own commands (``calib dosing ...``, ``calib bfe``), from its ``cli`` module."""
    import importlib

    from .rigs import rig_cli_modules

    for module in rig_cli_modules():
        importlib.import_module(module).register(app)


_add_rig_commands()


RESUME_HINT = "finished runs are kept; run the same command again to resume"


class Terminated(KeyboardInterrupt):
    """Ctrl-C, SIGTERM or SIGHUP: the study cancels and kills its LIGGGHTS runs (which signal it
    was is in ``_RECEIVED``)."""


_RECEIVED: list[int] = []


def _on_signal(signum, frame) -> None:
    """The first signal interrupts; later ones are only noted, so that they cannot cut the clean-up
    short (and no signal is set to be ignored: a LIGGGHTS launched meanwhile would inherit that)."""
    _RECEIVED.append(signum)
    if len(_RECEIVED) == 1:
        exc = Terminated(signum)
        if not defer(exc):  # in the middle of forking a LIGGGHTS: raised once the child is known
            raise exc


def _interrupted(signum: int) -> int:
    import signal

    name = signal.Signals(signum).name
    typer.echo(f"calib: interrupted ({name}); the running LIGGGHTS processes were stopped; {RESUME_HINT}", err=True)
    return 128 + int(signum)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: CalibError -> one line on stderr, exit code 2; Ctrl-C, SIGTERM and
    SIGHUP stop the running simulations and say how to resume (exit code 128 + the signal).  A
    signal that is ignored when calib starts (``nohup``) stays ignored."""
    import signal
    import threading

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            if signal.getsignal(sig) is not signal.SIG_IGN:
                previous[sig] = signal.signal(sig, _on_signal)
    _RECEIVED.clear()
    try:
        try:
            code = app(args=argv, standalone_mode=False)  # typer turns KeyboardInterrupt into exit code 130
        except CalibError as exc:
            if _RECEIVED:
                return _interrupted(_RECEIVED[0])
            typer.echo(f"calib: error: {exc}", err=True)
            return 2
        except typer.Exit as exc:
            code = exc.exit_code
        except (typer.Abort, KeyboardInterrupt):
            return _interrupted(_RECEIVED[0] if _RECEIVED else signal.SIGINT)
        except Exception as exc:
            if _RECEIVED:  # the clean-up after a signal failed in another way: still say how to resume
                return _interrupted(_RECEIVED[0])
            # click's usage errors (typer vendors click, so recognise them by their interface)
            if hasattr(exc, "show") and hasattr(exc, "exit_code"):
                exc.show()
                return int(exc.exit_code) or 2
            raise
        if _RECEIVED:
            return _interrupted(_RECEIVED[0])
        return code if isinstance(code, int) else 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
