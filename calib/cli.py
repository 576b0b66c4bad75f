"""The ``calib`` command line: parses arguments and calls the library, nothing else.

Every user mistake is a :class:`~calib.errors.CalibError`: one line on stderr, exit code 2, no
traceback.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Literal

import typer

from .contact.cli import contact_command
from .errors import CalibError
from .runs.liggghts import defer  # at import: the signal handler must not import

# plain help (no rich markup: it would eat "[cluster.slurm]" and other bracketed words in help texts)
app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="Calibrate LIGGGHTS powder models against the FT4 rheometer, and run them.")
run_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Designed studies (many runs).")
app.add_typer(run_app, name="run")
dosing_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="The dosing-wheel deck with a (calibrated) powder, and its analyses.")
app.add_typer(dosing_app, name="dosing")

LiggghtsOpt = Annotated[Path | None, typer.Option("--liggghts", metavar="PATH", help="LIGGGHTS binary (else $CALIB_LIGGGHTS, else liggghts on PATH)")]
BackendOpt = Annotated[Literal["local", "dask"], typer.Option("--backend", help="local (processes here) or dask")]
SchedulerOpt = Annotated[str | None, typer.Option("--scheduler", metavar="ADDRESS", help="address of a running Dask scheduler (with --backend dask)")]
ClusterOpt = Annotated[Literal["slurm", "pbs"] | None, typer.Option("--cluster", help="slurm or pbs: start workers through dask-jobqueue (with --backend dask)")]
ClusterConfigOpt = Annotated[Path | None, typer.Option("--cluster-config", metavar="FILE", help="TOML file with a [cluster.slurm] / [cluster.pbs] section")]
RetryOpt = Annotated[bool, typer.Option(
    "--retry-failed", help="run the failed runs once more (after a fix, or with a longer --timeout); "
                           "otherwise a failed run is a result and is not run again")]
WorkspaceOpt = Annotated[Path | None, typer.Option("--workspace", metavar="DIR", help="workspace directory (default: calib-runs/<experiment name>)")]


def _workspace(ws: Path | None, name: str) -> Path:
    return ws if ws is not None else Path("calib-runs") / name


def _backend(kind: str, jobs: int | None, scheduler: str | None, cluster: str | None,
             cluster_config: Path | None, workspace: Path):
    if kind not in ("local", "dask"):
        raise CalibError(f"must be local or dask, got {kind!r}", field="--backend")
    if kind == "local" and scheduler is None and cluster is None and cluster_config is None:
        from .runs.backends import LocalBackend

        return LocalBackend(jobs)
    try:
        from .runs.dask_backend import make_backend
    except ImportError as exc:
        raise CalibError(f"the dask backend needs the cluster extra: pip install 'calib[cluster]' ({exc})") from None
    workspace.mkdir(parents=True, exist_ok=True)
    return make_backend(kind, jobs=jobs, scheduler=scheduler, cluster=cluster, cluster_config=cluster_config,
                        workspace=workspace)


def _echo(text: str = "") -> None:
    typer.echo(text)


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
    """Render, run and parse one FT4 BFE simulation; print BFE and bulk density."""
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
    _print_result(run_dir, result)
    if result.get("status") != "ok":
        raise typer.Exit(1)


def _print_result(run_dir: Path, r: dict) -> None:
    deck = r.get("deck", {})
    _echo(f"run directory   {run_dir}")
    if deck:
        _echo(f"particles       {r.get('particles', '?')} {deck.get('particle_shape')} (sphere radius {deck.get('sphere_radius_mm'):g} mm), contact model {deck.get('contact_model')}")
        _echo(f"timestep        {deck.get('timestep_s'):.3g} s (limited by {deck.get('limited_by')}; Rayleigh time {deck.get('rayleigh_time_s'):.3g} s)")
        _echo(f"blade           {deck.get('blade_diameter_mm'):g} mm, {deck.get('rotation_rpm'):.1f} rpm, descending {deck.get('descent_speed_mm_s'):.2f} mm/s "
              f"from {deck.get('start_height_mm'):.2f} to {deck.get('stop_height_mm'):.2f} mm")
    if r.get("status") == "ok":
        _echo(f"BFE             {r['bfe_mJ']:.4g} mJ")
        _echo(f"bulk density    {r['bulk_density_g_ml']:.4g} g/mL (solid fraction {r.get('solid_fraction', float('nan')):.3f})")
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
    timeout: Annotated[float | None, typer.Option(metavar="SECONDS", help="time-out per run (s)")] = None,
    liggghts: LiggghtsOpt = None,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress display")] = False,
    retry_failed: RetryOpt = False,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """Calibrate: the screening study, then iterations until BFE, bulk density and torque curve match."""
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
                       progress=not no_progress, retry_failed=retry_failed)
    finally:
        backend.close()
    h = cal.history
    n = h["run_id"].nunique()
    tol = cal.tolerances
    if cal.best is not None:
        b = cal.best
        verdict = f"converged after {n} runs" if cal.converged else f"not converged: the budget ran out after {n} runs"
        _echo(verdict + f"; best run {b['run']} ({b['run_id']}, {b['source']})")
        for col, key, label in (("bfe_error", "bfe", "BFE"), ("bulk_density_error", "bulk_density", "bulk density"),
                                ("torque_nrmse", "torque_nrmse", "torque curve NRMSE")):
            v = b[col]
            mark = "ok" if v <= tol[key] else "MISSED"
            _echo(f"  {label:<20} error {v * 100:6.2f} %   tolerance {tol[key] * 100:g} %   {mark}")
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
    from .decks.ft4 import check_seed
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
    _echo(f"twin experiment {path}: BFE {result['bfe_mJ']:.4g} mJ, bulk density {result['bulk_density_g_ml']:.4g} g/mL")
    for p in exp.space:
        _echo(f"  {p.name:<28} {values[p.name] / p.display_factor:.4g} {p.display_unit or p.unit}")


app.command("contact")(contact_command)


@app.command("noise")
def noise_cmd(
    experiment_dir: Annotated[Path, typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)")],
    seeds: Annotated[int, typer.Option(metavar="N", help="replicates: the experiment's seed and the next N-1")] = 8,
    at: Annotated[list[str] | None, typer.Option("--at", metavar="POINT", help="centre (default), truth (truth.toml), best (the workspace's calibrated.toml) or NAME=VALUE (repeatable; the experiment's units)")] = None,
    preset: Annotated[Literal["tiny", "quick", "paper"] | None, typer.Option(help="particle size and bed of the deck (default: the experiment's)")] = None,
    workspace: WorkspaceOpt = None,
    jobs: Annotated[int | None, typer.Option(metavar="N", help="runs at once (default: the number of cores)")] = None,
    timeout: Annotated[float | None, typer.Option(metavar="SECONDS", help="time-out per run (s)")] = None,
    liggghts: LiggghtsOpt = None,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress display")] = False,
) -> None:
    """Run-to-run scatter of every observable: replicates at one point, differing only in the insertion seed."""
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
    for row in rep.table.itertuples():
        if row.observable in ("bfe_mJ", "bulk_density_g_ml", "torque_mNm_at_50pct"):
            _echo(f"  {row.observable:<22} mean {row.mean:.4g} {row.unit}, std {row.std:.3g}, CV {row.cv_pct:.2f} %")
    if len(rep.pair_errors):
        _echo("replicate against replicate (every ordered pair), as the loop measures a run against its target:")
        for row in rep.pair_errors.itertuples():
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


@app.command()
def bfe(
    csv: Annotated[Path, typer.Argument(metavar="CSV", help="curve with columns height_mm, torque_mNm, force_N")],
    blade_diameter_mm: Annotated[float, typer.Option(metavar="MM", help="blade diameter (mm)")] = 23.5,
    helix_angle_deg: Annotated[float, typer.Option(metavar="DEG", help="helix angle (deg)")] = -5.0,
) -> None:
    """Basic flowability energy (Eq. 1) of a torque and force curve, in mJ."""
    import math

    from .experiment import _read_curve
    from .results.ft4 import bfe_from_curve

    if not csv.is_file():
        raise CalibError("no such file", path=csv)
    if not blade_diameter_mm > 0:
        raise CalibError("must be positive", field="--blade-diameter-mm")
    if not 0 < abs(helix_angle_deg) < 90:
        raise CalibError("must be between -90 and 90 deg and not zero", field="--helix-angle-deg")
    curve = _read_curve(csv, "curve")
    energy = bfe_from_curve(curve, blade_diameter_mm * 1e-3, math.radians(helix_angle_deg))
    _echo(f"BFE = {energy * 1e3:.4f} mJ  ({len(curve)} samples, {curve['height_mm'].min():.2f} to "
          f"{curve['height_mm'].max():.2f} mm, blade {blade_diameter_mm:g} mm, helix {helix_angle_deg:g} deg)")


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


@dosing_app.command("run")
def dosing_run(
    experiment_dir: Annotated[Path | None, typer.Argument(metavar="EXPERIMENT", help="an experiment directory whose material to use")] = None,
    material: Annotated[Path | None, typer.Option("--material", metavar="FILE", help="calibrated.toml (contact_model and [material])")] = None,
    speed_rpm: Annotated[float | None, typer.Option(metavar="RPM", help="wheel speed (rpm; default: the preset's)")] = None,
    time_s: Annotated[float | None, typer.Option(metavar="SECONDS", help="physical time of dosing (s; default: the preset's)")] = None,
    preset: Annotated[Literal["tiny", "quick", "paper"], typer.Option(help="size of the dosing deck")] = "tiny",
    workspace: Annotated[Path, typer.Option(metavar="DIR", help="workspace directory")] = Path("calib-runs/dosing"),
    liggghts: LiggghtsOpt = None,
    timeout: Annotated[float | None, typer.Option(metavar="SECONDS", help="time-out of the run (s)")] = None,
    seed: Annotated[int | None, typer.Option(metavar="N", help="insertion seed (default: the experiment's, else 1); "
                                             "runs that differ only in it are replicates")] = None,
    force: Annotated[bool, typer.Option(help="re-run even when a finished result exists")] = False,
) -> None:
    """Run the dosing wheel (hopper, wheel with dose units, vibrating floor)."""
    from .dosing.run import run_dosing
    from .runs.liggghts import find_liggghts

    if (experiment_dir is None) == (material is None):
        raise CalibError("give an EXPERIMENT_DIR or --material calibrated.toml (one of them)", field="EXPERIMENT_DIR/--material")
    if speed_rpm is not None and not speed_rpm > 0:
        raise CalibError("must be positive", field="--speed-rpm")
    if time_s is not None and not time_s > 0:
        raise CalibError("must be positive", field="--time-s")
    if seed is not None:
        from .decks.ft4 import check_seed

        check_seed(seed, "--seed")
    binary = find_liggghts(liggghts)
    run_dir, result = run_dosing(None, experiment_dir, material_toml=material, speed_rpm=speed_rpm, time_s=time_s,
                                 preset=preset, workspace=workspace, binary=binary, timeout_s=timeout, force=force,
                                 seed=seed)
    _echo(f"run directory       {run_dir}")
    shown = (("status", "status", "{}", ""), ("reason", "reason", "{}", ""),
             ("mass_inserted_g", "mass inserted", "{:.4g}", " g"), ("mass_out_g", "mass out", "{:.4g}", " g"),
             ("mass_sink_g", "mass in the sink", "{:.4g}", " g"), ("mass_in_system_g", "mass in system", "{:.4g}", " g"),
             ("mass_balance_error", "mass balance error", "{:.2g}", " (relative)"),
             ("lost_particles", "lost particles", "{}", ""), ("wall_time_s", "wall time", "{:.1f}", " s"))
    for key, label, fmt, unit in shown:
        if result.get(key) is not None:
            _echo(f"{label:<20}{fmt.format(result[key])}{unit}")
    if result.get("status") != "ok":
        raise typer.Exit(1)


@dosing_app.command("analyse")
def dosing_analyse(run_dir: Annotated[Path, typer.Argument(metavar="RUN_DIR", help="a dosing run directory")]) -> None:
    """Mass per dose unit, mass flow rate, floor coverage, force profile: CSV and PNG in RUN_DIR/analysis."""
    from .dosing.run import analyse_run

    if not (run_dir / "result.json").is_file():
        raise CalibError("not a finished dosing run directory (no result.json)", path=run_dir)
    summary = analyse_run(run_dir)
    _echo(f"analysis in {run_dir / 'analysis'}")
    for key, value in summary.items():
        if isinstance(value, (int, float, str)):
            _echo(f"  {key:<32} {value:.4g}" if isinstance(value, float) else f"  {key:<32} {value}")
    import pandas as pd

    bins = pd.read_csv(run_dir / "analysis" / "bin_reduction.csv")
    _echo("  dose-unit bins (1 bottom .. 4 top at the start of discharge):")
    _echo(f"  {'bin':>5} {'start g':>9} {'end g':>9} {'first pass %':>13} {'start to end %':>15}")
    for row in bins.itertuples():
        _echo(f"  {row.bin:>5} {row.mass_start_g:>9.3f} {row.mass_end_g:>9.3f} {row.reduction_rate_pct:>13.1f} "
              f"{row.net_change_pct:>15.1f}")


@dosing_app.command("compare")
def dosing_compare(
    run_a: Annotated[Path, typer.Argument(metavar="RUN_DIR_A", help="first dosing run directory")],
    run_b: Annotated[Path, typer.Argument(metavar="RUN_DIR_B", help="second dosing run directory")],
    out: Annotated[Path, typer.Option("--out", metavar="DIR", help="output directory")] = Path("dosing-compare"),
    label_a: Annotated[str | None, typer.Option("--label-a", metavar="TEXT", help="name of the first powder (default: its run id)")] = None,
    label_b: Annotated[str | None, typer.Option("--label-b", metavar="TEXT", help="name of the second powder (default: its run id)")] = None,
) -> None:
    """Two powders side by side: one table and overlaid plots."""
    from .dosing.run import compare_runs

    for d in (run_a, run_b):
        if not (d / "result.json").is_file():
            raise CalibError("not a finished dosing run directory (no result.json)", path=d)
    table = compare_runs(run_a, run_b, out, (label_a, label_b))
    _echo(table.to_string())
    _echo(f"written to {out}")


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
