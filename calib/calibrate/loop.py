"""``calib optimise``: from the Plackett-Burman study to a calibrated material.

The loop (paper, section 2.2, and beyond it): the screening study first (run or resumed); the
first estimate by bounded least squares on the screening's linear model (the paper's step); then
repeatedly fit a response surface to every finished run (a Gaussian process per response: good
where the runs are, and it absorbs run-to-run scatter), propose the next parameter set(s) by
minimising its squared residuals to the measured targets in units of tolerance, run them, check
the tolerances.  The whole state is in the workspace: ``proposals.json`` lists the
proposed runs in order, and each run directory holds its result, so an interrupted calibration
continues the same history.

The ``feasibility`` strategy (``[calibration] strategy``) runs the screening in batches and stops
it once a run where the surrogates expect a match is likelier to meet the targets than the design's
next trials, then proposes where
P(a run meets every tolerance) is highest.  The ``space-filling`` strategy starts instead from a
Latin hypercube of k + 2 runs (no screening design, no linear first estimate) and then proposes as
the feasibility strategy does.  ``identify`` (``--identify N``) adds N runs after the
match where they shrink the posterior most.

Outputs: ``history.csv`` (one row per run in order), ``calibrated.toml`` (the best run's parameters
with the full material, ready for the dosing deck, an uncertainty band and the identifiability
report), ``calibration_curves.png``, ``calibration_bfe.png``, ``calibration_convergence.png``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console

from ..config.experiment import Experiment
from ..doe.designs import design_table, space_filling
from ..doe.response import LinearResponseModel
from ..errors import CalibError
from ..material.adhesion import bond_of
from ..material.catalogue import CATALOGUE
from ..material.timestep import Numerics
from ..rigs.presets import sphere_radius
from ..runner.backends.local import Backend, LocalBackend
from ..runner.batch import run_specs
from ..runs.liggghts import build_id
from ..runs.spec import normalise, run_id
from ..runs.workspace import Workspace, atomic_write_csv, atomic_write_text, read_result
from ..study import trial as trials
from ..study.screening import pb_design, specs_for
from .posterior import posterior, replicate_scatter_table, shrinking_points
from .proposals import (
    Residuals,
    Surrogate,
    fill_points,
    identifiability,
    meet_probability,
    propose,
    propose_feasible,
    propose_surrogate,
    trust_weights,
)

PROPOSALS = "proposals.json"
CONVERGED, BUDGET = 0, 3


@dataclass
class Calibration:
    workspace: Path
    history: pd.DataFrame
    converged: bool
    best: pd.Series | None
    tolerances: dict[str, float]
    notes: list[str] = field(default_factory=list)
    uncertainty: dict[str, tuple[float, float]] = field(default_factory=dict)
    poorly_determined: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return CONVERGED if self.converged else BUDGET


def tolerances_of(experiment: Experiment) -> dict[str, float]:
    """The tolerance of each error (fractions): the experiment's ``[targets]`` over the defaults
    (``load_experiment`` already merged them)."""
    return dict(experiment.tolerances)


def max_runs_of(experiment: Experiment, override: int | None) -> int:
    """The run budget: ``--max-runs`` when given, else ``[calibration] max_runs``."""
    if override is None:
        return experiment.max_runs
    if isinstance(override, bool) or not isinstance(override, int) or override < 1:
        raise CalibError(f"must be a positive integer, got {override!r}", field="--max-runs")
    return override


def optimise(experiment: Experiment, workspace: Path, *, binary: str, jobs: int | None = None,
             max_runs: int | None = None, timeout_s: float | None = None, backend: Backend | None = None,
             progress: bool = True, console: Console | None = None, seed: int = 0,
             retry_failed: bool = False, identify: int = 0) -> Calibration:
    """Calibrate in ``workspace`` (resumed where it stopped).  ``retry_failed`` runs every failed
    run of the calibration once more before the loop goes on.  ``identify``: once a run meets every
    target, that many more runs (beyond the budget), each where it shrinks the posterior most."""
    if identify < 0:
        raise CalibError(f"must be a non-negative integer, got {identify}", field="--identify")
    console = console or Console(stderr=True)
    targets = trials.targets(experiment)
    if not targets:
        raise CalibError("the experiment has no [measured] data to calibrate against", path=experiment.path, field="measured")
    tol = tolerances_of(experiment)
    budget = max_runs_of(experiment, max_runs)
    names = experiment.space.names
    if not names:
        raise CalibError("the experiment has no [parameters] to calibrate", path=experiment.path, field="parameters")
    build = build_id(binary)
    own_backend = backend is None
    backend = backend or LocalBackend(jobs)
    ws = Workspace(workspace)
    notes: list[str] = []
    timeout = timeout_s or experiment.timeout_s
    try:
        with ws:
            state = _load_state(ws.root, experiment, targets, tol, seed)
            state.save(ws.root)  # the fingerprint is kept from the first run on
            rng = state.rng
            k = len(names)
            scatter = replicate_scatter(experiment, ws.root, targets)
            if scatter:
                notes.append(f"the surrogates' white noise is fixed at the run-to-run scatter of calib noise's "
                             f"replicates (noise.json: their CV at the target) for {len(scatter)} response(s)")
            if experiment.strategy == "space-filling":  # inside the box, not on its corners (the
                # design is the experiment's alone, never the --jobs: a resumed loop finds its runs)
                table = design_table(experiment.space, space_filling(k, k + 2, experiment.seed))
            else:
                table = pb_design(experiment)
            pb_specs = specs_for(experiment, table, build)  # per row, its trial's runs
            table.insert(1, "run_id", [trials.trial_id(s) for s in pb_specs])
            atomic_write_csv(ws.root / "design.csv", table)
            # the screening runs (resumed when done); budget counts unique simulations
            pb_unique = list({trials.trial_id(s): s for s in pb_specs}.values())
            if len(pb_unique) > budget:
                raise CalibError(f"the budget ({budget} runs) is smaller than the screening design ({len(pb_unique)} runs)",
                                 field="--max-runs")
            def screen(unique: list[list[dict]]):
                return run_specs(ws, [s for specs in unique for s in specs], binary=binary, backend=backend, timeout_s=timeout,
                                 progress=progress, console=console, label="screening", retry_failed=retry_failed)

            if experiment.strategy == "feasibility":
                report, rows = _screen_until_feasible(ws, experiment, state, table, pb_unique, targets, tol, screen,
                                                      backend.jobs, seed, notes, scatter)
                kept = {trials.trial_id(s) for s in pb_unique[:rows]}
                keep = table["run_id"].isin(kept).to_numpy()
                table = table[keep].reset_index(drop=True)
                pb_specs = [s for s, k in zip(pb_specs, keep, strict=True) if k]
            else:
                report = screen(pb_unique)
            proposals = state.proposals
            entries = _entries(ws, experiment, table, pb_specs, proposals, build)
            moved = [e for e in entries if e.get("stored_run_id") not in (None, e["run_id"])]
            if moved:
                notes.append(f"{len(moved)} proposed run(s) have a new run id (the deck or the LIGGGHTS build "
                             "changed since they were proposed): they are run at their stored values")
            if retry_failed:
                again = run_specs(ws, [s for e in entries if e["source"] != "screening" for s in e["specs"]], binary=binary,
                                  backend=backend, timeout_s=timeout, progress=progress, console=console,
                                  label="retry", retry_failed=True)
                report.retried += again.retried
            if report.retried:
                notes.append(f"{report.retried} failed run(s) were run again (--retry-failed)")
            while True:
                entries = _entries(ws, experiment, table, pb_specs, proposals, build)
                done = [e for e in entries if e["results"] is not None]
                pending = [e for e in entries if e["results"] is None]
                if pending:  # proposed before an interruption: run them first
                    run_specs(ws, [s for e in pending for s in e["specs"]], binary=binary, backend=backend, timeout_s=timeout,
                              progress=progress, console=console, label="calibration")
                    still = [e["run_id"] for e in pending if _results(ws, e["specs"]) is None]
                    if still:  # never submit the same runs in a loop
                        raise CalibError(f"{len(still)} run(s) ended without a result ({', '.join(still[:3])}); "
                                         "see their run directories", path=ws.runs)
                    continue
                history = _history(experiment, done, targets, tol)
                ok = history[history["status"] == "ok"]
                met = bool((ok["score"] <= 1.0).any())
                identified = sum(p.get("kind") == "identify" for p in proposals)
                if met and identified >= identify:
                    break
                n_unique = history["run_id"].nunique()
                if not met and n_unique >= budget:
                    break
                existing = np.array([e["coded"] for e in done])
                n_new = min(backend.jobs, budget - n_unique)
                kind = "model"
                if met:
                    # a match is found: the runs --identify asks for go where they shrink the posterior
                    kind = "identify"
                    n_new = min(backend.jobs, identify - identified)
                    points = _shrinking(experiment, ws.root, history, n_new, existing, rng, seed)
                    if not len(points):
                        notes.append("no point left to shrink the posterior: the identification runs stop")
                        break
                elif len(ok) < len(names) + 1:
                    # failed screening runs leave too few to fit a model: fill the space first
                    kind = "fill"
                    notes.append(f"only {len(ok)} finished runs, too few to fit the model: "
                                 f"{n_new} space-filling run(s) added")
                    points = fill_points(n_new, existing, rng)
                else:
                    finished = history["status"].to_numpy() == "ok"
                    X = existing[finished]
                    Y = _responses(experiment, [e["results"] for e in done])[finished].reset_index(drop=True)
                    if experiment.strategy in ("feasibility", "space-filling"):
                        kind = "feasibility"
                        points, probs = _feasible_points(experiment, X, Y, ok["score"].to_numpy(), targets, tol,
                                                         n_new, existing, rng, seed, scatter)
                    else:
                        linear = LinearResponseModel().fit(X, Y)
                        residuals = Residuals.build(trials.residual_terms(experiment, targets, tol, linear.response_names_), linear)
                        scales = dict(zip(residuals.names, residuals.scale, strict=True))
                        used = {n: targets[n] for n in residuals.names}
                        points = np.empty((0, len(names)))
                        if not any(p.get("kind", "model") == "model" for p in proposals):
                            # the paper's step: first estimates from the screening's linear model ...
                            points = propose(linear, residuals, np.zeros(len(names)), 1.0, 1, existing, rng)
                        if len(points) < n_new:  # ... then (or with more jobs, as well) the surrogate's best guesses
                            surrogate = Surrogate(seed, noise=scatter).fit(X, Y.to_numpy(), list(Y.columns))
                            more = propose_surrogate(surrogate, used, scales, n_new - len(points),
                                                     np.vstack([existing, points]), rng)
                            points = np.vstack([points, more])
                iteration = 1 + max([p["iteration"] for p in proposals], default=0)
                known = {e["run_id"] for e in entries}
                new = []
                for i, x in enumerate(points):
                    values = experiment.space.as_dict(experiment.space.to_physical(x[None, :])[0])
                    specs = trials.specs(experiment, values, build=build)
                    new.append({"iteration": iteration, "kind": kind, "run_id": trials.trial_id(specs),
                                "coded": [float(v) for v in x], "values": values})
                    if kind == "feasibility" and i < len(probs):
                        new[-1]["p_meet"] = float(probs[i])
                proposals.extend(new)
                state.save(ws.root)
                if all(p["run_id"] in known for p in new):
                    notes.append("the model proposes only points already run; stopping")
                    break
            shrinking = sum(p.get("kind") == "identify" for p in proposals)
            if shrinking:
                notes.append(f"{shrinking} run(s) after the match were placed where they shrink the posterior "
                             "(--identify); calib posterior uses them")
            cal = _finish(experiment, ws.root, history, done, tol, targets, _run_noise(experiment, table, done), notes)
    finally:
        if own_backend:
            backend.close()
    return cal


def _shrinking(experiment: Experiment, root: Path, history: pd.DataFrame, n: int, existing: np.ndarray,
               rng: np.random.Generator, seed: int) -> np.ndarray:
    """The posterior of the runs so far (a short chain: its samples only say where the mass is) and
    the ``n`` points among them where a run removes the most emulator uncertainty."""

    result = posterior(experiment, root, steps=2000, burn=500, seed=seed, history=history)
    return shrinking_points(result, n, existing, rng)


def _verdict(experiment: Experiment, names: list[str], targets: dict, tol: dict):
    """Rows of predicted responses (columns ``names``) -> the loop's score of each (inf where an
    error cannot be computed: a response no model predicts never counts as met)."""
    others = dict.fromkeys(experiment.response_names, math.nan)

    def verdict(Y: np.ndarray) -> np.ndarray:
        out = np.empty(len(Y))
        for i, y in enumerate(Y):
            errs = trials.errors(experiment, {**others, **dict(zip(names, y, strict=True))}, targets)
            out[i] = math.inf if any(math.isnan(v) for v in errs.values()) else trials.score(experiment, errs, tol)
        return out

    return verdict


def replicate_scatter(experiment: Experiment, workspace: Path, targets: dict | None = None) -> dict[str, float]:
    """Each response's run-to-run standard deviation (its units) from the replicates ``calib noise``
    left in the workspace ({} without them): their coefficient of variation times the target's
    value (times their mean where there is no target).  Fitted to six to a dozen runs, a
    surrogate's white noise runs to its lower bound (BFE 0.002 mJ on the strategy benchmark's twin
    13/3, whose replicates scatter by 10-25 %), and P(meet) then trusts one lucky run.  The CV, not
    the standard deviation, goes from the replicates' point to the target's: the BFE spans 1-6 mJ
    over the quickstart's box, and the posterior's likelihood takes the same CVs on logarithms."""

    names = set(experiment.response_names)
    out = {}
    for n, (mean, sd) in replicate_scatter_table(workspace).items():
        at = abs(float((targets or {}).get(n, mean)))
        if n in names and sd > 0 and math.isfinite(at) and at > 0:
            out[n] = sd / abs(mean) * at
    return out


def _probability(experiment: Experiment, X: np.ndarray, Y: pd.DataFrame, targets: dict, tol: dict, seed: int,
                 noise: dict | None = None):
    """The surrogates of the finished runs (white noise ``noise`` where measured), and P(meet) over
    coded points (None: no response modelled)."""
    surrogate = Surrogate(seed, noise=noise).fit(X, Y.to_numpy(), list(Y.columns))
    names = [n for n in Y.columns if n in surrogate.models_]
    if not names:
        return surrogate, None
    verdict = _verdict(experiment, names, targets, tol)
    return surrogate, lambda P: meet_probability(surrogate, names, verdict, P, seed=seed)


def _feasible_points(experiment: Experiment, X: np.ndarray, Y: pd.DataFrame, scores: np.ndarray, targets: dict,
                     tol: dict, n: int, existing: np.ndarray, rng: np.random.Generator,
                     seed: int, noise: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points where a run most likely meets every target (and their P); where no candidate has
    a chance, the surrogates' least-residual points (the paper strategy's iterations) instead."""
    surrogate, prob = _probability(experiment, X, Y, targets, tol, seed, noise)
    best = X[np.argsort(scores)[:4]]
    points, probs = (propose_feasible(prob, n, existing, best, rng) if prob is not None
                     else (np.empty((0, X.shape[1])), np.empty(0)))
    if len(points) < n:
        linear = LinearResponseModel().fit(X, Y)
        residuals = Residuals.build(trials.residual_terms(experiment, targets, tol, linear.response_names_), linear)
        more = propose_surrogate(surrogate, {r: targets[r] for r in residuals.names},
                                 dict(zip(residuals.names, residuals.scale, strict=True)), n - len(points),
                                 np.vstack([existing, points]), rng)
        points = np.vstack([points, more])
    return points, probs


def _screen_until_feasible(ws: Workspace, experiment: Experiment, state: LoopState, table: pd.DataFrame,
                           pb_unique: list[list[dict]], targets: dict, tol: dict, screen, jobs: int, seed: int,
                           notes: list[str], noise: dict | None = None):
    """The feasibility strategy's screening: the design's trials in order, ``jobs`` at a time after a
    first k + 2, until one meets every target, the design is done, or a run where the surrogates of
    the runs so far put their likeliest match is likelier to meet every target than any trial the
    design has left (its P(meet) is higher than theirs: the design's trials sit at the box's
    corners, where the target seldom is).  Returns the last runner report and how many trials were
    run."""
    k = len(experiment.space)
    total = len(pb_unique)
    rows = state.screening_rows or min(total, jobs * math.ceil((k + 2) / jobs))
    coded_of = {rid: table.loc[table["run_id"] == rid, [f"coded_{n}" for n in experiment.space.names]].to_numpy()[0]
                for rid in table["run_id"]}
    while True:
        report = screen(pb_unique[:rows])
        if state.screening_rows != rows:
            state.screening_rows = rows
            state.save(ws.root)
        if state.screening_stopped:
            notes.append(f"the screening stopped after {rows} of its {total} trials: a run where the model "
                         "expects a match was likelier to meet the targets than the design's trials left")
            return report, rows
        if rows >= total:
            return report, rows
        done = [{"run_id": trials.trial_id(s), "results": _results(ws, s)} for s in pb_unique[:rows]]
        history = _history(experiment, [{**e, "source": "screening", "iteration": 0,
                                         "coded": coded_of[e["run_id"]]} for e in done], targets, tol)
        ok = history[history["status"] == "ok"]
        if (ok["score"] <= 1.0).any():
            return report, rows
        if len(ok) >= k + 2:
            X = np.array([coded_of[r] for r in ok["run_id"]])
            Y = _responses(experiment, [e["results"] for e in done if e["run_id"] in set(ok["run_id"])])
            _, prob = _probability(experiment, X, Y.reset_index(drop=True), targets, tol, seed, noise)
            if prob is not None:
                _, p = propose_feasible(prob, 1, np.array([coded_of[e["run_id"]] for e in done]),
                                        X[np.argsort(ok["score"].to_numpy())[:4]], state.rng)
                rest = np.array([coded_of[trials.trial_id(s)] for s in pb_unique[rows:]])
                design = float(np.max(prob(rest)))
                if len(p) and p[0] > design:
                    state.screening_stopped = True
                    state.save(ws.root)
                    notes.append(f"the screening stopped after {rows} of its {total} trials: the model's likeliest "
                                 f"point meets every target with P = {p[0]:.2f}, the likeliest of the "
                                 f"{total - rows} trials left with P = {design:.2f}")
                    return report, rows
        rows = min(total, rows + jobs)


def fingerprint(experiment: Experiment, targets: dict, tol: dict, seed: int) -> dict:
    """What a calibration's history means: the space, the targets, the tolerances, the fixed
    material and the deck settings.  A resumed calibration whose experiment changed any of these
    would reinterpret its history, so it stops instead."""
    return normalise({
        "parameters": {p.name: {"low": p.low, "high": p.high, "scale": p.scale} for p in experiment.space},
        "targets": dict(targets),
        "tolerances": dict(tol),
        "material": {"model": experiment.material_model, **experiment.fixed},
        "preset": experiment.preset,
        "seed": experiment.seed,
        **trials.fingerprint(experiment),
        "loop_seed": seed,
        # only when set: a history written before [numerics] existed keeps its fingerprint
        **({"numerics": experiment.numerics.as_dict()} if experiment.numerics != Numerics() else {}),
        **({"strategy": experiment.strategy} if experiment.strategy != "paper" else {}),
    })


def _differences(old: Any, new: Any, where: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            sub = f"{where}.{k}" if where else str(k)
            if k not in old or k not in new:
                out.append(sub)
            else:
                out += _differences(old[k], new[k], sub)
        return out
    return [] if old == new else [where]


@dataclass
class LoopState:
    """``proposals.json``: the experiment's fingerprint, the proposals in order (run id, coded and
    SI values) and the proposal generator's random state, so a resumed loop draws what an
    uninterrupted one would have."""

    fingerprint: dict
    proposals: list[dict]
    rng: np.random.Generator
    #: the feasibility strategy's screening: how many of the design's trials it has asked for, and
    #: whether it stopped there (None: the whole design, the paper's strategy)
    screening_rows: int | None = None
    screening_stopped: bool = False

    def save(self, root: Path) -> None:
        data = {"format": 2, "experiment": self.fingerprint, "rng_state": self.rng.bit_generator.state,
                "proposals": self.proposals}
        if self.screening_rows is not None:
            data["screening"] = {"rows": self.screening_rows, "stopped": self.screening_stopped}
        atomic_write_text(Path(root) / PROPOSALS, json.dumps(data, indent=1) + "\n")


def _load_state(root: Path, experiment: Experiment, targets: dict, tol: dict, seed: int) -> LoopState:
    fp = fingerprint(experiment, targets, tol, seed)
    rng = np.random.default_rng(seed)
    path = root / PROPOSALS
    if not path.is_file():
        return LoopState(fp, [], rng)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        raise CalibError("corrupt calibration state; delete it to restart the iterations", path=path) from None
    if isinstance(data, list):  # format 1 (before run ids meant physics): proposals only
        return LoopState(fp, data, rng)
    if not isinstance(data, dict) or not isinstance(data.get("proposals"), list):
        raise CalibError("corrupt calibration state; delete it to restart the iterations", path=path)
    # nothing is interpreted before the first proposal: a fix to the experiment during screening is fine
    changed = _differences(data.get("experiment", {}), fp) if data["proposals"] else []
    if changed:
        shown = ", ".join(changed[:4]) + (f" and {len(changed) - 4} more" if len(changed) > 4 else "")
        raise CalibError(f"the experiment changed since this calibration started ({shown}); calibrate it in a "
                         "new --workspace, or delete proposals.json to restart the iterations here",
                         path=path, field="experiment")
    if data.get("rng_state"):
        rng.bit_generator.state = data["rng_state"]
    screening = data.get("screening") or {}
    return LoopState(fp, data["proposals"], rng, screening.get("rows"), bool(screening.get("stopped", False)))


def _responses(experiment: Experiment, results: list[dict | None]) -> pd.DataFrame:
    """The modelled responses of these runs, one row each (NaN where a run failed or is missing)."""
    rows = [trials.responses(experiment, r) for r in results]
    return pd.DataFrame(rows)[experiment.response_names].astype(float)


def _run_noise(experiment: Experiment, table: pd.DataFrame, done: list[dict]) -> dict[str, float]:
    """Run-to-run noise (response units) of each response, from the screening model's dummy columns:
    the standard error of an effect is 2 sigma / sqrt(n)."""
    names = experiment.space.names
    by_id = {e["run_id"]: e["results"] for e in done if e["source"] == "screening"}
    Y = _responses(experiment, [by_id.get(rid) for rid in table["run_id"]])
    X = table[[f"coded_{n}" for n in names]].to_numpy()
    D = table[[c for c in table.columns if c.startswith("coded_dummy_")]].to_numpy()
    if D.shape[1] == 0:
        return {}
    try:
        model = LinearResponseModel().fit(X, Y, dummies=D)
    except CalibError:
        return {}
    return {n: float(s) * math.sqrt(int(k)) / 2 for n, s, k in zip(model.response_names_, model.noise_, model.n_used_, strict=True)}


def _results(ws: Workspace, specs: list[dict]) -> list[dict] | None:
    """A trial's runs' results, or None while one of them has none."""
    results = [read_result(ws.runs / run_id(s)) for s in specs]
    return None if any(r is None for r in results) else results


def _entries(ws: Workspace, experiment: Experiment, table: pd.DataFrame, pb_specs: list[list[dict]], proposals: list[dict],
             build: str) -> list[dict]:
    """Every run of the calibration in order: the screening design's rows, then the proposals."""
    names = experiment.space.names
    out, seen = [], set()
    coded = table[[f"coded_{n}" for n in names]].to_numpy()
    for i, specs in enumerate(pb_specs):
        rid = trials.trial_id(specs)
        if rid in seen:
            continue
        seen.add(rid)
        out.append({"source": "screening", "iteration": 0, "run_id": rid, "specs": specs, "coded": coded[i],
                    "results": _results(ws, specs)})
    for p in proposals:
        x = np.array(p["coded"])
        values = p.get("values") or experiment.space.as_dict(experiment.space.to_physical(x[None, :])[0])
        specs = trials.specs(experiment, values, build=build)
        rid = trials.trial_id(specs)
        if rid in seen:
            continue
        seen.add(rid)
        out.append({"source": f"iteration {p['iteration']}", "iteration": p["iteration"], "run_id": rid,
                    "stored_run_id": p.get("run_id"), "specs": specs, "coded": x, "results": _results(ws, specs)})
    return out


def _history(experiment: Experiment, done: list[dict], targets: dict, tol: dict) -> pd.DataFrame:
    names = experiment.space.names
    rows = []
    for order, e in enumerate(done, start=1):
        r = trials.responses(experiment, e["results"])
        errs, s = trials.judge(experiment, r, targets, tol)
        row = {"run": order, "run_id": e["run_id"], "source": e["source"], "iteration": e["iteration"]}
        row.update({f"coded_{n}": float(v) for n, v in zip(names, e["coded"], strict=True)})
        row.update({"status": r["status"], "reason": r["reason"], **{k: r[k] for k in experiment.main_responses},
                    **errs, "score": s, "meets_targets": s <= 1.0})
        rows.append(row)
    return pd.DataFrame(rows)


def _finish(experiment: Experiment, root: Path, history: pd.DataFrame, done: list[dict], tol: dict,
            targets: dict, noise: dict | None, notes: list[str]) -> Calibration:
    space = experiment.space
    coded = history[[f"coded_{n}" for n in space.names]].to_numpy()
    physical = space.to_physical(coded)
    for j, p in enumerate(space):
        history.insert(4 + len(space) + j, p.label, physical[:, j] / p.display_factor)
    atomic_write_csv(root / "history.csv", history)
    ok = history[history["status"] == "ok"]
    converged = bool((ok["score"] <= 1.0).any())
    best = ok.loc[ok["score"].idxmin()] if len(ok) else None
    cal = Calibration(root, history, converged, best, tol, notes)
    if best is None:
        notes.append("no run finished: nothing to calibrate")
        return cal
    # noise floor against the tolerances: say when a tolerance is below the run-to-run noise
    if noise:
        for resp, (key, name) in experiment.relative_tolerances.items():
            if resp in noise and resp in targets and math.isfinite(noise[resp]):
                rel = noise[resp] / abs(targets[resp])
                if rel > tol[key]:
                    notes.append(f"the scatter of the {name} that the screening model cannot explain (~{rel * 100:.0f} % "
                                 f"of the target, from the design's dummy columns: run-to-run noise plus curvature) is "
                                 f"above its tolerance ({tol[key] * 100:g} %): a match within it may be chance; "
                                 "use a larger preset, or loosen [targets] if that is all the preset resolves")
    # uncertainty band and identifiability from a model weighted around the best run
    ok_mask = history["status"].to_numpy() == "ok"
    X = coded[ok_mask]
    Y = _responses(experiment, [e["results"] for e in done])[ok_mask].reset_index(drop=True)
    x_best = coded[int(best["run"]) - 1]
    unc: dict[str, tuple[float, float]] = {}
    poor: list[str] = []
    try:
        model = LinearResponseModel().fit(X, Y, sample_weight=trust_weights(X, x_best, 0.5))
        res = Residuals.build(trials.residual_terms(experiment, targets, tol, model.response_names_), model)
        sigma = np.array([noise.get(n, math.nan) if noise else math.nan for n in res.names])
        sigma = np.where(np.isfinite(sigma), sigma, res.scale)
        ident = identifiability(model, res, space.names, sigma)
        poor = ident.poorly_determined
        for p, x, s in zip(space, x_best, ident.std_coded, strict=True):
            lo = p.to_physical(max(-1.0, x - 1.96 * s))
            hi = p.to_physical(min(1.0, x + 1.96 * s))
            unc[p.name] = (float(lo), float(hi))
        rows = [{"parameter": n, "std_coded": float(s), "band95_low": unc[n][0] / space[n].display_factor,
                 "band95_high": unc[n][1] / space[n].display_factor, "pinned_down": n not in poor}
                for n, s in zip(space.names, ident.std_coded, strict=True)]
        atomic_write_csv(root / "identifiability.csv", pd.DataFrame(rows))
    except CalibError as exc:
        notes.append(f"no uncertainty band: {exc.detail}")
    cal.uncertainty, cal.poorly_determined = unc, poor
    best_entry = next(e for e in done if e["run_id"] == best["run_id"])
    best_row = trials.responses(experiment, best_entry["results"])
    best_dirs = [root / "runs" / run_id(s) for s in best_entry["specs"]]
    _write_calibrated(root / "calibrated.toml", experiment, best, best_row, best_dirs, converged, unc, poor, tol)
    _plots(root, history, best_dirs, experiment, targets, tol)
    return cal


def calibrated_values(experiment: Experiment, spec: dict) -> dict[str, float]:
    """The calibrated parameters' values (SI) of a run: read from its material, and a stress Bond
    number recovered from the SI value it set at the run's particle size."""
    out = {}
    for p in experiment.space:
        if CATALOGUE[p.name].sets is None:
            out[p.name] = float(spec["material"][p.name])
        else:
            radius = sphere_radius(spec["preset"])
            out[p.name] = bond_of(p.name, spec["material"], spec["contact_model"], radius)
    return out


def _write_calibrated(path: Path, experiment: Experiment, best: pd.Series, result: dict, run_dirs: list[Path],
                      converged: bool, unc: dict, poor: list[str], tol: dict) -> None:
    """``calibrated.toml`` (tomlkit): floats exactly; an error without a target is a comment, not nan."""
    import tomlkit

    spec = json.loads((run_dirs[0] / "spec.json").read_text())  # every run of the trial has its material
    doc = tomlkit.document()
    doc.add(tomlkit.comment("calibrated by calib optimise: the best run of the calibration and its full material"))
    doc.add(tomlkit.comment(f"experiment {experiment.path}"))
    doc.add("contact_model", str(spec["contact_model"]))
    doc.add("run_id", str(best["run_id"]))
    if "measurements" in experiment.raw:
        doc.add("run_ids", [str(d.name) for d in run_dirs])  # one per measurement
    doc.add("converged", bool(converged))
    doc.add("preset", str(spec["preset"]))
    doc.add(tomlkit.nl())
    values = calibrated_values(experiment, spec)
    bonds = {CATALOGUE[name].sets: name for name in values if CATALOGUE[name].sets}
    material = tomlkit.table().comment(
        "SI units (see the README), every property of the contact model; a calibrated stress Bond "
        "number stands for the SI property it sets, so that the material scales with the particle size")
    for k, v in sorted(spec["material"].items()):
        if k in bonds:
            material.add(bonds[k], float(values[bonds[k]]))
        elif not (k.endswith("_wall") and k[:-5] in bonds and v == spec["material"][k[:-5]]):
            material.add(k, float(v))  # (a wall twin that followed a Bond number's target follows it again)
    parameters = tomlkit.table().comment("the calibrated parameters, in the experiment's units")
    for p in experiment.space:
        value = tomlkit.item(float(values[p.name]) / p.display_factor)
        parameters.add(p.name, value.comment(p.display_unit or p.unit))
    uncertainty = tomlkit.table().comment(
        "95 % band of each parameter from the local response model [low, high], experiment's units")
    for p in experiment.space:
        if p.name in unc:
            lo, hi = unc[p.name]
            uncertainty.add(p.name, [float(lo) / p.display_factor, float(hi) / p.display_factor])
    identifiability = tomlkit.table()
    identifiability.add("not_pinned_down", [str(n) for n in poor])
    fit = tomlkit.table().comment("errors of the best run against the measured targets, and the tolerances")
    for k in experiment.error_tolerances:
        v = float(best[k])
        if math.isfinite(v):
            fit.add(k, v)
        else:
            fit.add(tomlkit.comment(f"{k}: no target"))
    for k, v in tol.items():
        fit.add(f"tolerance_{k}", float(v))
    for k in experiment.main_responses:
        fit.add(k, float(result[k]))
    numerics = tomlkit.table().comment("the solver settings the runs used (calib dosing run uses them too)")
    for k, v in Numerics.of(spec.get("numerics")).as_dict().items():
        numerics.add(k, v)
    for name, table in (("material", material), ("parameters", parameters), ("numerics", numerics),
                        ("uncertainty", uncertainty), ("identifiability", identifiability), ("fit", fit)):
        doc.add(name, table)
    atomic_write_text(path, tomlkit.dumps(doc))


def _plots(root: Path, history: pd.DataFrame, best_dirs: list[Path], experiment: Experiment,
           targets: dict, tol: dict) -> None:
    from matplotlib.figure import Figure

    trials.plot_calibration(experiment, root, history, best_dirs, targets, tol)
    # convergence of each error
    fig = Figure(figsize=(6, 3.5), dpi=120)
    ax = fig.subplots()
    for col, (key, label) in experiment.error_tolerances.items():
        line, = ax.semilogy(history["run"], history[col].clip(lower=1e-4), "o-", label=label)
        ax.axhline(tol[key], color=line.get_color(), ls="--", lw=0.8)
    ax.set_xlabel("run")
    ax.set_ylabel("error (fraction; dashed: tolerance)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(root / "calibration_convergence.png")
