"""What limits each parameter's band: the width budget of a posterior.

A posterior's 90 % interval is wide for one of four reasons, and each calls for different work:

* **the tests' structure**: the observables do not depend on the parameter, or depend on it only
  through a combination with others (two observables can pin at most two directions of four);
  only another test helps;
* **the emulators**: a GP fitted to a few dozen runs is uncertain between them; more runs help;
* **the target's own uncertainty**: a measurement's (``[measured.uncertainty]``), or a simulated
  target's scatter (a twin, a stand-in: one draw, not the mean); a mean of replicates, or an
  instrument's average, helps;
* **the runs' scatter**: a tiny deck's run-to-run scatter; a finer preset or more replicates help.

``width_budget`` samples the posterior again with each of the last three switched off in turn
(``posterior.SOURCES``), and with all three off (to a floor of ``FLOOR`` in log units, a 1 %
match, since a likelihood without any variance is a delta): a parameter still wide then is not
seen by these tests at all.  Beside the samples, a linearised (Fisher) count: the sensitivities of
the terms to the coded parameters at the posterior's median, over each term's standard deviation,
give the information matrix; its eigenvectors whose information exceeds the uniform prior's (a
variance of 1/3 in coded units) are the directions the observables see, each named as its
combination of parameters.

Written by ``calib posterior`` into ``posterior.json`` (``width_budget``) and drawn in
``posterior_budget.png`` (``report.posterior.plot_budget``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .posterior import NOT_IDENTIFIED_WIDTH, SOURCES, PosteriorResult, sample

#: the standard deviation (log units: 1 %) left in each term with every source switched off
FLOOR = 0.01
#: the budget's cases: label, the sources switched off, the floor
CASES = (
    ("as is", frozenset(), 0.0),
    ("emulators exact", frozenset({"emulators"}), 0.0),
    ("target exact", frozenset({"target"}), 0.0),
    ("runs without scatter", frozenset({"runs"}), 0.0),
    ("every source off", frozenset(SOURCES), FLOOR),
)
#: what each single switch-off is called in a verdict
LIMITED_BY = {
    "emulators exact": "the emulators",
    "target exact": "the target's scatter",
    "runs without scatter": "the runs' scatter",
}
#: the uniform prior's precision on [-1, 1] (its variance is 1/3)
PRIOR_PRECISION = 3.0
#: a component of a seen direction at least this large is named in its combination
NAMED_COMPONENT = 0.25
#: a switch-off that narrows a band to below this share of its width as is names the source
NARROWS = 0.8


@dataclass
class Budget:
    #: per parameter (rows), the 90 % width as a fraction of its range in each case (columns, in
    #: ``CASES`` order), and the linearised width
    widths: pd.DataFrame
    #: per parameter, what limits its band (a sentence)
    verdicts: dict[str, str]
    #: the directions the observables see: per direction its components (coded units), its
    #: information over the prior's, and its linearised width against the prior's
    directions: list[dict]
    terms: int
    notes: list[str] = field(default_factory=list)

    @property
    def seen(self) -> int:
        return len(self.directions)

    def to_dict(self) -> dict:
        return {
            "cases": [c for c, _, _ in CASES],
            "floor_log_units": FLOOR,
            "widths": {
                p: {c: float(v) for c, v in row.items()} for p, row in self.widths.iterrows()
            },
            "verdicts": self.verdicts,
            "directions_seen": self.directions,
            "likelihood_terms": self.terms,
            "notes": self.notes,
        }


def _widths(chain: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(chain, [5, 95], axis=0)
    return (hi - lo) / 2.0


def fisher(result: PosteriorResult, at: np.ndarray, step: float = 1e-3) -> np.ndarray:
    """The information matrix of the likelihood's terms at the coded point ``at``: the terms'
    central-difference sensitivities over their standard deviation there (emulator, runs and
    target together, as the posterior counts them)."""
    k = len(at)
    rows = []
    for term in result.terms.values():
        em = term.emulator
        grad = np.empty(k)
        for j in range(k):
            e = np.zeros(k)
            e[j] = step
            hi, _ = em.predict((at + e)[None], with_std=False)
            lo, _ = em.predict((at - e)[None], with_std=False)
            grad[j] = (hi[0] - lo[0]) / (2 * step)
        _, latent = em.predict(at[None])
        var = latent[0] ** 2 + term.variance
        rows.append(grad / math.sqrt(var))
    J = np.array(rows)
    return J.T @ J


def seen_directions(info: np.ndarray, names: list[str]) -> list[dict]:
    """The eigenvectors of ``info`` whose information exceeds the prior's, strongest first."""
    values, vectors = np.linalg.eigh(info)
    out = []
    for i in np.argsort(values)[::-1]:
        if values[i] <= PRIOR_PRECISION:
            break
        v = vectors[:, i]
        v = v * np.sign(v[np.argmax(np.abs(v))])
        out.append(
            {
                "components": {n: float(c) for n, c in zip(names, v, strict=True)},
                "combination": combination(v, names),
                "information_over_prior": float(values[i] / PRIOR_PRECISION),
                # the linearised posterior's spread along it over the prior's
                "width_over_prior": float(
                    math.sqrt(PRIOR_PRECISION / (values[i] + PRIOR_PRECISION))
                ),
            }
        )
    return out


def combination(v: np.ndarray, names: list[str]) -> str:
    """``+0.82 cohesion_energy_density -0.55 rolling_friction``: the components that matter."""
    order = np.argsort(np.abs(v))[::-1]
    return " ".join(f"{v[j]:+.2f} {names[j]}" for j in order if abs(v[j]) >= NAMED_COMPONENT)


def width_budget(
    result: PosteriorResult,
    *,
    steps: int = 10000,
    burn: int = 2000,
    seed: int = 0,
    walkers: int | None = None,
) -> Budget:
    """Sample ``result``'s likelihood once per case of ``CASES`` (the first is ``result`` itself)
    and count the directions its terms see."""
    names = result.names
    terms = result.terms
    targets = {t: term.target for t, term in terms.items()}
    noise = {t: term.runs_noise for t, term in terms.items()}
    target_noise = {t: term.target_noise for t, term in terms.items()}
    notes = []
    columns = {}
    for label, off, floor in CASES:
        if not off:
            chain = result.coded
        else:
            chain, _, tau = sample(
                result.emulators,
                targets,
                noise,
                target_noise,
                len(names),
                walkers=walkers,
                steps=steps,
                burn=burn,
                seed=seed,
                off=off,
                floor=floor,
            )
            if not math.isfinite(tau) or steps - burn < 50 * tau:
                notes.append(
                    f"{label}: the chains are short against their autocorrelation time "
                    f"({tau:.0f} steps); give more --steps for a stable width"
                )
        columns[label] = _widths(chain)
    info = fisher(result, np.median(result.coded, axis=0))
    cov = np.linalg.inv(info + PRIOR_PRECISION * np.eye(len(names)))
    columns["linearised"] = 1.6449 * np.sqrt(np.diag(cov))
    widths = pd.DataFrame(columns, index=names)
    directions = seen_directions(info, names)
    if len(directions) < len(names):
        notes.append(
            f"the {len(terms)} likelihood term(s) see {len(directions)} of the {len(names)} "
            "directions of the parameter space (linearised at the posterior's median)"
            + (
                ": the rest is beyond these tests, whatever the noise"
                if len(terms) < len(names)
                else ""
            )
        )
    return Budget(widths, verdicts(widths), directions, len(terms), notes)


def verdicts(widths: pd.DataFrame) -> dict[str, str]:
    """Per parameter, what limits its band, from its widths in each case."""
    out = {}
    for name, row in widths.iterrows():
        now = row["as is"]
        if now < NOT_IDENTIFIED_WIDTH:
            out[name] = f"identified ({now:.0%} of its range)"
            continue
        if row["every source off"] >= NOT_IDENTIFIED_WIDTH:
            out[name] = (
                f"structurally unidentified by these tests: {row['every source off']:.0%} of its "
                f"range with every source off (as is {now:.0%})"
            )
            continue
        single = {c: row[c] for c in LIMITED_BY}
        best = min(single, key=single.get)
        if single[best] <= NARROWS * now:
            out[name] = (
                f"limited most by {LIMITED_BY[best]}: {now:.0%} of its range as is, "
                f"{single[best]:.0%} with {best}"
            )
        else:
            out[name] = (
                f"limited by the sources together: no one of them narrows it much alone, "
                f"{row['every source off']:.0%} of its range with all off (as is {now:.0%})"
            )
    return out
