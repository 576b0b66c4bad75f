"""``calib twin``, ``calib evaluate``, ``calib noise`` and ``calib predict``: a twin experiment, a
table of points, the run-to-run scatter, and a calibration's prediction of another process."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from ..config.experiment import load_experiment
from ..errors import CalibError
from ..material.particles import check_seed
from ..runs.liggghts import find_liggghts
from ..study.evaluate import evaluate, read_points
from ..study.noise import noise_study, point_at
from ..study.predict import plan, predict
from ..study.twin import draw_values, make_twin
from .options import (
    BackendOpt,
    ClusterConfigOpt,
    ClusterOpt,
    JobsOpt,
    LiggghtsOpt,
    NoProgressOpt,
    SchedulerOpt,
    TimeoutOpt,
    WorkspaceOpt,
    echo,
    exit_codes,
    open_backend,
    predictive_line,
    workspace_of,
)


def register(app: typer.Typer) -> None:
    app.command(
        "twin", epilog=exit_codes(failed="the twin simulation failed (try another --seed)")
    )(twin_cmd)
    app.command(
        "evaluate",
        epilog=exit_codes(failed="every point failed (a failed point is a row of the table)"),
    )(evaluate_cmd)
    app.command("noise", epilog=exit_codes(failed="fewer than two replicates finished"))(noise_cmd)
    app.command("predict", epilog=exit_codes(failed="fewer than two samples finished"))(predict_cmd)


def twin_cmd(
    experiment_dir: Annotated[
        Path,
        typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)"),
    ],
    out: Annotated[Path, typer.Option("--out", metavar="DIR", help="the new experiment directory")],
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", metavar="NAME=VALUE", help="NAME=VALUE; the others are drawn with --seed"
        ),
    ] = None,
    seed: Annotated[int, typer.Option(metavar="N", help="seed of the drawn parameters")] = 0,
    insertion_seed: Annotated[
        int | None,
        typer.Option(
            metavar="N",
            help=(
                "particle insertion seed of the twin run (default: the experiment's seed + 1, "
                "so the target is another realisation than the calibration's runs)"
            ),
        ),
    ] = None,
    replicates: Annotated[
        int,
        typer.Option(
            metavar="K",
            help=(
                "runs at the truth (insertion seeds S..S+K-1) averaged into the target, their "
                "standard errors as [measured.uncertainty], as an instrument's average of K tests "
                "(1: one run, the pessimistic case)"
            ),
        ),
    ] = 1,
    workspace: WorkspaceOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: NoProgressOpt = False,
) -> None:
    """A twin experiment: one simulation (or the mean of K) whose outputs become the measured data.

    Writes the new experiment directory OUT: experiment.toml (the experiment with the simulated
    data as [measured]; with --replicates K, their mean and its standard errors as
    [measured.uncertainty]), the measured table(s) it names (FT4: measured_ft4.csv) and truth.toml
    (the parameters of the simulation); the simulations' run directories go to WORKSPACE/runs/.
    """

    exp = load_experiment(experiment_dir)
    if insertion_seed is not None:
        check_seed(insertion_seed, "--insertion-seed")
    if seed < 0:
        raise CalibError(f"must be a non-negative integer, got {seed}", field="--seed")
    values = draw_values(exp, exp.parse_set(set_ or []), seed)
    binary = find_liggghts(liggghts)
    ws = workspace_of(workspace, exp.name)
    echo(f"calib twin: {exp.name} into {out}, workspace {ws}")
    path, result = make_twin(
        exp,
        out,
        values,
        ws,
        binary,
        insertion_seed=insertion_seed,
        progress=not no_progress,
        announce=echo,
        replicates=replicates,
    )
    labels = {n: label for n, (_, label) in exp.relative_tolerances.items()}
    units = exp.observable_units
    shown = ", ".join(
        f"{labels.get(n, n)} {result[n]:.4g} {units.get(n, '')}".rstrip()
        for n in exp.main_responses
        if n in result
    )
    echo(
        f"twin experiment {path}: {shown}"
        + (f" (the mean of {replicates} runs)" if replicates > 1 else "")
    )
    for p in exp.space:
        echo(f"  {p.name:<28} {values[p.name] / p.display_factor:.4g} {p.display_unit or p.unit}")


def evaluate_cmd(
    experiment_dir: Annotated[
        Path,
        typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)"),
    ],
    points: Annotated[
        Path,
        typer.Argument(
            metavar="POINTS",
            help="CSV with one column per parameter (the experiment's units), a row per point",
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", metavar="FILE", help="the table written (default: WORKSPACE/evaluations.csv)"
        ),
    ] = None,
    workspace: WorkspaceOpt = None,
    jobs: JobsOpt = None,
    timeout: TimeoutOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: NoProgressOpt = False,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """Run one trial per point of a table and write its responses, errors and verdict.

    For samplers calib does not drive.  Writes WORKSPACE/evaluations.csv (or --out) and a run
    directory per simulation under WORKSPACE/runs/.
    """

    exp = load_experiment(experiment_dir)
    values = read_points(exp, points)
    ws = workspace_of(workspace, exp.name)
    binary = find_liggghts(liggghts)
    echo(f"calib evaluate: {exp.name}, {len(values)} points from {points}, workspace {ws}")
    with open_backend(backend_kind, jobs, scheduler, cluster, cluster_config, ws) as backend:
        table = evaluate(
            exp,
            ws,
            values,
            binary=binary,
            backend=backend,
            timeout_s=timeout,
            progress=not no_progress,
            out=out,
        )
    failed = table[table["status"] != "ok"]
    echo(
        f"points          {len(table) - len(failed)} ok, {len(failed)} failed, "
        f"{int(table['meets_targets'].sum())} meeting every target"
        + "".join(f"\n  {r.run_id}: {r.reason}" for r in failed.itertuples())
    )
    echo(f"written         {out or ws / 'evaluations.csv'}")
    if len(failed) == len(table):
        raise typer.Exit(1)


def noise_cmd(
    experiment_dir: Annotated[
        Path,
        typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)"),
    ],
    seeds: Annotated[
        int, typer.Option(metavar="N", help="replicates: the experiment's seed and the next N-1")
    ] = 8,
    at: Annotated[
        list[str] | None,
        typer.Option(
            "--at",
            metavar="POINT",
            help=(
                "centre (default), truth (truth.toml), best (the workspace's calibrated.toml) or "
                "NAME=VALUE (repeatable; the experiment's units)"
            ),
        ),
    ] = None,
    preset: Annotated[
        Literal["tiny", "quick", "paper"] | None,
        typer.Option(help="particle size and bed of the deck (default: the experiment's)"),
    ] = None,
    workspace: WorkspaceOpt = None,
    jobs: JobsOpt = None,
    timeout: TimeoutOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: NoProgressOpt = False,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """Run-to-run scatter of every observable: replicates at one point.

    The replicates differ only in the insertion seed.  Writes to WORKSPACE: noise.csv, noise.json
    (which calib optimise and calib posterior read) and a run directory per replicate under runs/.
    """

    exp = load_experiment(experiment_dir)
    ws = workspace_of(workspace, exp.name)
    values, where = point_at(exp, at or [], ws)
    binary = find_liggghts(liggghts)
    echo(
        f"calib noise: {exp.name} at {where}, preset {preset or exp.preset}, "
        f"{seeds} replicates, workspace {ws}"
    )
    with open_backend(backend_kind, jobs, scheduler, cluster, cluster_config, ws) as backend:
        rep = noise_study(
            exp,
            ws,
            values,
            where,
            seeds=seeds,
            binary=binary,
            tolerances=dict(exp.tolerances),
            backend=backend,
            preset=preset,
            timeout_s=timeout,
            progress=not no_progress,
        )
    ok = len(rep.seeds) - len(rep.failed)
    rate, low, high = rep.failure_rate
    echo(
        f"replicates      {ok} ok, {len(rep.failed)} failed"
        + "".join(f"\n  seed {s}: {r}" for s, r in rep.failed)
    )
    echo(
        f"failure rate    {rate * 100:.0f} % of {len(rep.seeds)} "
        f"(90 % interval {low * 100:.0f}-{high * 100:.0f} %)"
    )
    # a measurement sharing its runs with an earlier one repeats its rows: each is shown once
    for row in rep.table.itertuples():
        if row.observable in exp.plotted_responses and not row.repeat:
            echo(
                f"  {row.observable:<22} mean {row.mean:.4g} {row.unit}, std {row.std:.3g}, "
                f"CV {row.cv_pct:.2f} %"
            )
    if len(rep.pair_errors):
        echo(
            "replicate against replicate (every ordered pair), as the loop measures a run "
            "against its target:"
        )
        for row in rep.pair_errors.itertuples():
            if row.repeat:
                continue
            flag = (
                "  (above the tolerance: a match within it may be chance)"
                if row.p90 > row.tolerance
                else ""
            )
            echo(
                f"  {row.label:<20} median {row.median * 100:5.1f} %   "
                f"p90 {row.p90 * 100:5.1f} %   tolerance {row.tolerance * 100:g} %{flag}"
            )
        echo(f"pairs meeting every tolerance: {rep.pairs_meeting * 100:.0f} %")
    echo(f"written         {ws / 'noise.csv'}, {ws / 'noise.json'}")
    if ok < 2:
        raise typer.Exit(1)


def predict_cmd(
    experiment_dir: Annotated[
        Path,
        typer.Argument(
            metavar="EXPERIMENT",
            help="the calibrated experiment (its workspace holds posterior.csv)",
        ),
    ],
    target_dir: Annotated[
        Path,
        typer.Argument(
            metavar="TARGET",
            help="the experiment to predict: its rig, settings and measured value (if any)",
        ),
    ],
    samples: Annotated[
        int, typer.Option(metavar="N", help="points drawn from the posterior (or the box)")
    ] = 32,
    replicates: Annotated[
        int,
        typer.Option(
            metavar="K",
            help="insertion seeds at the posterior median, for the runs' own scatter (0: none)",
        ),
    ] = 4,
    prior: Annotated[
        bool,
        typer.Option(
            "--prior", help="the prior predictive: N points uniform in the calibration's box"
        ),
    ] = False,
    seed: Annotated[int, typer.Option(metavar="N", help="seed of the draw")] = 0,
    preset: Annotated[
        Literal["tiny", "quick", "paper"] | None,
        typer.Option(help="particle size and bed of the target's runs (default: the target's)"),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            metavar="DIR",
            help="the directory written (default: WORKSPACE/predict/<target name>)",
        ),
    ] = None,
    workspace: WorkspaceOpt = None,
    jobs: JobsOpt = None,
    timeout: TimeoutOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: NoProgressOpt = False,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """Predict another experiment's observables from a calibration's posterior.

    Runs TARGET's rig with the calibrated material at N posterior points and K replicates at the
    posterior median.  Writes to WORKSPACE/predict/<target name>/ (or --out): predictive.csv (a
    row per point: its parameters and observables), replicates.csv, predictive.json (per
    observable: median, 90 % interval, the runs' and the parameters' shares, the width's ratio to
    the prior predictive's) and predictive.png; with --prior the same files named prior_*.  The
    runs go to WORKSPACE/runs/.
    """

    source = load_experiment(experiment_dir)
    target = load_experiment(target_dir)
    ws = workspace_of(workspace, source.name)
    p = plan(source, target, ws, samples=samples, seed=seed, prior=prior, preset=preset)
    if replicates < 0 or replicates == 1:
        raise CalibError(
            f"needs 0 (no split) or at least 2 replicates, got {replicates}", field="--replicates"
        )
    binary = find_liggghts(liggghts)
    kind = "prior predictive" if prior else "posterior predictive"
    echo(
        f"calib predict: {target.name} from {source.name}, {kind}, {len(p.points)} samples and "
        f"{replicates} replicates, preset {p.preset}, workspace {ws}"
    )
    for note in p.notes:
        echo(f"note            {note}")
    with open_backend(backend_kind, jobs, scheduler, cluster, cluster_config, ws) as backend:
        result = predict(
            p,
            ws,
            replicates=replicates,
            binary=binary,
            out=out,
            backend=backend,
            timeout_s=timeout,
            progress=not no_progress,
        )
    failed = result.table[result.table["status"] != "ok"]
    echo(
        f"samples         {len(result.table) - len(failed)} ok, {len(failed)} failed"
        + "".join(f"\n  {r.run_id}: {r.reason}" for r in failed.itertuples())
    )
    ratio = result.ratio
    for name in target_responses(result):
        echo(predictive_line(name, result.summary[name]))
    if ratio:
        echo(
            "width ratio     the posterior predictive's 90 % width over the prior predictive's: "
            + ", ".join(f"{n} {ratio[n]:.2f}" for n in target_responses(result) if n in ratio)
        )
    echo(f"written         {', '.join(str(w) for w in result.written)}")
    if len(result.table) - len(failed) < 2:
        raise typer.Exit(1)


def target_responses(result) -> list[str]:
    """The observables a prediction prints: the target's plotted ones."""
    return [n for n in result.plan.merged.plotted_responses if n in result.summary]
