"""``calib posterior``: the calibrated parameters as a posterior, not a point.

After ``calib optimise`` the workspace holds every run of the calibration (``history.csv``).  Each
observable (BFE, poured bulk density) gets a Gaussian-process emulator fitted to those runs; a
curve (a rig's points under one tolerance: compressibility steps, shear points) is emulated as the
principal components of its logarithms, because its points scatter together (``Curve``).  The
likelihood of a parameter point is that of the measured value under the emulator's prediction,
with a variance that adds

* the emulator's own uncertainty at that point (its latent variance: large far from the runs),
  widened until its leave-one-out errors fit it (``loo_inflation``),
* the run-to-run scatter of the simulation (``calib noise`` replicates in the workspace when there
  are any, else the emulator's fitted white-noise term), and
* the target's own uncertainty: given in ``[measured.uncertainty]`` (an instrument's
  repeatability, the standard error of repeated tests), else the runs' scatter once more when the
  target is itself a simulation (a twin target, a stand-in curve: it is one draw, not the mean),
  else none (a measurement without a stated uncertainty; a note says so).

The prior is uniform over the experiment's box in its coded coordinates (so log-uniform for a
log-scale parameter).  emcee's affine-invariant ensemble sampler draws from the posterior; the
torque curve's shape is not in the likelihood (it is a distance between curves, not an observable
with a scatter; the loop still scores it).

Written to the workspace: ``posterior.csv`` (the samples, in the experiment's units),
``posterior.json`` (per parameter: median, 90 % interval, its width as a fraction of the range;
the correlations; the sampler's diagnostics; with ``calib posterior``, the width budget of
``budget.py``: what limits each band), ``posterior_corner.png``, ``posterior_predictive.png`` and
``posterior_budget.png``, and a ``[posterior]`` table in ``calibrated.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..config.experiment import Experiment
from ..errors import CalibError
from ..report.posterior import (
    log_axes,
    plot_budget,
    plot_corner,
    plot_predictive,
    plot_profile,
)
from ..runs.workspace import atomic_write_csv, atomic_write_json
from ..study import artefacts
from ..study import trial as trials
from ..study.calibrated import CALIBRATED, Band, replace_band
from .surrogate import Emulator, fit_emulator


def observables(experiment: Experiment) -> dict[str, tuple[str, str]]:
    """The observables the posterior emulates, {response: (label, unit)}: the rig's responses
    with a relative error (FT4: the BFE and the poured bulk density)."""
    units = experiment.observable_units
    return {
        name: (label, units.get(name, ""))
        for name, (_, label) in experiment.relative_tolerances.items()
    }


#: an emulator whose leave-one-out errors ask for more than this factor on its variance is said so
#: in the notes (posterior.json holds every emulator's factor)
WIDE_INFLATION = 10.0
#: a parameter whose 90 % interval spans more than this fraction of its range is not identified by
#: the data (the prior's own 90 % interval spans 0.9 of it)
NOT_IDENTIFIED_WIDTH = 0.6


@dataclass
class PosteriorResult:
    names: list[str]
    coded: np.ndarray  # (samples, parameters), in [-1, 1]
    summary: pd.DataFrame  # per parameter, experiment's units
    correlations: pd.DataFrame
    predictive: (
        pd.DataFrame
    )  # per observable: target, tolerance, predictive median / 90 %, share within tolerance
    noise: dict[
        str, tuple[float, str]
    ]  # observable -> (coefficient of variation, where it came from)
    acceptance: float
    autocorr_steps: float
    notes: list[str] = field(default_factory=list)
    emulators: dict = field(default_factory=dict)  # likelihood term -> its Emulator (log units)
    curves: list = field(
        default_factory=list
    )  # per curve: its points, components kept, their share
    terms: dict = field(default_factory=dict)  # likelihood term -> its Term

    @property
    def strongest_pair(self) -> tuple[str, str, float] | None:
        c = self.correlations.to_numpy(copy=True)
        if c.shape[0] < 2:
            return None
        np.fill_diagonal(c, 0.0)
        i, j = np.unravel_index(np.argmax(np.abs(c)), c.shape)
        return self.names[i], self.names[j], float(c[i, j])


#: the likelihood's sources of width that ``off`` can switch off (``budget.width_budget``): the
#: emulators' own uncertainty, the target's own uncertainty (a measurement's, or a simulated
#: target's scatter: it is one draw), the runs' run-to-run scatter
SOURCES = ("emulators", "target", "runs")


def log_posterior(
    emulators: dict[str, Emulator],
    targets: dict[str, float],
    noise: dict[str, float],
    target_noise: dict[str, float],
    off: frozenset[str] = frozenset(),
    floor: float = 0.0,
):
    """The (vectorised) log-posterior over coded points: uniform prior on [-1, 1]^k.  Each term's
    variance adds the emulator's latent variance, the runs' scatter (``noise``) and the target's
    own uncertainty (``target_noise``; standard deviations in the terms' units); ``off`` leaves
    out those of ``SOURCES`` it names, and ``floor`` is a standard deviation the variance never
    goes below."""
    names = list(emulators)
    unknown = set(off) - set(SOURCES)
    if unknown:
        raise ValueError(f"unknown sources {sorted(unknown)}")
    runs = 0.0 if "runs" in off else 1.0
    own = 0.0 if "target" in off else 1.0

    def f(X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(X)
        inside = np.all(np.abs(X) <= 1.0, axis=1)
        out = np.full(len(X), -np.inf)
        if not inside.any():
            return out
        total = np.zeros(int(inside.sum()))
        for name in names:
            mean, latent = emulators[name].predict(X[inside], with_std="emulators" not in off)
            var = runs * noise[name] ** 2 + own * target_noise[name] ** 2 + floor**2
            if latent is not None:
                var = var + latent**2
            total += -0.5 * (targets[name] - mean) ** 2 / var - 0.5 * np.log(2 * math.pi * var)
        out[inside] = total
        return out

    return f


def sample(
    emulators: dict[str, Emulator],
    targets: dict[str, float],
    noise: dict[str, float],
    target_noise: dict[str, float],
    k: int,
    *,
    walkers: int | None = None,
    steps: int = 10000,
    burn: int = 2000,
    seed: int = 0,
    off: frozenset[str] = frozenset(),
    floor: float = 0.0,
):
    """emcee draws: (coded samples, acceptance fraction, mean integrated autocorrelation time in
    steps).  ``off`` and ``floor``: see ``log_posterior``."""
    import emcee

    walkers = walkers or max(32, 4 * k)
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1.0, 1.0, size=(walkers, k))
    sampler = emcee.EnsembleSampler(
        walkers,
        k,
        log_posterior(emulators, targets, noise, target_noise, off, floor),
        vectorize=True,
    )
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(start, steps, progress=False)
    import logging

    quiet = logging.getLogger("emcee.autocorr")
    level, quiet.level = (
        quiet.level,
        logging.ERROR,
    )  # a short chain is reported in the notes instead
    try:
        tau = float(np.mean(sampler.get_autocorr_time(discard=burn, quiet=True)))
    finally:
        quiet.level = level
    thin = max(1, int(tau // 2)) if math.isfinite(tau) else 1
    chain = sampler.get_chain(discard=burn, thin=thin, flat=True)
    return chain, float(np.mean(sampler.acceptance_fraction)), tau


def simulated_targets(experiment: Experiment) -> set[str]:
    """The targets that are themselves one simulation (they carry the run-to-run scatter)."""
    return trials.simulated_targets(experiment) & set(observables(experiment))


@dataclass
class Term:
    """One term of the likelihood, independent of the others: an observable's logarithm, or one
    principal component of a curve's logarithms; its emulator, the measured value, the run-to-run
    scatter and the target's own uncertainty (standard deviations) in the same units."""

    emulator: Emulator
    target: float
    noise: float
    noise_from: str
    simulated: bool
    #: the target's own uncertainty: given in [measured.uncertainty], else the runs' scatter for
    #: a simulated target (one draw), else none
    target_noise: float = 0.0
    target_noise_from: str = "none given"
    #: whether the runs' scatter is a term of the likelihood: with common seeds every run shares
    #: one bed realisation, whose offset the emulator cannot see; with per-trial seeds the runs
    #: scatter independently and the emulator's latent variance holds what is left of it
    runs_counted: bool = True

    @property
    def runs_noise(self) -> float:
        """The runs' scatter as the likelihood counts it."""
        return self.noise if self.runs_counted else 0.0

    @property
    def variance(self) -> float:
        """The scatter's share of the likelihood's variance (the runs' and the target's)."""
        return self.runs_noise**2 + self.target_noise**2


@dataclass
class Curve:
    """A curve's points (a rig's responses sharing one tolerance: the compressibility at each
    normal stress, the shear stress at each point) as the principal components of their
    logarithms over the runs.  The points of one run move together (a bed that packs looser is
    more compressible at every stress), so as independent observables nine points would count one
    curve's scatter nine times.  Their components
    over the runs are uncorrelated across the design (scikit-learn's PCA), each gets its own
    emulator, and its scatter is that of the replicates projected on it (Higdon et al., 2008,
    "Computer model calibration using high-dimensional output")."""

    points: list[str]
    pca: object
    terms: list[str]
    #: what the notes call it ("compressibility curve")
    label: str = "curve"
    #: finished runs left out of the curve: one of their points is not positive (no logarithm)
    dropped: int = 0
    #: the measured curve's log deviation that the kept components cannot express (RMS over its
    #: points), and the same for the runs: a target far outside the runs' span is a shape the
    #: posterior does not see
    target_outside: float = 0.0
    runs_outside: float = 0.0
    #: the curve's tolerance in log units: a departure below it is not worth a note
    tolerance: float = 0.0

    def points_of(self, scores: np.ndarray) -> dict[str, np.ndarray]:
        """The points' logarithms from the kept components' scores (samples, components)."""
        full = np.zeros((len(scores), self.pca.n_components_))
        full[:, : len(self.terms)] = scores
        logs = self.pca.inverse_transform(full)
        return {name: logs[:, j] for j, name in enumerate(self.points)}

    def describe(self) -> dict:
        share = self.pca.explained_variance_ratio_
        return {
            "points": self.points,
            "components": len(self.terms),
            "variance_share": float(np.sum(share[: len(self.terms)])),
            "runs_dropped": self.dropped,
            "target_outside_rms": self.target_outside,
            "runs_outside_rms": self.runs_outside,
        }

    def notes(self) -> list[str]:
        label = self.label
        out = []
        if self.dropped:
            out.append(
                f"{self.dropped} finished run(s) left out of the {label}: a point not above 0 "
                "has no logarithm"
            )
        if self.target_outside > max(OUTSIDE_FACTOR * self.runs_outside, self.tolerance):
            out.append(
                f"the measured {label} departs from the shapes the runs span by "
                f"{self.target_outside:.3g} in log units (RMS over its points; the runs: "
                f"{self.runs_outside:.3g}; its tolerance: {self.tolerance:.3g}): that part of it "
                "is not in the likelihood, and no run in the box may reach it"
            )
        return out


def _outside(pca, k: int, Y: np.ndarray) -> np.ndarray:
    """RMS over the points of each row's log deviation from its projection on the first k
    components."""
    scores = pca.transform(Y)
    scores[:, k:] = 0.0
    return np.sqrt(np.mean((Y - pca.inverse_transform(scores)) ** 2, axis=1))


#: a measured curve this many times further outside the kept components than the runs' median (and
#: beyond its tolerance) is noted
OUTSIDE_FACTOR = 3.0


#: a curve keeps the fewest components that carry this share of its variance over the runs
CURVE_VARIANCE = 0.99


def _term(
    emulator: Emulator,
    target: float,
    scatter: float | None,
    measured: str,
    simulated: bool,
    given: float | None,
) -> Term:
    """A term whose scatter is ``scatter`` where replicates measured it (``measured`` says how),
    else its emulator's white noise; its target's uncertainty is ``given`` ([measured.uncertainty],
    log units), else the scatter when the target is a simulation, else none."""
    if scatter is None:
        scatter, measured = max(emulator.noise_std, 1e-12), "the emulator's white-noise term"
    if given is not None:
        own, own_from = given, "[measured.uncertainty]"
    elif simulated:
        own, own_from = scatter, "one simulation: the runs' scatter"
    else:
        own, own_from = 0.0, "none given"
    return Term(emulator, target, scatter, measured, simulated, own, own_from)


def likelihood_terms(
    experiment: Experiment,
    workspace: Path,
    ok: pd.DataFrame,
    X: np.ndarray,
    targets: dict[str, float],
    replicates: dict[str, float],
    seed: int,
) -> tuple[dict[str, Term], list[Curve]]:
    """The likelihood's terms: each lone observable in logarithms, and each curve (the points of
    one measurement sharing a tolerance) as its principal components (``Curve``); ``replicates``
    are the observables' replicate CVs (``study.artefacts.replicate_cv``)."""
    from sklearn.decomposition import PCA

    reps = artefacts.replicate_responses(experiment, workspace)
    simulated = simulated_targets(experiment)
    given = trials.target_uncertainty(experiment)
    relative = experiment.relative_tolerances
    groups: dict[str, list[str]] = {}
    for name in targets:
        groups.setdefault(relative[name][0], []).append(name)

    def logs(frame: pd.DataFrame, names: list[str]) -> np.ndarray:
        v = frame[names].to_numpy(float)
        return np.log(np.where(v > 0, v, np.nan))

    terms: dict[str, Term] = {}
    curves: list[Curve] = []
    for names in groups.values():
        if len(names) == 1:
            name = names[0]
            em = fit_emulator(X, logs(ok, names)[:, 0], seed, replicates.get(name))
            terms[name] = _term(
                em,
                math.log(targets[name]),
                replicates.get(name),
                "replicates (noise.json)",
                name in simulated,
                given.get(name),
            )
            continue
        Y = logs(ok, names)
        full = np.all(np.isfinite(Y), axis=1)
        if full.sum() < X.shape[1] + 2:
            raise CalibError(
                f"{int(full.sum())} finished runs with the whole curve are too few to emulate "
                f"{X.shape[1]} parameters (at least {X.shape[1] + 2})",
                field=names[0],
            )
        pca = PCA().fit(Y[full])
        k = min(
            int(np.searchsorted(np.cumsum(pca.explained_variance_ratio_), CURVE_VARIANCE) + 1),
            len(names),
        )
        scores = np.full((len(Y), k), np.nan)
        scores[full] = pca.transform(Y[full])[:, :k]
        log_target = np.log([[targets[n] for n in names]])
        target = pca.transform(log_target)[0, :k]
        spread = None
        if reps is not None and all(n in reps.columns for n in names):
            R = logs(reps, names)
            R = R[np.all(np.isfinite(R), axis=1)]
            if len(R) >= 2:
                spread = pca.transform(R)[:, :k].std(axis=0, ddof=1)
        label = relative[names[0]][1].split(" at ")[0]
        curve = Curve(
            names,
            pca,
            [f"{label}, component {c + 1}" for c in range(k)],
            label=label,
            dropped=int(len(Y) - full.sum()),
            target_outside=float(_outside(pca, k, log_target)[0]),
            runs_outside=float(np.median(_outside(pca, k, Y[full]))),
            tolerance=math.log1p(experiment.tolerances.get(relative[names[0]][0], 0.0)),
        )
        # the points' given uncertainties (log units; a point without one counts none) projected
        # on each component, as independent errors of the points
        points_given = np.array([given.get(n, 0.0) for n in names])
        for c, term in enumerate(curve.terms):
            s = float(spread[c]) if spread is not None and spread[c] > 0 else None
            own = (
                float(np.sqrt(np.sum((pca.components_[c] * points_given) ** 2)))
                if any(n in given for n in names)
                else None
            )
            terms[term] = _term(
                fit_emulator(X, scores[:, c], seed, s),
                float(target[c]),
                s,
                "replicates projected on the component",
                any(n in simulated for n in names),
                own,
            )
        curves.append(curve)
    return terms, curves


def posterior(
    experiment: Experiment,
    workspace: Path,
    *,
    steps: int = 10000,
    burn: int = 2000,
    seed: int = 0,
    walkers: int | None = None,
    history: pd.DataFrame | None = None,
) -> PosteriorResult:
    """Emulate, sample and summarise; pure of files except the inputs read here.

    Every observable is positive and its scatter about proportional to it (the BFE spans an order
    of magnitude over a box at a roughly constant coefficient of variation), so each is emulated
    and compared in logarithms: the noise is a coefficient of variation, and a GP of the logarithm
    predicts left-out runs where a GP of the value itself does not."""

    workspace = Path(workspace)
    if history is None:  # the loop passes its own (the file is written when it ends)
        history = artefacts.read_history(workspace, experiment)
    space = experiment.space
    names = space.names
    ok = history[history["status"] == "ok"]
    X = ok[artefacts.coded_columns(experiment)].to_numpy(float)
    emulated = observables(experiment)
    targets = {k: v for k, v in trials.targets(experiment).items() if k in emulated and v > 0}
    if not targets:
        raise CalibError(
            "the experiment has no measured "
            f"{' or '.join(label for label, _ in emulated.values())}",
            path=experiment.path,
            field="measured",
        )
    tol = dict(experiment.tolerances)
    notes: list[str] = []
    replicates = artefacts.replicate_cv(workspace, emulated)
    terms, curves = likelihood_terms(experiment, workspace, ok, X, targets, replicates, seed)
    if not replicates:
        notes.append(
            "no replicates in the workspace: the run-to-run scatter is the emulator's white-noise "
            "term; `calib noise EXPERIMENT --at best` measures it"
        )
    for curve in curves:
        notes.extend(curve.notes())
    bare = [t for t, term in terms.items() if term.target_noise_from == "none given"]
    if bare:
        notes.append(
            "no uncertainty is given for the measured "
            + ", ".join(bare)
            + ": the posterior counts none of the target's own; give the instrument's "
            "repeatability in [measured.uncertainty]"
        )
    emulators = {t: term.emulator for t, term in terms.items()}
    wide = {t: e.inflation for t, e in emulators.items() if e.inflation > WIDE_INFLATION}
    if wide:
        notes.append(
            "the emulator of "
            + ", ".join(f"{t} (x{a:.3g})" for t, a in wide.items())
            + " predicts its left-out runs far worse than its own variance says, and its "
            "variance was widened by that factor: more runs there, or fewer parameters, "
            "before its interval means much"
        )
    if experiment.seeds != "common":
        for term in terms.values():
            term.runs_counted = False
    noise = {t: (term.noise, term.noise_from) for t, term in terms.items()}
    chain, acceptance, tau = sample(
        emulators,
        {t: term.target for t, term in terms.items()},
        {t: term.runs_noise for t, term in terms.items()},
        {t: term.target_noise for t, term in terms.items()},
        len(names),
        walkers=walkers,
        steps=steps,
        burn=burn,
        seed=seed,
    )
    if not math.isfinite(tau) or steps - burn < 50 * tau:
        notes.append(
            f"the chains are short against their autocorrelation time ({tau:.0f} steps): "
            "give more --steps for stable intervals"
        )
    phys = space.to_physical(chain)
    rows = []
    for j, p in enumerate(space):
        lo, hi = np.percentile(chain[:, j], [5, 95])
        width = (hi - lo) / 2.0  # of the coded range [-1, 1]
        v = phys[:, j] / p.display_factor
        rows.append(
            {
                "parameter": p.name,
                "unit": p.display_unit or p.unit,
                "median": float(np.median(v)),
                "low90": float(np.percentile(v, 5)),
                "high90": float(np.percentile(v, 95)),
                "width_of_range": float(width),
                "identified": bool(width < NOT_IDENTIFIED_WIDTH),
            }
        )
    summary = pd.DataFrame(rows)
    corr = pd.DataFrame(
        np.corrcoef(chain, rowvar=False) if len(names) > 1 else np.ones((1, 1)),
        index=names,
        columns=names,
    )
    # posterior predictive: the emulators' prediction at the samples, with the scatter of one run;
    # a curve's points rebuilt from its components' draws
    rng = np.random.default_rng(seed + 1)
    pick = chain[rng.choice(len(chain), size=min(2000, len(chain)), replace=False)]
    draws = {}
    for t, term in terms.items():
        mean, latent = term.emulator.predict(pick)
        draws[t] = mean + rng.normal(0.0, 1.0, len(mean)) * np.sqrt(latent**2 + term.noise**2)
    logs = {t: draws[t] for t in terms if t in targets}
    for curve in curves:
        logs.update(curve.points_of(np.column_stack([draws[t] for t in curve.terms])))
    point_scatter = {}  # a curve point's scatter (log units) from its components' scatter
    for curve in curves:
        spread = np.array([terms[t].noise for t in curve.terms])
        for j, name in enumerate(curve.points):
            point_scatter[name] = float(
                np.sqrt(np.sum((curve.pca.components_[: len(curve.terms), j] * spread) ** 2))
            )
    pred_rows = []
    relative = experiment.relative_tolerances
    for name in targets:
        draw = np.exp(logs[name])
        t = targets[name]
        key = relative[name][0]
        label, unit = emulated[name]
        if name in replicates:
            cv, source = replicates[name], "replicates (noise.json)"
        elif name in point_scatter:
            cv, source = point_scatter[name], "the curve's components"
        else:
            cv, source = noise[name]
        pred_rows.append(
            {
                "observable": name,
                "label": label,
                "unit": unit,
                "target": t,
                "tolerance": tol[key],
                "predictive_median": float(np.median(draw)),
                "predictive_low90": float(np.percentile(draw, 5)),
                "predictive_high90": float(np.percentile(draw, 95)),
                "within_tolerance": float(np.mean(np.abs(draw - t) <= tol[key] * abs(t))),
                "noise_cv": cv,
                "noise_from": source,
            }
        )
    return PosteriorResult(
        names,
        chain,
        summary,
        corr,
        pd.DataFrame(pred_rows),
        noise,
        acceptance,
        tau,
        notes,
        emulators,
        [c.describe() for c in curves],
        terms,
    )


def shrinking_points(
    result: PosteriorResult,
    n: int,
    existing: np.ndarray,
    rng: np.random.Generator,
    spacing: float = 0.25,
    min_sep: float = 0.05,
    pool: int = 1000,
) -> np.ndarray:
    """Up to ``n`` coded points where a run shrinks the posterior most: among the posterior's own
    samples (where its mass is), those where the emulators' uncertainty is the largest share of the
    likelihood's variance (latent² / (latent² + scatter²), summed over the observables: the part a
    run there removes; where the run-to-run scatter dominates, another run cannot sharpen the
    likelihood).  Each is at least ``spacing`` from the others and ``min_sep`` from every run."""
    coded = result.coded
    S = coded[rng.choice(len(coded), size=min(pool, len(coded)), replace=False)]
    gain = np.zeros(len(S))
    for name, em in result.emulators.items():
        _, latent = em.predict(S)
        gain += latent**2 / (latent**2 + result.noise[name][0] ** 2)
    d_runs = np.min(
        np.linalg.norm(S[:, None, :] - np.atleast_2d(existing)[None, :, :], axis=2), axis=1
    )
    gain = np.where(d_runs > min_sep, gain, -np.inf)
    chosen = []
    for _ in range(n):
        i = int(np.argmax(gain))
        if not np.isfinite(gain[i]):
            break
        chosen.append(S[i])
        gain = np.where(np.linalg.norm(S - S[i], axis=1) > spacing, gain, -np.inf)
    return np.array(chosen) if chosen else np.empty((0, coded.shape[1]))


def write_posterior(
    experiment: Experiment, workspace: Path, result: PosteriorResult, budget=None
) -> list[Path]:
    """The files of a posterior (see the module docstring), with its width budget
    (``budget.Budget``) when given; returns their paths."""
    workspace = Path(workspace)
    space = experiment.space
    phys = space.to_physical(result.coded)
    samples = pd.DataFrame({p.label: phys[:, j] / p.display_factor for j, p in enumerate(space)})
    written = [
        workspace / "posterior.csv",
        workspace / "posterior.json",
        workspace / "posterior_corner.png",
        workspace / "posterior_predictive.png",
    ]
    atomic_write_csv(written[0], samples)
    pair = result.strongest_pair
    atomic_write_json(
        written[1],
        {
            "parameters": result.summary.to_dict(orient="records"),
            "correlations": {
                a: {b: float(result.correlations.loc[a, b]) for b in result.names}
                for a in result.names
            },
            "strongest_pair": None
            if pair is None
            else {"a": pair[0], "b": pair[1], "correlation": pair[2]},
            "predictive": result.predictive.to_dict(orient="records"),
            "samples": int(len(result.coded)),
            "acceptance": result.acceptance,
            "autocorr_steps": result.autocorr_steps,
            # per likelihood term (an observable, or a curve's component): its leave-one-out
            # widening
            "emulators": {
                t: {"variance_factor": float(e.inflation)} for t, e in result.emulators.items()
            },
            # per likelihood term: the runs' scatter and the target's own uncertainty (log units)
            "scatter": {
                t: {
                    "runs": term.noise,
                    "runs_from": term.noise_from,
                    # False with per-trial seeds: the emulator averages the runs' scatter
                    "runs_counted": term.runs_counted,
                    "target": term.target_noise,
                    "target_from": term.target_noise_from,
                }
                for t, term in result.terms.items()
            },
            "notes": result.notes,
            **({} if budget is None else {"width_budget": budget.to_dict()}),
        },
    )
    plot_corner(log_axes(samples, experiment), written[2])
    plot_predictive(result.predictive, written[3])
    if pair is not None:
        written.append(workspace / "posterior_profile.png")
        plot_profile(samples, experiment.space, pair, written[-1])
    if budget is not None:
        written.append(workspace / "posterior_budget.png")
        plot_budget(budget.widths, NOT_IDENTIFIED_WIDTH, written[-1])
    calibrated = workspace / CALIBRATED
    if calibrated.is_file():
        replace_band(calibrated, experiment, posterior_band(experiment, result))
        written.append(calibrated)
    return written


def posterior_band(experiment: Experiment, result: PosteriorResult) -> Band:
    """The posterior's 90 % interval and median of every parameter (SI), and the parameters whose
    interval spans more than ``NOT_IDENTIFIED_WIDTH`` of their range."""
    phys = experiment.space.to_physical(result.coded)
    bounds = {
        p.name: (float(np.percentile(phys[:, j], 5)), float(np.percentile(phys[:, j], 95)))
        for j, p in enumerate(experiment.space)
    }
    median = {p.name: float(np.median(phys[:, j])) for j, p in enumerate(experiment.space)}
    unidentified = tuple(str(r.parameter) for r in result.summary.itertuples() if not r.identified)
    return Band("posterior", 0.90, bounds, unidentified, median)
