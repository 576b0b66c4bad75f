"""``calib posterior``: the calibrated parameters as a posterior, not a point.

After ``calib optimise`` the workspace holds every run of the calibration (``history.csv``).  Each
observable (BFE, poured bulk density) gets a Gaussian-process emulator fitted to those runs; the
likelihood of a parameter point is that of the measured value under the emulator's prediction,
with a variance that adds

* the emulator's own uncertainty at that point (its latent variance: large far from the runs),
* the run-to-run scatter of the simulation (``calib noise`` replicates in the workspace when there
  are any, else the emulator's fitted white-noise term), and
* that scatter once more when the target is itself a simulation (a twin target, a stand-in curve):
  it is one draw, not the mean.

The prior is uniform over the experiment's box in its coded coordinates (so log-uniform for a
log-scale parameter).  emcee's affine-invariant ensemble sampler draws from the posterior; the
torque curve's shape is not in the likelihood (it is a distance between curves, not an observable
with a scatter; the loop still scores it).

Written to the workspace: ``posterior.csv`` (the samples, in the experiment's units),
``posterior.json`` (per parameter: median, 90 % interval, its width as a fraction of the range;
the correlations; the sampler's diagnostics), ``posterior_corner.png`` and
``posterior_predictive.png``, and a ``[posterior]`` table in ``calibrated.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from . import trials
from .errors import CalibError
from .experiment import Experiment
from .runs.workspace import atomic_write_csv, atomic_write_json, atomic_write_text


def observables(experiment: Experiment) -> dict[str, tuple[str, str]]:
    """The observables the posterior emulates, {response: (label, unit)}: the rig's responses
    with a relative error (FT4: the BFE and the poured bulk density)."""
    units = trials.observable_units(experiment)
    return {name: (label, units.get(name, "")) for name, (_, label) in trials.relative_tolerances(experiment).items()}
#: a parameter whose 90 % interval spans more than this fraction of its range is not identified by the
#: data (the prior's own 90 % interval spans 0.9 of it)
NOT_IDENTIFIED_WIDTH = 0.6


@dataclass
class Emulator:
    """A GP of one observable over the coded box, fitted to the observable standardised by
    ``centre`` and ``scale``: mean and latent standard deviation in the observable's units (the
    white noise it fitted, the run-to-run scatter, is apart, as ``noise_std``).

    ``predict`` evaluates the fitted kernel with scikit-learn's own factorisation, without
    ``GaussianProcessRegressor.predict``'s checks (7 ms a call on a few dozen points; the sampler
    calls it some 10^4 times; the test compares the two)."""

    gp: object
    centre: float
    scale: float

    @property
    def noise_std(self) -> float:
        return math.sqrt(self.gp.kernel_.k2.noise_level) * self.scale

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from scipy.linalg import solve_triangular

        X = np.atleast_2d(X)
        signal = self.gp.kernel_.k1  # the kernel without its white noise
        k_star = signal(X, self.gp.X_train_)  # (points, runs)
        mean = k_star @ self.gp.alpha_
        v = solve_triangular(self.gp.L_, k_star.T, lower=True, check_finite=False)
        latent_var = np.clip(signal.diag(X) - np.sum(v * v, axis=0), 0.0, None)
        return self.centre + self.scale * np.ravel(mean), self.scale * np.sqrt(latent_var)


def fit_emulator(X: np.ndarray, y: np.ndarray, seed: int = 0, noise_std: float | None = None) -> Emulator:
    """Constant x anisotropic RBF + white noise (as the loop's surrogate), on the finite values.
    With ``noise_std`` (replicates measured it) the white noise is fixed at it instead of fitted:
    a dozen runs in six dimensions cannot tell scatter from structure, and a fitted noise level
    runs to its bound."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct, WhiteKernel

    from .fit.optimise import _quiet

    ok = np.isfinite(y)
    if ok.sum() < X.shape[1] + 2:
        raise CalibError(f"{int(ok.sum())} finished runs are too few to emulate {X.shape[1]} parameters "
                         f"(at least {X.shape[1] + 2})", field="history.csv")
    centre, scale = float(np.mean(y[ok])), float(np.std(y[ok])) or 1.0
    def white():
        return (WhiteKernel(0.1, (1e-6, 1.0)) if noise_std is None
                else WhiteKernel(max((noise_std / scale) ** 2, 1e-10), "fixed"))

    def smooth():
        return ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(X.shape[1]), (0.05, 20.0))

    # two kernels, the better by its marginal likelihood: the smooth one alone, and with a linear
    # trend (a dozen runs in six dimensions show a trend, as the screening's main effects do, long
    # before they show curvature)
    best = None
    for kernel in (smooth() + white(), smooth() + ConstantKernel(0.1, (1e-4, 1e2)) * DotProduct(1.0, "fixed") + white()):
        gp = GaussianProcessRegressor(kernel, normalize_y=False, n_restarts_optimizer=3, random_state=seed)
        with _quiet():
            gp.fit(X[ok], (y[ok] - centre) / scale)
        if best is None or gp.log_marginal_likelihood_value_ > best.log_marginal_likelihood_value_:
            best = gp
    return Emulator(best, centre, scale)


@dataclass
class PosteriorResult:
    names: list[str]
    coded: np.ndarray  # (samples, parameters), in [-1, 1]
    summary: pd.DataFrame  # per parameter, experiment's units
    correlations: pd.DataFrame
    predictive: pd.DataFrame  # per observable: target, tolerance, predictive median / 90 %, share within tolerance
    noise: dict[str, tuple[float, str]]  # observable -> (coefficient of variation, where it came from)
    acceptance: float
    autocorr_steps: float
    notes: list[str] = field(default_factory=list)
    emulators: dict = field(default_factory=dict)  # observable -> its Emulator (log units)

    @property
    def strongest_pair(self) -> tuple[str, str, float] | None:
        c = self.correlations.to_numpy(copy=True)
        if c.shape[0] < 2:
            return None
        np.fill_diagonal(c, 0.0)
        i, j = np.unravel_index(np.argmax(np.abs(c)), c.shape)
        return self.names[i], self.names[j], float(c[i, j])


def log_posterior(emulators: dict[str, Emulator], targets: dict[str, float], noise: dict[str, float],
                  simulated: set[str]):
    """The (vectorised) log-posterior over coded points: uniform prior on [-1, 1]^k."""
    names = list(emulators)

    def f(X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(X)
        inside = np.all(np.abs(X) <= 1.0, axis=1)
        out = np.full(len(X), -np.inf)
        if not inside.any():
            return out
        total = np.zeros(int(inside.sum()))
        for name in names:
            mean, latent = emulators[name].predict(X[inside])
            var = latent**2 + noise[name] ** 2 * (2.0 if name in simulated else 1.0)
            total += -0.5 * (targets[name] - mean) ** 2 / var - 0.5 * np.log(2 * math.pi * var)
        out[inside] = total
        return out

    return f


def sample(emulators: dict[str, Emulator], targets: dict[str, float], noise: dict[str, float], simulated: set[str],
           k: int, *, walkers: int | None = None, steps: int = 10000, burn: int = 2000, seed: int = 0):
    """emcee draws: (coded samples, acceptance fraction, mean integrated autocorrelation time in steps)."""
    import emcee

    walkers = walkers or max(32, 4 * k)
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1.0, 1.0, size=(walkers, k))
    sampler = emcee.EnsembleSampler(walkers, k, log_posterior(emulators, targets, noise, simulated),
                                    vectorize=True)
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(start, steps, progress=False)
    import logging

    quiet = logging.getLogger("emcee.autocorr")
    level, quiet.level = quiet.level, logging.ERROR  # a short chain is reported in the notes instead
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


def replicate_noise(workspace: Path, names) -> dict[str, float]:
    """Coefficients of variation (std / mean) of the observables from ``calib noise`` in the
    workspace (none: {})."""
    import json

    path = Path(workspace) / "noise.json"
    if not path.is_file():
        return {}
    out = {}
    for r in json.loads(path.read_text()).get("observables", []):
        if r.get("observable") not in names or r.get("std") is None or not r.get("mean"):
            continue
        cv = float(r["std"]) / abs(float(r["mean"]))
        if math.isfinite(cv):
            out[r["observable"]] = cv
    return out


def posterior(experiment: Experiment, workspace: Path, *, steps: int = 10000, burn: int = 2000, seed: int = 0,
              walkers: int | None = None, history: pd.DataFrame | None = None) -> PosteriorResult:
    """Emulate, sample and summarise; pure of files except the inputs read here.

    Every observable is positive and its scatter about proportional to it (the BFE over a box spans
    a factor of 20 at a CV of ~10 %), so each is emulated and compared in logarithms: the noise is
    a coefficient of variation, and a GP of log BFE predicts a left-out run (its leave-one-out error
    0.18-0.42 in log units on the shipped powders' calibrations, at a spread of 0.84-0.88) where a
    GP of the BFE itself did not (error above the spread)."""
    from .study import measured_targets

    workspace = Path(workspace)
    path = workspace / "history.csv"
    if history is None:  # the loop passes its own (the file is written when it ends)
        if not path.is_file():
            raise CalibError("no history.csv: run calib optimise on this experiment first", path=path)
        history = pd.read_csv(path)
    space = experiment.space
    names = space.names
    columns = [f"coded_{n}" for n in names]
    missing = [c for c in columns + ["status"] if c not in history.columns]
    if missing:
        raise CalibError(f"not this experiment's calibration (no column {missing[0]})", path=path, field=missing[0])
    ok = history[history["status"] == "ok"]
    X = ok[columns].to_numpy(float)
    emulated = observables(experiment)
    targets = {k: v for k, v in measured_targets(experiment).items() if k in emulated and v > 0}
    if not targets:
        raise CalibError(f"the experiment has no measured {' or '.join(label for label, _ in emulated.values())}",
                         path=experiment.path, field="measured")
    tol = dict(experiment.tolerances)
    notes: list[str] = []
    replicates = replicate_noise(workspace, emulated)
    logs = {name: np.log(np.where(ok[name].to_numpy(float) > 0, ok[name].to_numpy(float), np.nan)) for name in targets}
    emulators = {name: fit_emulator(X, logs[name], seed, replicates.get(name)) for name in targets}
    noise: dict[str, tuple[float, str]] = {}
    for name, em in emulators.items():
        if name in replicates:
            noise[name] = (replicates[name], "replicates (noise.json)")
        else:
            noise[name] = (max(em.noise_std, 1e-12), "the emulator's white-noise term")
    if not replicates:
        notes.append("no replicates in the workspace: the run-to-run scatter is the emulator's white-noise term; "
                     "`calib noise EXPERIMENT --at best` measures it")
    simulated = simulated_targets(experiment)
    log_targets = {n: math.log(t) for n, t in targets.items()}
    chain, acceptance, tau = sample(emulators, log_targets, {n: s for n, (s, _) in noise.items()}, simulated,
                                    len(names), walkers=walkers, steps=steps, burn=burn, seed=seed)
    if not math.isfinite(tau) or steps - burn < 50 * tau:
        notes.append(f"the chains are short against their autocorrelation time ({tau:.0f} steps): "
                     "give more --steps for stable intervals")
    phys = space.to_physical(chain)
    rows = []
    for j, p in enumerate(space):
        lo, hi = np.percentile(chain[:, j], [5, 95])
        width = (hi - lo) / 2.0  # of the coded range [-1, 1]
        v = phys[:, j] / p.display_factor
        rows.append({"parameter": p.name, "unit": p.display_unit or p.unit,
                     "median": float(np.median(v)), "low90": float(np.percentile(v, 5)),
                     "high90": float(np.percentile(v, 95)), "width_of_range": float(width),
                     "identified": bool(width < NOT_IDENTIFIED_WIDTH)})
    summary = pd.DataFrame(rows)
    corr = pd.DataFrame(np.corrcoef(chain, rowvar=False) if len(names) > 1 else np.ones((1, 1)),
                        index=names, columns=names)
    # posterior predictive: the emulator's prediction at the samples, with the scatter of one run
    rng = np.random.default_rng(seed + 1)
    pick = chain[rng.choice(len(chain), size=min(2000, len(chain)), replace=False)]
    pred_rows = []
    for name, em in emulators.items():
        mean, latent = em.predict(pick)
        draw = np.exp(mean + rng.normal(0.0, 1.0, len(mean)) * np.sqrt(latent**2 + noise[name][0] ** 2))
        t = targets[name]
        key = trials.relative_tolerances(experiment)[name][0]
        label, unit = emulated[name]
        pred_rows.append({"observable": name, "label": label, "unit": unit, "target": t, "tolerance": tol[key],
                          "predictive_median": float(np.median(draw)), "predictive_low90": float(np.percentile(draw, 5)),
                          "predictive_high90": float(np.percentile(draw, 95)),
                          "within_tolerance": float(np.mean(np.abs(draw - t) <= tol[key] * abs(t))),
                          "noise_cv": noise[name][0], "noise_from": noise[name][1]})
    return PosteriorResult(names, chain, summary, corr, pd.DataFrame(pred_rows), noise, acceptance, tau, notes,
                           emulators)


def shrinking_points(result: PosteriorResult, n: int, existing: np.ndarray, rng: np.random.Generator,
                     spacing: float = 0.25, min_sep: float = 0.05, pool: int = 1000) -> np.ndarray:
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
    d_runs = np.min(np.linalg.norm(S[:, None, :] - np.atleast_2d(existing)[None, :, :], axis=2), axis=1)
    gain = np.where(d_runs > min_sep, gain, -np.inf)
    chosen = []
    for _ in range(n):
        i = int(np.argmax(gain))
        if not np.isfinite(gain[i]):
            break
        chosen.append(S[i])
        gain = np.where(np.linalg.norm(S - S[i], axis=1) > spacing, gain, -np.inf)
    return np.array(chosen) if chosen else np.empty((0, coded.shape[1]))


def write_posterior(experiment: Experiment, workspace: Path, result: PosteriorResult) -> list[Path]:
    """The files of a posterior (see the module docstring); returns their paths."""
    workspace = Path(workspace)
    space = experiment.space
    phys = space.to_physical(result.coded)
    samples = pd.DataFrame({p.label: phys[:, j] / p.display_factor for j, p in enumerate(space)})
    written = [workspace / "posterior.csv", workspace / "posterior.json", workspace / "posterior_corner.png",
               workspace / "posterior_predictive.png"]
    atomic_write_csv(written[0], samples)
    pair = result.strongest_pair
    atomic_write_json(written[1], {
        "parameters": result.summary.to_dict(orient="records"),
        "correlations": {a: {b: float(result.correlations.loc[a, b]) for b in result.names} for a in result.names},
        "strongest_pair": None if pair is None else {"a": pair[0], "b": pair[1], "correlation": pair[2]},
        "predictive": result.predictive.to_dict(orient="records"),
        "samples": int(len(result.coded)), "acceptance": result.acceptance, "autocorr_steps": result.autocorr_steps,
        "notes": result.notes})
    _corner(_log_axes(samples, experiment), result, written[2])
    _predictive_plot(result, written[3])
    if pair is not None:
        written.append(workspace / "posterior_profile.png")
        _profile_plot(samples, experiment, pair, written[-1])
    calibrated = workspace / "calibrated.toml"
    if calibrated.is_file():
        _add_to_calibrated(calibrated, experiment, result)
        written.append(calibrated)
    return written


def _log_axes(samples: pd.DataFrame, experiment: Experiment) -> pd.DataFrame:
    """A log-scale parameter on a log10 axis, where its (log-uniform) prior is flat."""
    out = {}
    for p in experiment.space:
        if p.scale == "log":
            out[f"log10 {p.label}"] = np.log10(samples[p.label].to_numpy())
        else:
            out[p.label] = samples[p.label]
    return pd.DataFrame(out)


def _corner(samples: pd.DataFrame, result: PosteriorResult, path: Path) -> None:
    import corner
    import matplotlib

    matplotlib.use("Agg")
    import logging

    import matplotlib.pyplot as plt

    root = logging.getLogger()
    level, root.level = root.level, logging.ERROR  # corner warns on the root logger of sparse contours
    try:
        fig = corner.corner(samples.to_numpy(), labels=list(samples.columns), quantiles=[0.05, 0.5, 0.95], plot_datapoints=False,
                            show_titles=True, title_fmt=".3g", title_kwargs={"fontsize": 8},
                            label_kwargs={"fontsize": 8})
    finally:
        root.level = level
    fig.text(0.98, 0.98, "posterior of the calibrated parameters\n(5 %, 50 %, 95 % dashed)", ha="right", va="top",
             fontsize=10)  # the empty upper triangle
    fig.savefig(path, dpi=60 if samples.shape[1] > 4 else 90)  # a 7 x 7 corner at 90 dpi is 0.8 MB
    plt.close(fig)


def _predictive_plot(result: PosteriorResult, path: Path) -> None:
    from matplotlib.figure import Figure

    rows = list(result.predictive.itertuples())
    fig = Figure(figsize=(4.2 * len(rows), 3.4), dpi=110)
    for i, r in enumerate(rows):
        ax = fig.add_subplot(1, len(rows), i + 1)
        label, unit = r.label, r.unit
        ax.errorbar([0], [r.predictive_median], yerr=[[r.predictive_median - r.predictive_low90],
                                                      [r.predictive_high90 - r.predictive_median]],
                    fmt="o", capsize=6, label="posterior predictive (median, 90 %)")
        ax.axhline(r.target, color="k", ls="--", label="target")
        ax.axhspan(r.target * (1 - r.tolerance), r.target * (1 + r.tolerance), color="0.85", label="tolerance")
        ax.set_xticks([])
        ax.set_ylabel(f"{label} ({unit})")
        ax.set_title(f"{label}: {r.within_tolerance:.0%} of draws within tolerance", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def _profile_plot(samples: pd.DataFrame, experiment: Experiment, pair: tuple[str, str, float], path: Path) -> None:
    """How the strongest-correlated pair compensates: the second parameter's posterior median and
    90 % band in bins of the first."""
    from matplotlib.figure import Figure

    a, b = (experiment.space[n] for n in pair[:2])
    x, y = samples[a.label].to_numpy(), samples[b.label].to_numpy()
    log = a.scale == "log"
    edges = np.geomspace(x.min(), x.max(), 13) if log else np.linspace(x.min(), x.max(), 13)
    mids, med, lo, hi = [], [], [], []
    for left, right in zip(edges[:-1], edges[1:], strict=True):
        inside = y[(x >= left) & (x <= right)]
        if len(inside) >= 20:
            mids.append(math.sqrt(left * right) if log else 0.5 * (left + right))
            lo_, med_, hi_ = np.percentile(inside, [5, 50, 95])
            med.append(med_), lo.append(lo_), hi.append(hi_)
    fig = Figure(figsize=(5.5, 3.8), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    ax.fill_between(mids, lo, hi, alpha=0.3, label="90 % of the posterior")
    ax.plot(mids, med, "o-", label="median")
    ax.set_xlabel(a.label)
    ax.set_ylabel(b.label)
    if log:
        ax.set_xscale("log")
    if b.scale == "log":
        ax.set_yscale("log")
    ax.set_title(f"the strongest compensation: correlation {pair[2]:+.2f}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def _add_to_calibrated(path: Path, experiment: Experiment, result: PosteriorResult) -> None:
    """A ``[posterior]`` table in calibrated.toml (replaced if there is one): median and 90 % interval
    of every parameter, and the parameters the data do not identify."""
    import tomlkit

    doc = tomlkit.parse(path.read_text())
    table = tomlkit.table().comment("calib posterior: median and 90 % interval of each parameter, experiment's units")
    for r in result.summary.itertuples():
        entry = tomlkit.inline_table()
        entry.update({"median": float(r.median), "interval90": [float(r.low90), float(r.high90)]})
        table.add(r.parameter, entry)
    table.add("not_identified", [str(r.parameter) for r in result.summary.itertuples() if not r.identified])
    if "posterior" in doc:
        del doc["posterior"]
    doc.add("posterior", table)
    atomic_write_text(path, tomlkit.dumps(doc))
