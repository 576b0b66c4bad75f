"""The Plackett-Burman sensitivity study (paper, section 2.2): design -> runs -> model -> estimate.

Files in the workspace (all CSV columns carry their units):

``design.csv``       one row per trial: coded and physical values, its id (its run id with one
                     measurement)
``runs/<id>/``       one run each (spec.json first, result.json last)
``responses.csv``    per run: status, reason and the rig's responses (FT4: BFE, bulk density, torque
                     at fractions of the traverse)
``effects.csv``      per response, the parameters ranked by |effect| (coded units, -1 -> +1)
``effects.png``      Pareto chart of the effects; ``main_effects.png`` the main-effects plot
``estimate.toml``    first estimates of the parameters (bounded least squares on the model)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from rich.console import Console

from ..config.experiment import Experiment
from ..doe.designs import design_table, dummies_from_table, plackett_burman
from ..doe.estimate import Estimate, first_estimate, write_estimate_toml
from ..doe.response import LinearResponseModel, ranking
from ..errors import CalibError
from ..report.effects import plot_effects_pareto, plot_main_effects
from ..rigs import get_rig
from ..runner.backends.local import Backend
from ..runner.batch import RunReport
from ..runs.liggghts import build_id, find_liggghts
from ..runs.spec import run_id
from ..runs.workspace import Workspace, atomic_write_csv
from . import artefacts
from . import trial as trials


@dataclass
class StudyResult:
    workspace: Path
    design: pd.DataFrame
    responses: pd.DataFrame | None = None
    report: RunReport | None = None
    model: LinearResponseModel | None = None
    effects: pd.DataFrame | None = None
    estimate: Estimate | None = None
    notes: list[str] = field(default_factory=list)


def pb_design(
    experiment: Experiment, *, smallest: bool | None = None, seed: int | None = None
) -> pd.DataFrame:
    if len(experiment.space) == 0:
        raise CalibError(
            "the experiment has no [parameters] to screen", path=experiment.path, field="parameters"
        )
    smallest = experiment.smallest_design if smallest is None else smallest
    design = plackett_burman(
        len(experiment.space), smallest=smallest, seed=experiment.seed if seed is None else seed
    )
    return design_table(experiment.space, design)


def specs_for(
    experiment: Experiment,
    table: pd.DataFrame,
    build: str,
    preset: str | None = None,
    template_dir: Path | None = None,
) -> list[list[dict]]:
    """Per design row, the specs of its trial's runs (one per measurement)."""
    coded = table[artefacts.coded_columns(experiment)].to_numpy()
    physical = experiment.space.to_physical(coded)
    return [
        trials.specs(
            experiment,
            experiment.space.as_dict(row),
            build=build,
            preset=preset,
            template_dir=template_dir,
        )
        for row in physical
    ]


def run_plackett_burman(
    experiment: Experiment,
    workspace: Path,
    *,
    binary: str | None,
    backend: Backend | None = None,
    timeout_s: float | None = None,
    mpi: int = 1,
    dry_run: bool = False,
    preset: str | None = None,
    template_dir: Path | None = None,
    progress: bool = True,
    console: Console | None = None,
    retry_failed: bool = False,
) -> StudyResult:
    """The screening study in ``workspace``; ``binary`` may be None for a dry run only (the run ids
    then name the build of the LIGGGHTS found on PATH, or an unknown build when there is none)."""
    console = console or Console(stderr=True)
    ws = Workspace(workspace)
    with ws:
        table = pb_design(experiment)
        specs = specs_for(experiment, table, _build(binary), preset, template_dir)
        table.insert(1, "run_id", [trials.trial_id(s) for s in specs])
        artefacts.write_design(ws.root, table)
        study = StudyResult(ws.root, table)
        if dry_run:
            decks = {run_id(s): s for t in specs for s in t}
            for spec in decks.values():
                rig = get_rig(spec["deck"])
                rig.write(ws.prepare(spec), rig.plan_from_spec(spec), template_dir)
            study.notes.append(f"dry run: wrote design.csv and {len(decks)} rendered decks")
            return study
        assert binary is not None
        report, results = trials.run_trials(
            ws,
            specs,
            binary=binary,
            backend=backend,
            timeout_s=timeout_s or experiment.timeout_s,
            mpi=mpi,
            progress=progress,
            console=console,
            label="Plackett-Burman",
            retry_failed=retry_failed,
        )
        if report.retried:
            study.notes.append(f"{report.retried} failed run(s) were run again (--retry-failed)")
        study.report = report
        rows = []
        for (_, design_row), result in zip(table.iterrows(), results, strict=True):
            rows.append(
                {
                    "run": int(design_row["run"]),
                    "run_id": design_row["run_id"],
                    **trials.responses(experiment, result),
                }
            )
        responses = pd.DataFrame(rows)
        atomic_write_csv(ws.root / "responses.csv", responses)
        study.responses = responses
        analyse(experiment, study, preset)
        return study


def _build(binary: str | None) -> str:
    if binary is not None:
        return build_id(binary)
    try:
        return build_id(find_liggghts())
    except CalibError:
        return "unknown (no LIGGGHTS found)"


def analyse(experiment: Experiment, study: StudyResult, preset: str | None = None) -> None:
    """Fit the model to the finished runs, rank, plot, estimate (writes into the workspace)."""
    table, responses, root = study.design, study.responses, study.workspace
    names = experiment.space.names
    ok = responses["status"] == "ok"
    n_ok, n = int(ok.sum()), len(responses)
    if n_ok < n:
        study.notes.append(
            f"{n - n_ok} of the {n} design rows have a failed run; the model is fitted to the "
            f"{n_ok} others"
        )
    X = table[artefacts.coded_columns(experiment)]
    D = dummies_from_table(table)
    D = D if D.shape[1] else None
    Y = responses[experiment.response_names].astype(float)
    model = LinearResponseModel()
    try:
        model.fit(X, Y, dummies=D)
    except CalibError as exc:
        study.notes.append(f"no response model: {exc.detail}")
        return
    study.model = model
    effects = ranking(model)
    study.effects = effects
    atomic_write_csv(root / "effects.csv", effects)
    shown = experiment.plotted_responses
    plot_effects_pareto(effects, root / "effects.png", responses=list(shown))
    plot_main_effects(
        X[ok.to_numpy()], Y[ok.to_numpy()][list(shown)], names, root / "main_effects.png"
    )
    targets = trials.targets(experiment, preset)
    if not targets:
        study.notes.append("no measured data in the experiment: no first estimate")
        return
    est = first_estimate(model, experiment.space, targets)
    study.estimate = est
    write_estimate_toml(root / "estimate.toml", est, experiment.space)
