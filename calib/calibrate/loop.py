"""``calib optimise``: from the first runs to a calibrated material (paper, section 2.2, and
beyond).

The strategy runs its first trials (``calib.calibrate.strategies``: the Plackett-Burman
screening, or a space-filling design); then, until a trial meets every target or the budget is
spent, the strategy proposes the next ``--jobs`` trials from the finished ones and they are run.
``--identify N`` adds N trials after the match where they shrink the posterior most.  The whole
state is in the workspace (``proposals.json`` and the run directories), so an interrupted
calibration resumes to the same history.  The end (``history.csv``, ``calibrated.toml``, the plots)
is ``calib.calibrate.outcome``'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from rich.console import Console

from ..config.experiment import Experiment
from ..errors import CalibError
from ..runner.backends import Backend, LocalBackend
from ..runner.batch import RunReport, run_specs
from ..runs.liggghts import build_id
from ..runs.workspace import Workspace, read_result
from ..study import artefacts
from ..study import trial as trials
from ..study.trial import Trial, TrialResult
from .outcome import Calibration, finish
from .posterior import posterior, shrinking_points
from .proposals import fill_points
from .state import PROPOSALS, Proposal, load_state
from .strategies import STRATEGIES

__all__ = ["PROPOSALS", "Calibration", "Loop", "max_runs_of", "optimise"]


def optimise(
    experiment: Experiment,
    workspace: Path,
    *,
    binary: str,
    jobs: int | None = None,
    max_runs: int | None = None,
    timeout_s: float | None = None,
    backend: Backend | None = None,
    progress: bool = True,
    console: Console | None = None,
    seed: int = 0,
    retry_failed: bool = False,
    identify: int = 0,
) -> Calibration:
    """Calibrate in ``workspace`` (resumed where it stopped).  ``retry_failed`` runs every failed
    run of the calibration once more before the loop goes on.  ``identify``: once a trial meets
    every target, that many more (beyond the budget), each where it shrinks the posterior most."""
    if identify < 0:
        raise CalibError(f"must be a non-negative integer, got {identify}", field="--identify")
    if not experiment.space.names:
        raise CalibError(
            "the experiment has no [parameters] to calibrate",
            path=experiment.path,
            field="parameters",
        )
    budget = max_runs_of(experiment, max_runs)
    with _backend(backend, jobs) as backend, Workspace(workspace) as ws:
        runner = Runner(
            ws,
            binary,
            backend,
            timeout_s or experiment.timeout_s,
            progress,
            console or Console(stderr=True),
        )
        loop = Loop(
            experiment,
            runner,
            seed=seed,
            budget=budget,
            identify=identify,
            retry_failed=retry_failed,
        )
        loop.screen()
        while loop.run_pending() and loop.propose():
            pass
        return finish(loop)


def max_runs_of(experiment: Experiment, override: int | None) -> int:
    """The run budget: ``--max-runs`` when given, else ``[calibration] max_runs``."""
    if override is None:
        return experiment.max_runs
    if isinstance(override, bool) or not isinstance(override, int) or override < 1:
        raise CalibError(f"must be a positive integer, got {override!r}", field="--max-runs")
    return override


@contextmanager
def _backend(backend: Backend | None, jobs: int | None):
    own = backend is None
    backend = backend or LocalBackend(jobs)
    try:
        yield backend
    finally:
        if own:
            backend.close()


@dataclass
class Runner:
    """How a calibration's trials run: in its workspace, on its backend, with progress."""

    ws: Workspace
    binary: str
    backend: Backend
    timeout_s: float
    progress: bool
    console: Console

    def run(self, specs: Sequence[dict], label: str, retry_failed: bool = False) -> RunReport:
        return run_specs(
            self.ws,
            specs,
            binary=self.binary,
            backend=self.backend,
            timeout_s=self.timeout_s,
            progress=self.progress,
            console=self.console,
            label=label,
            retry_failed=retry_failed,
        )


class Loop:
    """One calibration: its targets, state, first trials and proposals."""

    def __init__(
        self,
        experiment: Experiment,
        runner: Runner,
        *,
        seed: int,
        budget: int,
        identify: int,
        retry_failed: bool = False,
    ):
        self.experiment, self.runner, self.seed, self.budget = experiment, runner, seed, budget
        self.identify, self.retry_failed = identify, retry_failed
        self.build = build_id(runner.binary)
        self.root = runner.ws.root
        self.targets = trials.targets(experiment)
        if not self.targets:
            raise CalibError(
                "the experiment has no [measured] data to calibrate against",
                path=experiment.path,
                field="measured",
            )
        self.tol = dict(experiment.tolerances)
        self.state = load_state(self.root, experiment, self.targets, self.tol, seed)
        self.state.save()  # the fingerprint is kept from the first run on
        self.strategy = STRATEGIES[experiment.strategy]
        self.notes: list[str] = []
        self.retried = 0
        self.scatter = artefacts.replicate_scatter(experiment, self.root, self.targets)
        if self.scatter:
            self.notes.append(
                f"the surrogates' white noise is fixed at the run-to-run scatter of calib noise's "
                "replicates (noise.json: their CV at the target) for "
                f"{len(self.scatter)} response(s)"
            )
        self.design = pd.DataFrame()
        self.first: list[Trial] = []

    # --- running -------------------------------------------------------------------------------
    def run(self, batch: Sequence[Trial], label: str, retry_failed: bool = False) -> RunReport:
        report = self.runner.run([s for t in batch for s in t.specs], label, retry_failed)
        self.retried += report.retried
        return report

    def screen(self) -> None:
        """The strategy's first trials (``design.csv``), run or resumed; the failed runs of the
        proposals run once more with ``retry_failed``."""
        table = self.strategy.design(self.experiment)
        coded = table[artefacts.coded_columns(self.experiment)].to_numpy()
        first = [trials.trial_of(self.experiment, x, build=self.build) for x in coded]
        table.insert(1, "run_id", [t.id for t in first])
        artefacts.write_design(self.root, table)
        unique = list({t.id: t for t in first}.values())  # the budget counts distinct simulations
        if len(unique) > self.budget:
            raise CalibError(
                f"the budget ({self.budget} runs) is smaller than the screening design "
                f"({len(unique)} runs)",
                field="--max-runs",
            )
        kept = {t.id for t in self.strategy.screen(self, unique)}
        self.design = table[table["run_id"].isin(kept)].reset_index(drop=True)
        self.first = [t for t in first if t.id in kept]
        moved = [t for t in self.proposed() if t.stored_id not in (None, t.id)]
        if moved:
            self.notes.append(
                f"{len(moved)} proposed run(s) have a new run id (the deck or the LIGGGHTS build "
                "changed since they were proposed): they are run at their stored values"
            )
        if self.retry_failed:
            self.run(self.proposed(), "retry", retry_failed=True)
        if self.retried:
            self.notes.append(f"{self.retried} failed run(s) were run again (--retry-failed)")

    def run_pending(self) -> bool:
        """Run the proposed trials that have no result yet (proposed before an interruption, or
        just now); refuses to submit the same runs in a loop."""
        pending = [r.trial for r in self.results(self.trials()) if not r.done]
        if pending:
            self.run(pending, "calibration")
            still = [t.id for t in pending if not self.results([t])[0].done]
            if still:
                raise CalibError(
                    f"{len(still)} run(s) ended without a result ({', '.join(still[:3])}); "
                    "see their run directories",
                    path=self.runner.ws.runs,
                )
        return True

    # --- what has been done ----------------------------------------------------------------------
    def proposed(self) -> list[Trial]:
        space = self.experiment.space
        out = []
        for p in self.state.proposals:
            values = p.values or space.as_dict(space.to_physical(np.array(p.coded)[None, :])[0])
            out.append(
                Trial(
                    np.array(p.coded),
                    values,
                    tuple(trials.specs(self.experiment, values, build=self.build)),
                    f"iteration {p.iteration}",
                    p.iteration,
                    p.run_id,
                )
            )
        return out

    def trials(self) -> list[Trial]:
        """Every trial of the calibration in order, each once: the first ones, then the
        proposals."""
        return _unique([*self.first, *self.proposed()])

    def results(self, batch: Sequence[Trial]) -> list[TrialResult]:
        out = []
        for t in batch:
            results = [read_result(self.runner.ws.runs / rid) for rid in t.run_ids]
            done = None if any(r is None for r in results) else results
            out.append(
                TrialResult(t, done, trials.responses(self.experiment, done) if done else {})
            )
        return out

    def history(self, done: Sequence[TrialResult]) -> pd.DataFrame:
        """One row per finished trial: where it came from, its coded values, status, main
        responses, errors and score."""
        rows = []
        for order, r in enumerate(done, start=1):
            errs, score = trials.judge(self.experiment, r.responses, self.targets, self.tol)
            row = {
                "run": order,
                "run_id": r.trial.id,
                "source": r.trial.source,
                "iteration": r.trial.iteration,
            }
            row.update(
                dict(
                    zip(
                        artefacts.coded_columns(self.experiment),
                        map(float, r.trial.coded),
                        strict=True,
                    )
                )
            )
            row.update(
                {
                    "status": r.responses["status"],
                    "reason": r.responses["reason"],
                    **{k: r.responses[k] for k in self.experiment.main_responses},
                    **errs,
                    "score": score,
                    "meets_targets": score <= 1.0,
                }
            )
            rows.append(row)
        return pd.DataFrame(rows)

    def responses(self, done: Sequence[TrialResult]) -> pd.DataFrame:
        return artefacts.responses_table(self.experiment, [r.results for r in done])

    # --- proposing --------------------------------------------------------------------------------
    def propose(self) -> bool:
        """The next trials, saved to the state; False when the calibration is over (a match and its
        identification runs, the budget spent, or nothing new to propose)."""
        done = [r for r in self.results(self.trials()) if r.done]
        history = self.history(done)
        ok = history["status"].to_numpy() == "ok"
        met = bool((history["score"][ok] <= 1.0).any())
        identified = self.state.count("identify")
        n_unique = history["run_id"].nunique()
        if (met and identified >= self.identify) or (not met and n_unique >= self.budget):
            return False
        existing = np.array([r.trial.coded for r in done])
        n = min(self.runner.backend.jobs, self.budget - n_unique)
        probs = np.empty(0)
        if met:  # the runs --identify asks for go where they shrink the posterior
            kind, n = "identify", min(self.runner.backend.jobs, self.identify - identified)
            result = posterior(
                self.experiment, self.root, steps=2000, burn=500, seed=self.seed, history=history
            )
            points = shrinking_points(result, n, existing, self.state.rng)
            if not len(points):
                self.notes.append(
                    "no point left to shrink the posterior: the identification runs stop"
                )
                return False
        elif (
            ok.sum() < len(self.experiment.space) + 1
        ):  # too few finished runs to fit a model: fill the space
            kind = "fill"
            self.notes.append(
                f"only {int(ok.sum())} finished runs, too few to fit the model: "
                f"{n} space-filling run(s) added"
            )
            points = fill_points(n, existing, self.state.rng)
        else:
            Y = self.responses(done)[ok].reset_index(drop=True)
            points, kind, probs = self.strategy.propose(
                self, n, existing[ok], Y, history["score"][ok].to_numpy(), existing
            )
        known = {t.id for t in self.trials()}
        new = []
        for i, x in enumerate(points):
            t = trials.trial_of(self.experiment, x, build=self.build)
            new.append(
                Proposal(
                    self.state.iteration + 1,
                    kind,
                    t.id,
                    tuple(float(v) for v in x),
                    t.values,
                    float(probs[i]) if kind == "feasibility" and i < len(probs) else None,
                )
            )
        self.state.proposals.extend(new)
        self.state.save()
        if all(p.run_id in known for p in new):
            self.notes.append("the model proposes only points already run; stopping")
            return False
        return True


def _unique(batch: Sequence[Trial]) -> list[Trial]:
    seen: dict[str, Trial] = {}
    for t in batch:
        seen.setdefault(t.id, t)
    return list(seen.values())
