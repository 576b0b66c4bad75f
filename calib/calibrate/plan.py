"""``calib plan``: which test pins which parameter, and at what cost, from the screening runs.

Before paying for a calibration against several tests, a linearised (Fisher) analysis of the
screening study says what each test can tell.  For every measurement of the experiment, from the
12-row Plackett-Burman runs in the workspace (``calib run plackett-burman``):

* its **terms**: a lone observable's logarithm, or a curve's (points sharing one tolerance) as
  the principal components of its points' logarithms that carry 99 % of their variance over the
  runs, as the posterior counts them (``calibrate.posterior.Curve``);
* each term's **sensitivity** to each coded parameter: the first-order model's coefficient (per
  coded unit, half the Plackett-Burman main effect);
* each term's **run-to-run scatter**: the replicates' (``noise.json`` of ``calib noise`` in the
  workspace), else the screening's own, from the dummy columns (an effect's standard error e is
  2 sigma / sqrt(N) for N runs, so sigma = e sqrt(N) / 2);
* the target's own uncertainty: ``[measured.uncertainty]``, else that scatter for a twin target,
  else the rig's default (``study.trial.target_uncertainty``);
* the **cost** of one run: the median wall time of the measurement's screening runs;
* each term's **global Sobol' indices** (SALib) over its emulator, a GP of the screening runs
  (``surrogate``): the share of the term's variance across the whole box that each
  parameter explains alone (first order) and with the others (total).  The linear analysis
  below assumes the effects are straight; the indices say where they are not (a total index
  well above the first order: an interaction).  A term whose emulated mean varies less across
  the box than a fit of n runs errs (the scatter times sqrt(p / n), p = k + 1) has none: it is
  noise fitted.

The expected posterior: the information of a set of measurements is the sum over their terms of
``c c^T / (sigma^2 (1 + p / n) + u^2)``, c the sensitivities, u the target's uncertainty, and
``sigma^2 p / n`` the variance a linear emulator's prediction keeps after n trials of p = k + 1
coefficients; with the uniform prior's precision (3 per coded unit) added, each parameter's 90 %
width is 1.645 sqrt of its diagonal of the inverse, as a fraction of its range.  For each
parameter, the cheapest set of measurements (by the cost of a trial) whose expected width is below
``pinned``, or none.  It is linear: a parameter whose effect is not linear across the box (a
threshold, a saturation) may do better or worse than it says.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..config.experiment import Experiment
from ..doe.designs import dummies_from_table
from ..doe.response import LinearResponseModel
from ..errors import CalibError
from ..runs.workspace import Workspace, read_result
from ..study import artefacts
from ..study import trial as trials
from ..study.screening import pb_design, specs_for
from .surrogate import fit_emulator, sobol_indices

#: a curve keeps the fewest principal components that carry this share of its variance
CURVE_VARIANCE = 0.99
#: the uniform prior's precision on [-1, 1]
PRIOR_PRECISION = 3.0
#: the seed of the Sobol' sampling (a plan is reproducible)
SOBOL_SEED = 0
Z90 = 1.6449


@dataclass
class Term:
    measurement: str
    label: str
    sensitivity: np.ndarray  # per coded parameter, log units
    scatter: float  # one run's, log units
    scatter_from: str
    target: float  # the target's own uncertainty, log units
    #: per coded parameter, global Sobol' indices over the term's emulator (a GP of the screening
    #: runs): first order and total; NaN when the emulator's mean varies over the box less than a
    #: fit of the runs errs (``scatter`` sqrt(p / n))
    sobol_first: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sobol_total: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass
class Plan:
    names: list[str]
    measurements: list[str]
    terms: list[Term]
    cost_s: dict[str, float]  # one run's wall time per measurement
    trials: int
    pinned: float
    #: per measurement alone, and for all together: each parameter's expected 90 % width
    widths: pd.DataFrame = field(default_factory=pd.DataFrame)
    #: per parameter and measurement: the largest sensitivity over the scatter (max |c| / sigma)
    signal: pd.DataFrame = field(default_factory=pd.DataFrame)
    #: per parameter: the cheapest set of measurements that pins it, and that set's width
    cheapest: dict[str, tuple[tuple[str, ...], float] | None] = field(default_factory=dict)

    def information(self, measurements, n_trials: int | None = None) -> np.ndarray:
        """The summed information of ``measurements``' terms after ``n_trials`` (0: the limit of
        many trials, an exact emulator)."""
        n = self.trials if n_trials is None else n_trials
        p = len(self.names) + 1
        info = np.zeros((len(self.names), len(self.names)))
        for t in self.terms:
            if t.measurement in measurements:
                var = t.scatter**2 * (1.0 + (p / n if n else 0.0)) + t.target**2
                info += np.outer(t.sensitivity, t.sensitivity) / var
        return info

    def expected_widths(self, measurements, n_trials: int | None = None) -> np.ndarray:
        """Each parameter's expected 90 % width (fraction of its range) from ``measurements``."""
        info = self.information(measurements, n_trials)
        cov = np.linalg.inv(info + PRIOR_PRECISION * np.eye(len(self.names)))
        return Z90 * np.sqrt(np.diag(cov))


def _logs(frame: pd.DataFrame, names: list[str]) -> np.ndarray:
    v = frame[names].to_numpy(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.log(np.where(v > 0, v, np.nan))


def make_plan(
    experiment: Experiment,
    workspace: Path,
    build: str,
    *,
    n_trials: int = 24,
    pinned: float = 0.3,
) -> Plan:
    """The plan of ``experiment`` from the screening study in ``workspace`` (see the module)."""
    from sklearn.decomposition import PCA  # heavy: imported when a plan is made

    workspace = Path(workspace)
    command = f"calib run plackett-burman {experiment.directory} --workspace {workspace}"
    design_path, responses_path = workspace / "design.csv", workspace / "responses.csv"
    if not design_path.is_file() or not responses_path.is_file():
        raise CalibError(
            f"no screening study here (design.csv, responses.csv); run `{command}` first",
            path=workspace,
        )
    design = pd.read_csv(design_path)
    table = pb_design(experiment)
    specs = specs_for(experiment, table, build)
    expected = [trials.trial_id(s) for s in specs]
    if list(design.get("run_id", [])) != expected:
        raise CalibError(
            f"this workspace's screening is not of {experiment.name} (its design's runs differ); "
            f"run `{command}` in a workspace of its own",
            path=design_path,
        )
    responses = pd.read_csv(responses_path)
    runs = Workspace(workspace)
    X = design[artefacts.coded_columns(experiment)].to_numpy(float)
    D = dummies_from_table(design)
    given = trials.target_uncertainty(experiment)
    simulated = trials.simulated_targets(experiment)
    replicates = artefacts.replicate_cv(workspace, experiment.response_names)
    relative = experiment.relative_tolerances
    terms: list[Term] = []
    costs: dict[str, float] = {}
    for j, m in enumerate(experiment.measurements):
        names = [m.key(r) for r in m.rig.response_names() if m.key(r) in relative]
        missing = [n for n in names if n not in responses.columns]
        if missing:
            raise CalibError(
                f"the screening has no {', '.join(missing)} of measurement {m.name or m.rig.name}; "
                f"run `{command}`",
                path=responses_path,
            )
        walls = [(read_result(runs.run_dir(row[j])) or {}).get("wall_time_s") for row in specs]
        walls = [w for w in walls if isinstance(w, (int, float)) and math.isfinite(w)]
        costs[m.name or m.rig.name] = float(np.median(walls)) if walls else math.nan
        groups: dict[str, list[str]] = {}
        for n in names:
            groups.setdefault(relative[n][0], []).append(n)
        for group in groups.values():
            Y = _logs(responses, group)
            ok = np.all(np.isfinite(Y), axis=1)
            if ok.sum() < X.shape[1] + 2:
                continue
            if len(group) == 1:
                scores, labels, loadings = Y[ok], [group[0]], np.ones((1, 1))
            else:
                pca = PCA().fit(Y[ok])
                k = int(np.searchsorted(np.cumsum(pca.explained_variance_ratio_), CURVE_VARIANCE))
                k = min(k + 1, len(group))
                scores = pca.transform(Y[ok])[:, :k]
                loadings = pca.components_[:k]
                head = relative[group[0]][1].split(" at ")[0]
                labels = [f"{head}, component {c + 1}" for c in range(k)]
            model = LinearResponseModel().fit(X[ok], scores, dummies=D[ok])
            for c, label in enumerate(labels):
                if len(group) == 1 and group[0] in replicates:
                    scatter, source = replicates[group[0]], "replicates (noise.json)"
                elif len(group) > 1 and all(n in replicates for n in group):
                    cv = np.array([replicates[n] for n in group])
                    scatter = float(np.sqrt(np.sum((loadings[c] * cv) ** 2)))
                    source = "replicates (noise.json), projected"
                else:
                    scatter = float(model.noise_[c] * math.sqrt(model.n_used_[c]) / 2.0)
                    source = "the screening's dummy columns"
                if any(n in given for n in group):
                    target = float(
                        np.sqrt(np.sum((loadings[c] * [given.get(n, 0.0) for n in group]) ** 2))
                    )
                elif any(n in simulated for n in group):
                    target = scatter
                else:
                    target = 0.0
                emulator = fit_emulator(X[ok], scores[:, c])
                first, total, spread = sobol_indices(emulator, X.shape[1], seed=SOBOL_SEED)
                # the emulated mean varies across the box less than a fit of these runs errs
                # (scatter sqrt(p / n), p = k + 1 coefficients): its indices are noise fitted
                if spread < scatter * math.sqrt((X.shape[1] + 1) / ok.sum()):
                    first, total = np.full(X.shape[1], np.nan), np.full(X.shape[1], np.nan)
                terms.append(
                    Term(
                        m.name or m.rig.name,
                        label,
                        model.coef_[c],
                        scatter,
                        source,
                        target,
                        first,
                        total,
                    )
                )
    names = experiment.space.names
    labels = [m.name or m.rig.name for m in experiment.measurements]
    plan = Plan(names, labels, terms, costs, n_trials, pinned)
    widths = {m: plan.expected_widths({m}) for m in labels}
    widths["all"] = plan.expected_widths(set(labels))
    widths["all, n=inf"] = plan.expected_widths(set(labels), 0)
    plan.widths = pd.DataFrame(widths, index=names)
    plan.signal = pd.DataFrame(
        {
            m: [
                max(
                    (abs(t.sensitivity[j]) / t.scatter for t in terms if t.measurement == m),
                    default=0.0,
                )
                for j in range(len(names))
            ]
            for m in labels
        },
        index=names,
    )
    subsets = [s for r in range(1, len(labels) + 1) for s in itertools.combinations(labels, r)]
    subsets.sort(key=lambda s: sum(costs.get(m, 0.0) or 0.0 for m in s))
    for j, name in enumerate(names):
        plan.cheapest[name] = None
        for s in subsets:
            w = plan.expected_widths(set(s))[j]
            if w < pinned:
                plan.cheapest[name] = (s, float(w))
                break
    return plan


def measured_widths(workspace: Path) -> dict[str, float]:
    """The workspace's posterior widths (posterior.json), if it holds one."""
    path = Path(workspace) / "posterior.json"
    if not path.is_file():
        return {}
    data = json.loads(path.read_text())
    return {r["parameter"]: float(r["width_of_range"]) for r in data.get("parameters", [])}
