"""Validation on held-out tests: calibrate on the FT4, predict the heap, the shear cell and the
compressibility test, and count how often the twin's own values fall inside the prediction.

    python benchmarks/validation.py [--twins 6] [--seed 500] [--samples 8] [--replicates 4]
                                    [--jobs 2] [--root DIR] [--only SEED ...] [--with-shear]
                                    [--no-prior] [--again]

Twin k (seed ``--seed + k``) draws a truth uniformly in the quickstart's box (Hertz bi-spheres:
friction, wall friction, rolling friction, cohesion) and measures it on every rig: ``calib twin``
of ``experiments/quickstart`` (the FT4 BFE test) and, at the same truth (``--set``), of
``experiments/quickstart_heap``, ``quickstart_shear_cell`` and ``quickstart_compressibility``,
each the mean of ``--replicates`` K insertion seeds (the held-out values are these means, as an
instrument's average of K tests).  The FT4 twin is then calibrated as the quickstart tutorial does
(``calib optimise``, ``calib noise --seeds 4 --at best``, ``calib posterior``), and ``calib
predict`` runs each held-out rig at ``--samples`` N points of the posterior (draw seed 0) and two
replicates at its median.  Per (twin, observable): the twin's value, the 90 % predictive interval,
whether the value lies inside it, and whether it lies inside the interval widened for the runs'
own scatter (every sample runs at one insertion seed, so its spread holds the parameters' share
only; a K-test mean differs from that seed's realisation by the runs' scatter times
sqrt(1 + 1/K)).  Beside it, once for all twins, the prior predictive (``calib predict
experiments/quickstart <rig> --prior``, N points uniform in the box): the ratio of the two widths
says how much the FT4 calibration told about each held-out observable.  Goal: 80-98 % of the
pairs inside.

``--with-shear`` adds the variant: each twin calibrated on its FT4 and shear-cell measurements
together (one experiment of two ``[[measurements]]``, as ``experiments/quickstart_joint`` is
written), predicting the heap; the page sets its heap interval beside the FT4-alone one, with the
ratio of their widths: does adding a test narrow the prediction of another?

Resumable across sittings: each twin's workspace is exported after every stage to
``benchmarks/results/validation/ws_<seed>.tar.gz`` (``calib export``: specs, results and curves)
and imported into a workspace without runs, so a later call, on this machine or a fresh clone,
reruns no finished simulation; its rows go to ``benchmarks/results/validation.csv`` as each twin
finishes.  ``--again`` rebuilds ``benchmarks/results/validation.md`` from that table alone.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pandas as pd
import tomlkit
import tomllib

from calib.cli import main as calib
from calib.runs.workspace import atomic_write_csv, atomic_write_text
from calib.study.predict import Z90

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
KEPT = RESULTS / "validation"
TABLE = RESULTS / "validation.csv"
SOURCE = "quickstart"
#: the held-out experiments and the observables counted (each rig's plotted ones: the heap's
#: angle, the yield locus' point at 2 kPa and its pre-shear, the compressibility at 6 and 15 kPa;
#: its other points follow these closely and would weigh one test many times)
OBSERVABLES = {
    "quickstart_heap": ("angle_of_repose_deg",),
    "quickstart_shear_cell": ("shear_stress_kPa_at_2000Pa", "preshear_shear_stress_kPa"),
    "quickstart_compressibility": (
        "compressibility_pct_at_6000Pa",
        "compressibility_pct_at_15000Pa",
    ),
}
HELD_OUT = tuple(OBSERVABLES)
SHEAR, HEAP = "quickstart_shear_cell", "quickstart_heap"


def step(argv: list[str], what: str) -> None:
    code = calib([str(a) for a in argv])
    if code != 0:
        raise SystemExit(f"{what} ended with exit code {code}: {' '.join(map(str, argv))}")


def keep(ws: Path, name) -> None:
    """Export the workspace to ``KEPT/ws_<name>.tar.gz``."""
    KEPT.mkdir(parents=True, exist_ok=True)
    step(["export", ws, KEPT / f"ws_{name}.tar.gz"], "calib export")


def truth_sets(twin: Path) -> list[str]:
    """``--set NAME=VALUE`` of the FT4 twin's truth (experiment units)."""
    truth = tomllib.loads((twin / "truth.toml").read_text())["parameters"]
    out = []
    for name, value in truth.items():
        out += ["--set", f"{name}={value!r}"]
    return out


def measure_twins(seed: int, args) -> Path:
    """The twins of ``seed`` on every rig (each resumed from the kept archive); returns the
    directory that holds them."""
    root = args.root
    ws, twins = root / f"ws_{seed}", root / f"twin_{seed}"
    kept = KEPT / f"ws_{seed}.tar.gz"
    if kept.is_file() and not (ws / "runs").is_dir():
        step(["import", kept, ws], "calib import")
    common = ["--workspace", ws, "--no-progress"]
    k = ["--replicates", args.replicates]
    ft4 = twins / SOURCE
    if not (ft4 / "experiment.toml").is_file():
        step(
            ["twin", REPO / "experiments" / SOURCE, "--seed", seed, "--out", ft4, *k, *common],
            "twin",
        )
        keep(ws, seed)
    for name in HELD_OUT:
        if not (twins / name / "experiment.toml").is_file():
            step(
                ["twin", REPO / "experiments" / name, *truth_sets(ft4), "--out", twins / name, *k]
                + common,
                f"twin of {name}",
            )
            keep(ws, seed)
    return twins


def one_twin(seed: int, args) -> list[dict]:
    """Calibration on the FT4 alone, predicting every held-out rig."""
    twins = measure_twins(seed, args)
    return calibrate_and_predict(
        seed, twins / SOURCE, args.root / f"ws_{seed}", HELD_OUT, "ft4", args
    )


def with_shear(seed: int, args) -> list[dict]:
    """The variant: calibration on the FT4 and the shear cell together, predicting the heap (its
    own workspace and archive, ``ws_<seed>_shear``)."""
    twins = measure_twins(seed, args)
    ws = args.root / f"ws_{seed}_shear"
    kept = KEPT / f"ws_{seed}_shear.tar.gz"
    if kept.is_file() and not (ws / "runs").is_dir():
        step(["import", kept, ws], "calib import")
    exp = ft4_and_shear(twins, args.root / f"ft4_shear_{seed}")
    return calibrate_and_predict(seed, exp, ws, (HEAP,), "ft4+shear", args)


def calibrate_and_predict(
    seed: int, exp: Path, ws: Path, held_out: tuple[str, ...], label: str, args
) -> list[dict]:
    """Calibrate the experiment ``exp`` in ``ws`` as the quickstart tutorial does, then predict
    each ``held_out`` twin of ``seed``: one row per (held-out observable), its calibration
    ``label``ed.  Each stage is kept in ``ws``'s archive as it ends."""
    twins = args.root / f"twin_{seed}"
    common = ["--workspace", ws, "--no-progress"]
    jobs = ["--jobs", args.jobs]
    name = ws.name.removeprefix("ws_")
    if not (ws / "calibrated.toml").is_file():
        step(["optimise", exp, *jobs, *common], "calib optimise")
        keep(ws, name)
    if not (ws / "noise.json").is_file():
        step(["noise", exp, "--seeds", 4, "--at", "best", *jobs, *common], "calib noise")
        keep(ws, name)
    if not (ws / "posterior.csv").is_file():
        step(["posterior", exp, "--workspace", ws], "calib posterior")
    rows = []
    truth = tomllib.loads((twins / SOURCE / "truth.toml").read_text())["parameters"]
    for target in held_out:
        argv = ["predict", exp, twins / target, "--samples", args.samples, "--replicates", 2]
        step([*argv, *jobs, *common], f"calib predict {target}")
        keep(ws, name)
        record = json.loads((ws / "predict" / target / "predictive.json").read_text())
        for obs in OBSERVABLES[target]:
            e = record["observables"][obs]
            if "measured" not in e or not e["predictive"].get("n"):
                continue
            p, sigma = e["predictive"], e["runs"]["std"]
            half = 0.5 * p["width90"]
            centre = 0.5 * (p["low90"] + p["high90"])
            widened = math.sqrt(half**2 + (Z90 * sigma) ** 2 * (1 + 1 / args.replicates))
            rows.append(
                {
                    "twin": seed,
                    "calibration": label,
                    **{f"truth_{n}": v for n, v in truth.items()},
                    "rig": target,
                    "observable": obs,
                    "unit": e["unit"],
                    "measured": e["measured"],
                    "median": p["median"],
                    "low90": p["low90"],
                    "high90": p["high90"],
                    "runs_std": sigma,
                    "inside": p["low90"] <= e["measured"] <= p["high90"],
                    "inside_widened": abs(e["measured"] - centre) <= widened,
                    "samples_ok": p["n"],
                }
            )
    return rows


def ft4_and_shear(twins: Path, out: Path) -> Path:
    """The twin's FT4 and shear-cell measurements as one experiment of two ``[[measurements]]``
    (as ``experiments/quickstart_joint`` is written): the variant's calibration.  Its box,
    material and FT4 settings are the FT4 twin's; the shear cell's settings, data, uncertainty
    and tolerance come from the shear cell's twin."""
    doc = tomlkit.parse((twins / SOURCE / "experiment.toml").read_text())
    shear = tomlkit.parse((twins / SHEAR / "experiment.toml").read_text())
    out.mkdir(parents=True, exist_ok=True)
    doc["name"] = f"{doc['name']}_ft4_shear"
    doc["description"] = "A validation twin calibrated on its FT4 and shear-cell measurements"
    measurements = tomlkit.aot()
    for name, source, rig in (("ft4", doc, None), ("shear", shear, "shear_cell")):
        m = tomlkit.table()
        m["name"] = name
        if rig:
            m["rig"] = rig
            m[rig] = source[rig]
        measured = source["measured"]
        if "curve" in measured:
            curve = f"{name}_{measured['curve']}"
            src = twins / (SOURCE if rig is None else SHEAR) / str(measured["curve"])
            (out / curve).write_bytes(src.read_bytes())
            measured["curve"] = curve
        m["measured"] = measured
        if rig:
            m["targets"] = source["targets"]
        measurements.append(m)
    del doc["measured"]
    doc["measurements"] = measurements
    # a trial runs both decks, each under the experiment's one time-out: the longer of the two
    if "timeout_s" in doc or "timeout_s" in shear:
        doc["timeout_s"] = max(float(t.get("timeout_s", 0)) for t in (doc, shear))
    atomic_write_text(out / "experiment.toml", tomlkit.dumps(doc))
    return out


def prior_widths(args) -> dict[tuple[str, str], float]:
    """The prior predictive's 90 % width of each held-out observable (one run set for every
    twin: the points are drawn from the box, the same for all)."""
    ws = args.root / "prior"
    kept = KEPT / "ws_prior.tar.gz"
    if kept.is_file() and not (ws / "runs").is_dir():
        step(["import", kept, ws], "calib import")
    out = {}
    for name in HELD_OUT:
        argv = ["predict", REPO / "experiments" / SOURCE, REPO / "experiments" / name, "--prior"]
        argv += ["--samples", args.samples, "--replicates", 0, "--jobs", args.jobs]
        step([*argv, "--workspace", ws, "--no-progress"], f"prior predictive of {name}")
        step(["export", ws, kept], "calib export")
        record = json.loads((ws / "predict" / name / "prior_predictive.json").read_text())
        for obs, e in record["observables"].items():
            if e["predictive"].get("n"):
                out[(name, obs)] = e["predictive"]["width90"]
    return out


def page(everything: pd.DataFrame) -> str:
    if "calibration" not in everything:
        everything = everything.assign(calibration="ft4")
    table = everything[everything["calibration"] == "ft4"]
    n = len(table)
    twins = sorted(table["twin"].unique())
    lines = [
        "`python benchmarks/validation.py`: quickstart twins calibrated on the FT4 alone (tiny "
        "preset), their heap, shear cell and compressibility predicted with `calib predict`; "
        "the held-out values are K-test means of each twin. `--again` rebuilds this page from "
        "`benchmarks/results/validation.csv`.",
        "",
        f"Twins measured: {len(twins)} ({', '.join(map(str, twins))}); (twin, observable) pairs: "
        f"{n}.",
        "",
        f"- inside the 90 % predictive interval: {int(table['inside'].sum())} of {n} "
        f"({table['inside'].mean():.0%})",
        f"- inside it widened for the runs' scatter: {int(table['inside_widened'].sum())} of {n} "
        f"({table['inside_widened'].mean():.0%})",
        "",
        "| observable | pairs | inside | inside (widened) | predictive / prior width (median) |",
        "|---|---|---|---|---|",
    ]
    for (rig, obs), g in table.groupby(["rig", "observable"], sort=False):
        ratio = g["width_ratio_to_prior"].median() if "width_ratio_to_prior" in g else math.nan
        shown = f"{ratio:.2f}" if math.isfinite(ratio) else "–"
        lines.append(
            f"| {rig}: {obs} | {len(g)} | {int(g['inside'].sum())} | "
            f"{int(g['inside_widened'].sum())} | {shown} |"
        )
    truths = [c for c in table.columns if c.startswith("truth_")]
    lines += ["", "The twins' truths (the quickstart's units):", ""]
    lines.append("| twin | " + " | ".join(c[len("truth_") :] for c in truths) + " |")
    lines.append("|---" * (len(truths) + 1) + "|")
    for twin, g in table.groupby("twin"):
        lines.append(f"| {twin} | " + " | ".join(f"{g[c].iloc[0]:.4g}" for c in truths) + " |")
    lines += [
        "",
        "Per pair:",
        "",
        "| twin | observable | measured | median [90 %] | inside |",
        "|---|---|---|---|---|",
    ]
    for r in table.itertuples():
        lines.append(
            f"| {r.twin} | {r.observable} | {r.measured:.4g} {r.unit} | {r.median:.4g} "
            f"[{r.low90:.4g}, {r.high90:.4g}] | {'yes' if r.inside else 'no'} |"
        )
    both = everything[everything["rig"] == HEAP].pivot_table(
        index="twin",
        columns="calibration",
        values=["low90", "high90", "measured", "inside"],
        aggfunc="first",
    )
    if "ft4+shear" in everything["calibration"].values:
        lines += [
            "",
            "## Does adding the shear cell narrow the heap's prediction?",
            "",
            "`--with-shear`: the same twins calibrated on the FT4 and the shear cell together "
            "(`calib optimise` of one experiment with both measurements, `calib noise --seeds 4 "
            "--at best`, `calib posterior`), predicting the heap's angle.",
            "",
            "| twin | measured | FT4 alone: 90 % | inside | FT4 + shear cell: 90 % | inside | "
            "width ratio |",
            "|---|---|---|---|---|---|---|",
        ]
        for twin, r in both.iterrows():
            if pd.isna(r.get(("low90", "ft4+shear"))) or pd.isna(r.get(("low90", "ft4"))):
                continue
            w = {c: r[("high90", c)] - r[("low90", c)] for c in ("ft4", "ft4+shear")}
            lines.append(
                f"| {twin} | {r[('measured', 'ft4')]:.4g} | [{r[('low90', 'ft4')]:.4g}, "
                f"{r[('high90', 'ft4')]:.4g}] | {'yes' if r[('inside', 'ft4')] else 'no'} | "
                f"[{r[('low90', 'ft4+shear')]:.4g}, {r[('high90', 'ft4+shear')]:.4g}] | "
                f"{'yes' if r[('inside', 'ft4+shear')] else 'no'} | "
                f"{w['ft4+shear'] / w['ft4']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def run(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--twins", type=int, default=6)
    ap.add_argument("--seed", type=int, default=500)
    ap.add_argument("--only", type=int, nargs="+", help="these twin seeds only")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--replicates", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--root", type=Path, default=REPO / "calib-runs" / "validation")
    ap.add_argument("--no-prior", action="store_true", help="leave the prior predictive out")
    ap.add_argument(
        "--with-shear",
        action="store_true",
        help="also calibrate each twin on the FT4 and the shear cell, and predict its heap",
    )
    ap.add_argument("--again", action="store_true", help="the page from the kept table, no runs")
    args = ap.parse_args(argv)
    table = pd.read_csv(TABLE) if TABLE.is_file() else pd.DataFrame()
    if len(table) and "calibration" not in table:
        table.insert(1, "calibration", "ft4")  # the table before the variant: FT4 alone
    if not args.again:
        seeds = args.only or [args.seed + k for k in range(args.twins)]
        stages = [("ft4", one_twin)] + ([("ft4+shear", with_shear)] if args.with_shear else [])
        for seed in seeds:
            for label, stage in stages:
                done = (
                    set(zip(table["twin"], table["calibration"], strict=True))
                    if len(table)
                    else set()
                )
                if (seed, label) in done:
                    continue
                rows = pd.DataFrame(stage(seed, args))
                table = pd.concat([table, rows], ignore_index=True)
                atomic_write_csv(TABLE, table)
        if not args.no_prior:
            widths = prior_widths(args)
            table["prior_width90"] = [
                widths.get((r.rig, r.observable), math.nan) for r in table.itertuples()
            ]
            table["width_ratio_to_prior"] = (table["high90"] - table["low90"]) / table[
                "prior_width90"
            ]
            atomic_write_csv(TABLE, table)
    if not len(table):
        raise SystemExit(f"no twin in {TABLE}: run without --again")
    text = page(table)
    (RESULTS / "validation.md").write_text(text)
    print(text)


if __name__ == "__main__":
    run()
