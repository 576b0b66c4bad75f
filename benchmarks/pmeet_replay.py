"""How well P(meet) foretold each proposal's outcome, replayed on kept calibration workspaces.

    python benchmarks/pmeet_replay.py DIR [DIR ...] [--noise calib-runs/X/noise]

Each DIR is a ``benchmarks/calibration.py --keep`` directory; every space-filling or feasibility
workspace in it (``sf*``, ``feas*``) is replayed.  For each proposed run, the surrogates are fitted
again to the finished runs before it, as the loop fitted them, and P(meet) at the proposed point is
compared with what the run did (met every tolerance or not), for these surrogates (fitted to the
runs of the iterations before the proposal's: the ``measured`` one gives the P the loop recorded
when it ran with those replicates):

* ``fitted``: white noise fitted to the runs, no widening (the loop's surrogate without its
  leave-one-out widening);
* ``widened``: the same, latent variance widened by its leave-one-out factor (``loo_inflation``);
* ``measured``: white noise fixed at the scatter of ``calib noise``'s replicates (``--noise``: a
  workspace with a ``noise.json``, such as the calibration benchmark's ``--noise-seeds`` one), their
  CV at the target's value, and widened (the loop with replicates in its workspace);
* ``absolute``: as ``measured``, but the replicates' standard deviation itself (their CV at their
  own mean), the choice the loop did not make.

Printed per surrogate: the mean P against the share of proposals that met, the Brier score (a
constant guess at the share scores share x (1 - share)), and the z-scores of the proposed runs'
BFE and bulk density against the surrogate's predictive mean and standard deviation (a predictive
distribution that is honest gives a median |z| of 0.67).  No simulation is run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from calib.calibrate.objective import verdict
from calib.calibrate.proposals import Surrogate, meet_probability
from calib.config.experiment import load_experiment
from calib.runs.workspace import read_result
from calib.study import trial as trials
from calib.study.artefacts import replicate_scatter, responses_table


def replay(root: Path, noise: Path | None) -> list[dict]:
    rows = []
    for ws in sorted([*root.glob("sf[0-9]*"), *root.glob("feas[0-9]*")]):
        strategy = "space-filling" if ws.name.startswith("sf") else "feasibility"
        t = ws.name.lstrip("sfea")
        exp = load_experiment(root / f"twin{t}-{strategy}")
        targets, tol = trials.targets(exp), dict(exp.tolerances)
        h = pd.read_csv(ws / "history.csv")
        Y = responses_table(
            exp, [[read_result(ws / "runs" / rid) or {"status": "failed"}] for rid in h["run_id"]]
        )
        X = h[[f"coded_{n}" for n in exp.space.names]].to_numpy()
        ok = (h["status"] == "ok").to_numpy()
        variants = {"fitted": Surrogate(0, widen=False), "widened": Surrogate(0)}
        if noise is not None:
            variants["measured"] = Surrogate(0, noise=replicate_scatter(exp, noise, targets))
            variants["absolute"] = Surrogate(0, noise=replicate_scatter(exp, noise))
        for n in range(len(h)):
            if h["source"].iloc[n] == "screening":
                continue
            before = ok & (h["iteration"].to_numpy() < h["iteration"].iloc[n])  # what the loop had
            row = {
                "dir": root.name,
                "workspace": ws.name,
                "run": n + 1,
                "met": bool(h["meets_targets"].iloc[n]),
            }
            for name, surrogate in variants.items():
                surrogate.fit(X[before], Y[before].to_numpy(), list(Y.columns))
                names = [c for c in Y.columns if c in surrogate.models_]
                row[f"p_{name}"] = float(
                    meet_probability(
                        surrogate, names, verdict(exp, names, targets, tol), X[n : n + 1], seed=0
                    )[0]
                )
                if ok[n]:
                    mean, std = surrogate.predict_std(X[n : n + 1], names)
                    for c, m, s in zip(names, mean[0], std[0], strict=True):
                        if c in ("bfe_mJ", "bulk_density_g_ml"):
                            row[f"z_{c}_{name}"] = float((Y[c].iloc[n] - m) / s)
            rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument(
        "--noise",
        type=Path,
        default=None,
        help="a workspace holding calib noise's noise.json and runs",
    )
    ap.add_argument("--csv", type=Path, default=None, help="write the per-proposal table here")
    args = ap.parse_args()
    df = pd.DataFrame([r for d in args.dirs for r in replay(d, args.noise)])
    if args.csv:
        df.to_csv(args.csv, index=False)
    share = df["met"].mean()
    print(
        f"{len(df)} proposals in {len(df.groupby(['dir', 'workspace']))} calibrations; "
        f"{share:.0%} met every tolerance "
        f"(a constant guess of that share: Brier {share * (1 - share):.3f})"
    )
    for name in ("fitted", "widened", "measured", "absolute"):
        if f"p_{name}" not in df:
            continue
        p = df[f"p_{name}"]
        z = {c: df[f"z_{c}_{name}"].abs().median() for c in ("bfe_mJ", "bulk_density_g_ml")}
        print(
            f"{name:>9}: mean P(meet) {p.mean():.2f} against {share:.2f} met; "
            f"Brier {((p - df['met']) ** 2).mean():.3f}; "
            f"median |z| BFE {z['bfe_mJ']:.2f}, bulk density {z['bulk_density_g_ml']:.2f} "
            "(honest: 0.67)"
        )


if __name__ == "__main__":
    main()
