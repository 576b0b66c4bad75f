"""``calib optimise`` and ``calib posterior``: the calibration and its posterior."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from ..calibrate.budget import Budget, width_budget
from ..calibrate.loop import optimise
from ..calibrate.plan import make_plan, measured_widths
from ..calibrate.posterior import posterior, write_posterior
from ..config.experiment import load_experiment
from ..errors import CalibError
from ..runs.liggghts import build_id, find_liggghts
from .options import (
    BackendOpt,
    ClusterConfigOpt,
    ClusterOpt,
    LiggghtsOpt,
    NoProgressOpt,
    RetryOpt,
    SchedulerOpt,
    TimeoutOpt,
    WorkspaceOpt,
    echo,
    exit_codes,
    open_backend,
    workspace_of,
)


def register(app: typer.Typer) -> None:
    app.command(
        "optimise",
        epilog=exit_codes(
            budget="the run budget (--max-runs) was spent without meeting the targets (also when "
            "no run finished)"
        ),
    )(optimise_cmd)
    app.command("posterior", epilog=exit_codes())(posterior_cmd)
    app.command("plan", epilog=exit_codes())(plan_cmd)


def optimise_cmd(
    experiment_dir: Annotated[
        Path,
        typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)"),
    ],
    workspace: WorkspaceOpt = None,
    jobs: Annotated[
        int | None,
        typer.Option(
            metavar="N", help="runs at once; above 1 the loop proposes several points per iteration"
        ),
    ] = None,
    max_runs: Annotated[
        int | None,
        typer.Option(metavar="N", help="budget of simulations, screening included (default 24)"),
    ] = None,
    timeout: TimeoutOpt = None,
    liggghts: LiggghtsOpt = None,
    no_progress: NoProgressOpt = False,
    retry_failed: RetryOpt = False,
    identify: Annotated[
        int,
        typer.Option(
            metavar="N",
            help=(
                "once a run meets every target, N more runs (beyond --max-runs), "
                "each where it shrinks the posterior most"
            ),
        ),
    ] = 0,
    backend_kind: BackendOpt = "local",
    scheduler: SchedulerOpt = None,
    cluster: ClusterOpt = None,
    cluster_config: ClusterConfigOpt = None,
) -> None:
    """Calibrate: the screening study, then iterations until every target is met.

    Writes to WORKSPACE: design.csv, a run directory per simulation under runs/, proposals.json
    (the state a second invocation resumes from), history.csv (every run, its errors and score),
    calibrated.toml (the best run's material, its [uncertainty] band), identifiability.csv,
    calibration_convergence.png and the rigs' calibration_*.png.  A failed run is recorded in
    history.csv and does not change the exit code.
    """

    exp = load_experiment(experiment_dir)
    binary = find_liggghts(liggghts)
    ws = workspace_of(workspace, exp.name)
    echo(
        f"calib optimise: {exp.name}, {len(exp.space)} parameters, "
        f"preset {exp.preset}, workspace {ws}"
    )
    with open_backend(backend_kind, jobs, scheduler, cluster, cluster_config, ws) as backend:
        cal = optimise(
            exp,
            ws,
            binary=binary,
            jobs=jobs,
            max_runs=max_runs,
            timeout_s=timeout,
            backend=backend,
            progress=not no_progress,
            retry_failed=retry_failed,
            identify=identify,
        )
    h = cal.history
    n = h["run_id"].nunique()
    tol = cal.tolerances
    if cal.best is not None:
        b = cal.best
        verdict = (
            f"converged after {n} runs"
            if cal.converged
            else f"not converged: the budget ran out after {n} runs"
        )
        echo(verdict + f"; best run {b['run']} ({b['run_id']}, {b['source']})")
        # an error without a target (a measurement of the SE alone has no BFE) is not shown
        shown = {
            col: kl for col, kl in exp.error_tolerances.items() if math.isfinite(float(b[col]))
        }
        width = max((len(label) for _, label in shown.values()), default=20)
        for col, (key, label) in shown.items():
            v = b[col]
            mark = "ok" if v <= tol[key] else "MISSED"
            echo(
                f"  {label:<{width}} error {v * 100:6.2f} %   "
                f"tolerance {tol[key] * 100:g} %   {mark}"
            )
        echo(f"calibrated      {cal.workspace / 'calibrated.toml'}")
        band = cal.band
        for name, (lo, hi) in (band.bounds if band else {}).items():
            p = exp.space[name]
            echo(
                f"  {name:<28} {b[p.label]:.4g}  95 % band [{lo / p.display_factor:.4g}, "
                f"{hi / p.display_factor:.4g}] {p.display_unit or p.unit} (screening estimate)"
            )
        if band and band.not_identified:
            echo(
                "not pinned down by these targets (screening estimate; calib posterior decides): "
                + ", ".join(band.not_identified)
            )
    echo(f"history         {cal.workspace / 'history.csv'}")
    for note in cal.notes:
        echo(f"note: {note}")
    raise typer.Exit(cal.exit_code)


def posterior_cmd(
    experiment_dir: Annotated[
        Path,
        typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)"),
    ],
    workspace: WorkspaceOpt = None,
    steps: Annotated[int, typer.Option(metavar="N", help="sampler steps per walker")] = 10000,
    burn: Annotated[
        int, typer.Option(metavar="N", help="steps discarded at the start of each walker")
    ] = 2000,
    seed: Annotated[int, typer.Option(metavar="N", help="seed of the sampler")] = 0,
    budget: Annotated[
        bool,
        typer.Option(
            "--budget/--no-budget",
            help=(
                "sample again with the emulators, the target's and the runs' scatter each "
                "switched off, to say what limits each band (five more samplings)"
            ),
        ),
    ] = True,
) -> None:
    """The parameters' posterior from a finished calibration's runs.

    GP emulators of the runs, the replicate noise, and emcee.  Writes to WORKSPACE: posterior.csv
    (the samples), posterior.json, posterior_corner.png, posterior_predictive.png,
    posterior_profile.png (when a pair of parameters correlates), posterior_budget.png (what limits
    each band: the widths with the emulators', the target's and the runs' scatter each switched
    off), and rewrites the [uncertainty] table of calibrated.toml (when there is one) with the
    posterior's 90 % intervals.
    """

    exp = load_experiment(experiment_dir)
    if steps < 100 or not 0 <= burn < steps:
        raise CalibError(
            "give --steps of at least 100 and a --burn between 0 and --steps",
            field="--steps/--burn",
        )
    ws = workspace_of(workspace, exp.name)
    echo(f"calib posterior: {exp.name}, {len(exp.space)} parameters, workspace {ws}")
    result = posterior(exp, ws, steps=steps, burn=burn, seed=seed)
    widths = None
    if budget:
        echo("width budget    sampling with each source of width switched off ...")
        widths = width_budget(result, steps=steps, burn=burn, seed=seed)
    written = write_posterior(exp, ws, result, widths)
    echo(
        f"samples         {len(result.coded)} (acceptance {result.acceptance:.2f}, "
        f"autocorrelation {result.autocorr_steps:.0f} steps)"
    )
    echo(f"{'parameter':<28} {'median':>10} {'90 % interval':>25} {'of range':>9}")
    for r in result.summary.itertuples():
        flag = "" if r.identified else "  not identified"
        echo(
            f"  {r.parameter:<26} {r.median:>10.4g} [{r.low90:>10.4g}, {r.high90:>10.4g}] "
            f"{r.unit:<6} {r.width_of_range:>6.0%}{flag}"
        )
    pair = result.strongest_pair
    if pair is not None:
        echo(f"strongest pair  {pair[0]} and {pair[1]}: correlation {pair[2]:+.2f}")
    for r in result.predictive.itertuples():
        echo(
            f"  {r.observable:<20} target {r.target:.4g}, predictive {r.predictive_median:.4g} "
            f"[{r.predictive_low90:.4g}, {r.predictive_high90:.4g}], {r.within_tolerance:.0%} "
            f"within tolerance; scatter {r.noise_cv:.1%} (CV) from {r.noise_from}"
        )
    if widths is not None:
        echo_budget(widths)
    for note in result.notes:
        echo(f"note: {note}")
    echo("written         " + ", ".join(str(w) for w in written))


def echo_budget(budget: Budget) -> None:
    """The width budget's table, each parameter's verdict and the directions the tests see."""
    short = {
        "as is": "as is",
        "emulators exact": "emulators",
        "target exact": "target",
        "runs without scatter": "runs",
        "every source off": "all off",
        "linearised": "linearised",
    }
    echo(
        "what limits each band: its 90 % width (share of the range) as is, with the emulators "
        "exact, the target exact, the runs without scatter, every source off, and linearised:"
    )
    echo(f"  {'parameter':<26}" + "".join(f" {short[c]:>10}" for c in budget.widths.columns))
    for name, row in budget.widths.iterrows():
        echo(f"  {name:<26}" + "".join(f" {v:>10.0%}" for v in row))
    for name, verdict in budget.verdicts.items():
        echo(f"  {name}: {verdict}")
    echo(f"directions seen {budget.seen} of {len(budget.widths)} (linearised)")
    for d in budget.directions:
        echo(f"  {d['combination']}: {d['width_over_prior']:.2f} of the prior's spread")
    for note in budget.notes:
        echo(f"note: {note}")


def plan_cmd(
    experiment_dir: Annotated[
        Path,
        typer.Argument(metavar="EXPERIMENT", help="experiment directory (or its experiment.toml)"),
    ],
    workspace: WorkspaceOpt = None,
    trials: Annotated[
        int, typer.Option(metavar="N", help="the calibration's trials the widths are expected for")
    ] = 24,
    pinned: Annotated[
        float,
        typer.Option(
            metavar="W", help="a parameter is pinned below this 90 % width (of its range)"
        ),
    ] = 0.3,
    liggghts: LiggghtsOpt = None,
) -> None:
    """Which test pins which parameter, and at what cost: a linearised plan from the screening.

    From the workspace's Plackett-Burman study (calib run plackett-burman) and replicates
    (calib noise), per parameter and measurement: the largest sensitivity over the run-to-run
    scatter, the 90 % width a posterior from that measurement alone is expected to have after
    --trials trials, and from all together; the cost of a run of each; and the cheapest set of
    measurements that pins each parameter below --pinned, or none.  With a posterior in the
    workspace (calib posterior), its measured widths are printed beside the expected ones.
    """
    exp = load_experiment(experiment_dir)
    if trials < 1 or not 0 < pinned < 1:
        raise CalibError("give --trials of at least 1 and --pinned in (0, 1)", field="--trials")
    ws = workspace_of(workspace, exp.name)
    build = build_id(find_liggghts(liggghts))
    plan = make_plan(exp, ws, build, n_trials=trials, pinned=pinned)
    echo(f"calib plan: {exp.name}, {len(plan.measurements)} measurements, workspace {ws}")
    echo("cost of a run (median wall time of the screening's runs):")
    for m, c in plan.cost_s.items():
        echo(f"  {m:<12} {c:8.0f} s")
    echo("largest sensitivity over the run-to-run scatter (per half range, in scatters):")
    echo(f"  {'parameter':<26}" + "".join(f" {m:>10}" for m in plan.measurements))
    for name, row in plan.signal.iterrows():
        echo(f"  {name:<26}" + "".join(f" {v:>10.1f}" for v in row))
    echo(
        "global Sobol' indices over each term's emulator (first order / total: the share of its "
        "variance across the box a parameter explains alone / with the others):"
    )
    terms = [t for t in plan.terms if len(t.sobol_first)]
    width = max([len(f"{t.measurement}: {t.label}") for t in terms] + [10])
    echo(f"  {'term':<{width}}" + "".join(f" {n[:16]:>16}" for n in plan.names))
    for t in terms:
        pairs = zip(t.sobol_first, t.sobol_total, strict=True)
        shown = [f"{a:.2f} / {b:.2f}" if math.isfinite(a) else "below scatter" for a, b in pairs]
        cells = "".join(f" {c:>16}" for c in shown)
        echo(f"  {f'{t.measurement}: {t.label}':<{width}}{cells}")
    measured = measured_widths(ws)
    cols = list(plan.widths.columns)
    echo(
        f"expected 90 % width (share of the range) after {trials} trials, each measurement alone "
        "and all together" + ("; the posterior's measured width last" if measured else "") + ":"
    )
    head = "".join(f" {c[:10]:>10}" for c in cols) + (f" {'measured':>10}" if measured else "")
    echo(f"  {'parameter':<26}{head}")
    for name, row in plan.widths.iterrows():
        tail = f" {measured[name]:>10.0%}" if name in measured else ""
        echo(f"  {name:<26}" + "".join(f" {v:>10.0%}" for v in row) + tail)
    for name, best in plan.cheapest.items():
        if best is None:
            echo(
                f"  {name}: no set of these measurements pins it below {pinned:.0%} "
                f"(all together: {plan.widths.loc[name, 'all']:.0%})"
            )
        else:
            s, w = best
            cost = sum(plan.cost_s[m] for m in s)
            echo(f"  {name}: pinned by {' + '.join(s)} ({w:.0%}; {cost:.0f} s a trial)")
