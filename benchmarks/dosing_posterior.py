"""The paper's two powders in the dosing wheel through their posteriors: do they dose differently
beyond what their calibrations leave open, and which of the paper's four findings show?

    python benchmarks/dosing_posterior.py [--preset tiny] [--samples 8] [--replicates 2]
                                          [--sphere-radius-mm R] [--jobs 2] [--root DIR]
                                          [--again]

For each of ``experiments/powder1_free_flowing`` and ``experiments/powder2_cohesive`` (EEPA
bi-spheres, FT4 BFE and bulk density, tiny calibration preset), in the workspace ROOT/<powder>:

1. the calibration, ``calib optimise``; the replicate noise at its best point, ``calib noise
   --seeds 8 --at best``; the posterior, ``calib posterior`` (each skipped when its file exists);
2. ``calib dosing predict --samples N --replicates K --preset P``: the dosing wheel at N points of
   the posterior (seed 0) and K insertion seeds at its median, every run analysed as ``calib
   dosing analyse`` does; and with ``--prior --samples M`` (``--prior-samples``), M points
   uniform in the experiment's box, whose spread the posterior's is measured against;
3. ``calib dosing compare`` of the two predictions: per figure, each powder's median and 90 %
   interval over its samples, the deck's own scatter (the replicates' standard deviation), whether
   the intervals overlap, and a permutation test of the difference of the means (differ at
   p < 0.05).

The paper's four findings (section 3) are then read off the comparison: the cohesive powder's
bottom dose unit loses less of its mass on its first pass (-21.9 % against -26.6 %), its flow is
more abrupt (a higher coefficient of variation of the outlet's flow rate), it covers a larger floor
area, and its compressive force per mass is higher in the top layer H4.  A finding is
*reproduced* when the two powders differ in its sense, *refuted* when they differ the other way,
*not resolved* when they do not differ, and *beyond this scale* when the dose unit of a
finding empties on its first pass in every sample of both powders (the tiny deck's pockets hold a
few bodies).

With ``--samples 0`` (the quick preset, whose EEPA runs cost tens of CPU-minutes each) only the
replicates at each posterior median run, and the powders are compared over the insertion seeds
alone: per figure, each powder's seeds, their mean and standard deviation, and a two-sample t-test
(pooled variance) of the difference, counted as beyond the seeds' scatter at p < 0.05.  The
dosing wheel runs the calibration's particle size (1 mm spheres) unless ``--sphere-radius-mm R``
says otherwise (0.7 is the quick preset's own, its 3000 bodies); each size's tables are kept
apart (``<preset>`` for the preset's size, ``<preset>_r<R>mm`` for another), and the page
compares the powders at every size kept and, powder by powder, each size against the preset's.

Each powder's workspace is kept as ``benchmarks/results/dosing_posterior_<powder>.tar.gz``
(``calib export``: the calibration's and the dosing runs' specs, results, curves and figures, no
dumps), imported first into a workspace without runs; the predictions' tables are kept in
``benchmarks/results/dosing_posterior/<preset>/<powder>/``.  ``--again`` rebuilds the comparison
and the page from those tables alone, without LIGGGHTS.  Written:
``benchmarks/results/dosing_posterior_<preset>.md`` and its figure,
``docs/images/benchmarks/dosing_posterior_<preset>.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from calib.cli import main as calib
from calib.rigs import get_rig
from calib.rigs.presets import sphere_radius
from calib.study.dosing import ALPHA, compare_predictions, prediction_dir

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
FREE, COHESIVE = "powder1_free_flowing", "powder2_cohesive"
TINY = "tiny"  # both powders' calibration preset
KEPT = ("predictive.csv", "replicates.csv", "predictive.json")
PRIOR_KEPT = ("prior_predictive.csv", "prior_predictive.json")
#: the paper's findings: figure, the sense in which the cohesive powder's exceeds the free-flowing
#: one's (+1: higher), what the paper says
FINDINGS = [
    (
        "bin_1_reduction_pct",
        +1,
        "bottom dose unit (bin 1) loses less on its first pass: -21.9 % cohesive, -26.6 % free",
    ),
    ("flow_peakiness_cv", +1, "cohesive flow more abrupt: higher peaks in the outlet's flow rate"),
    ("floor_covered_area_mm2", +1, "cohesive powder covers a much larger floor area"),
    (
        "force_per_mass_H4_N_kg",
        +1,
        "cohesive force per mass higher in the top layer H4",
    ),
]


def size_dir(preset: str, sphere_radius_mm: float | None) -> str:
    """The name of a prediction's directory, as ``calib dosing predict`` names it: the preset's,
    with ``_r<R>mm`` when its spheres are not the preset's own (by default they are the
    calibration's, 1 mm)."""
    radius = sphere_radius(TINY) if sphere_radius_mm is None else 1e-3 * sphere_radius_mm
    settings = get_rig("dosing_wheel").settings(preset, sphere_radius=radius)
    return prediction_dir(Path(), preset, settings.sphere_radius).name.removeprefix("dosing_")


def step(argv: list[str], what: str) -> None:
    code = calib(argv)
    if code != 0:
        raise SystemExit(f"{what} ended with exit code {code}: {' '.join(argv)}")


def predict(powder: str, ws: Path, args) -> None:
    """The calibration, its noise and posterior, and the dosing prediction, each resumed."""
    exp = str(REPO / "experiments" / powder)
    kept = RESULTS / f"dosing_posterior_{powder}.tar.gz"
    if kept.is_file() and not (ws / "runs").is_dir():
        step(["import", str(kept), str(ws)], "import")
    common = ["--workspace", str(ws)]
    runs = [*common, "--jobs", str(args.jobs), "--no-progress"]
    if not (ws / "calibrated.toml").is_file():
        step(["optimise", exp, *runs], "calib optimise")
    if not (ws / "noise.json").is_file():
        step(["noise", exp, "--seeds", "8", "--at", "best", *runs], "calib noise")
    if not (ws / "posterior.csv").is_file():
        step(["posterior", exp, *common], "calib posterior")
    size = (
        []
        if args.sphere_radius_mm is None
        else ["--sphere-radius-mm", f"{args.sphere_radius_mm:g}"]
    )
    step(
        [
            "dosing",
            "predict",
            exp,
            "--samples",
            str(args.samples),
            "--replicates",
            str(args.replicates),
            "--preset",
            args.preset,
            *size,
            *runs,
        ],
        "calib dosing predict",
    )
    if args.prior_samples:
        prior = ["dosing", "predict", exp, "--prior", "--samples", str(args.prior_samples)]
        prior += ["--replicates", "0", "--preset", args.preset, *size, *runs]
        step(prior, "the prior predictive")
    step(["export", str(ws), str(kept)], "calib export")
    name = size_dir(args.preset, args.sphere_radius_mm)
    made = ws / "predict" / f"dosing_{name}"
    to = RESULTS / "dosing_posterior" / name / powder
    to.mkdir(parents=True, exist_ok=True)
    for name in (*KEPT, *(PRIOR_KEPT if args.prior_samples else ())):
        shutil.copy2(made / name, to / name)


def seeds_compared(a: pd.DataFrame, b: pd.DataFrame, labels: tuple[str, str]) -> pd.DataFrame:
    """Two sets of replicate runs figure by figure: each one's seeds, mean and standard deviation,
    and a two-sample t-test (pooled variance) of the difference of the means; ``beyond`` when
    p < ALPHA (NaN where a figure is constant or a set has fewer than two finished runs)."""
    rows = []
    sets = [t[t["status"] == "ok"] for t in (a, b)]
    for name, unit in get_rig("dosing_wheel").metrics_units.items():
        row: dict = {"metric": name, "unit": unit}
        values = []
        for label, t in zip(labels, sets, strict=True):
            v = t[name].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            values.append(v)
            row[f"{label} seeds"] = " / ".join(f"{x:.4g}" for x in v)
            row[f"{label} mean"] = float(v.mean()) if len(v) else math.nan
            row[f"{label} std"] = float(v.std(ddof=1)) if len(v) > 1 else math.nan
        va, vb = values
        # a t-test needs two runs a set and some scatter within them (a figure every seed of both
        # sets shares, such as a dose unit emptied on every pass, has none)
        within = len(va) >= 2 and len(vb) >= 2 and (np.ptp(va) > 0 or np.ptp(vb) > 0)
        if within:
            with warnings.catch_warnings():  # nearly equal seeds: scipy's precision note
                warnings.simplefilter("ignore", RuntimeWarning)
                row["p_value"] = float(stats.ttest_ind(va, vb, equal_var=True).pvalue)
            row["beyond"] = bool(row["p_value"] < ALPHA)
        else:
            row["p_value"], row["beyond"] = math.nan, None
        rows.append(row)
    return pd.DataFrame(rows)


#: figures that change with the particle size by their construction, not by the powder's flow: a
#: count of bodies (the powder's volume is kept, so (r_a / r_b)^3 of them), the floor area (grid
#: cells one particle diameter wide: a scattered deposit of one mass covers an area ~ 1 / d) and
#: the force per mass by layer (a layer's contact forces sum to about sigma V / d at a stress sigma,
#: so ~ 1 / d per mass)
SIZE_BOUND = {
    "bodies_out": "a count: scales with the cube of the size ratio",
    "floor_covered_area_mm2": "cells one diameter wide: scales with the size",
    **{
        f"force_per_mass_H{k}_N_kg": "a sum of contact forces: ~ 1/d at one stress"
        for k in range(1, 5)
    },
}


def seeds_page(preset: str, kept: Path) -> str:
    """The page of replicates-only runs: the powders at each particle size kept (the preset's own,
    ``<preset>``, and others, ``<preset>_r<R>mm``), and each powder at each other size against
    the preset's."""
    dirs = [kept / preset, *sorted(kept.glob(f"{preset}_r*mm"))]
    dirs = [d for d in dirs if any((d / p / "replicates.csv").is_file() for p in (FREE, COHESIVE))]

    def load(d: Path, p: str) -> tuple[pd.DataFrame, dict] | None:
        if not (d / p / "replicates.csv").is_file():
            return None
        return pd.read_csv(d / p / "replicates.csv"), json.loads(
            (d / p / "predictive.json").read_text()
        )

    first = next(r for d in dirs for p in (FREE, COHESIVE) if (r := load(d, p)))[1]
    k = len(first["replicate_seeds"])
    lines = [
        f"`python benchmarks/dosing_posterior.py --preset {preset} --samples 0 --replicates {k} "
        "--prior-samples 0 [--sphere-radius-mm R]`: each powder calibrated on the FT4 (tiny "
        "preset, 1 mm spheres; `calib optimise`, `calib noise --seeds 8 --at best`, `calib "
        f"posterior`), then the dosing wheel ({preset} preset, {first['speed_rpm']:g} rpm for "
        f"{first['time_s']:g} s) at its posterior median with {k} insertion seeds, at each "
        "sphere radius below (the powder's volume the same), one run per core of the shared "
        "2-core machine.  p is a two-sample t-test (pooled variance) of the difference of the "
        "means over the seeds; beyond: p < 0.05.  `--again` rebuilds this page from "
        f"`benchmarks/results/dosing_posterior/{preset}*/`.",
        "",
        "## Runs",
        "",
        "| powder | sphere radius | seeds ok | bodies dosed | CPU time a run | posterior median |",
        "|---|---|---|---|---|---|",
    ]
    for d in dirs:
        for p in (FREE, COHESIVE):
            if not (got := load(d, p)):
                continue
            t, rec = got
            med = ", ".join(f"{n} {v:.3g}" for n, v in rec["median_point"].items())
            lines.append(
                f"| {p} | {rec['sphere_radius_mm']:g} mm | {(t['status'] == 'ok').sum()} of "
                f"{len(t)} | {t['bodies_out'].median():.0f} | "
                f"{t['wall_time_s'].median() / 60:.0f} min | {med} |"
            )
            for row in t.itertuples():
                if row.status != "ok":
                    lines.append(f"\n- {p}, seed {row.insertion_seed} failed: {row.reason}")

    def table(c: pd.DataFrame, la: str, lb: str, bound: dict[str, str] | None = None) -> list[str]:
        out = [
            f"| figure | unit | {la}: seeds | mean ± std | {lb}: seeds | mean ± std | p | beyond |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for d in c.to_dict("records"):
            beyond = (
                "–"
                if d["beyond"] is None or d["beyond"] != d["beyond"]
                else ("yes" if d["beyond"] else "no")
            )
            if bound and d["metric"] in bound:
                beyond = f"not comparable ({bound[d['metric']]})"
            out.append(
                f"| {d['metric']} | {d['unit']} | {d[la + ' seeds']} | {d[la + ' mean']:.4g} ± "
                f"{d[la + ' std']:.2g} | {d[lb + ' seeds']} | {d[lb + ' mean']:.4g} ± "
                f"{d[lb + ' std']:.2g} | {d['p_value']:.2g} | {beyond} |"
            )
        return out

    for d in dirs:
        a, b = load(d, FREE), load(d, COHESIVE)
        if not (a and b):
            continue
        c = seeds_compared(a[0], b[0], (FREE, COHESIVE))
        c.to_csv(d / "compare_seeds.csv", index=False)
        size = a[1]["sphere_radius_mm"]
        lines += ["", f"## The two powders at their posterior medians, {size:g} mm spheres", ""]
        lines += table(c, FREE, COHESIVE)
    for p in (FREE, COHESIVE):
        base = load(dirs[0], p) if dirs and dirs[0].name == preset else None
        for d in dirs[1:] if base else []:
            if not (other := load(d, p)):
                continue
            la, lb = (f"{r['sphere_radius_mm']:g} mm" for r in (base[1], other[1]))
            c = seeds_compared(base[0], other[0], (la, lb))
            c.to_csv(d / p / "compare_sizes.csv", index=False)
            lines += ["", f"## {p} at two particle sizes", "", *table(c, la, lb, SIZE_BOUND)]
    return "\n".join(lines) + "\n"


def verdict(row: pd.Series, sense: int, everything_emptied: bool) -> str:
    if everything_emptied:
        return "beyond this scale"
    if row["differ"] is None or (isinstance(row["differ"], float) and math.isnan(row["differ"])):
        return "not measured"
    if not row["differ"]:
        return "not resolved"
    up = row[f"{COHESIVE} median"] > row[f"{FREE} median"]
    return "reproduced" if up == (sense > 0) else "refuted"


def page(preset: str, table: pd.DataFrame, kept: Path) -> str:
    t = table.set_index("metric")
    records = {p: json.loads((kept / p / "predictive.json").read_text()) for p in (FREE, COHESIVE)}
    samples = {p: pd.read_csv(kept / p / "predictive.csv") for p in (FREE, COHESIVE)}
    reps = {p: pd.read_csv(kept / p / "replicates.csv") for p in (FREE, COHESIVE)}
    r = records[FREE]
    lines = [
        f"`python benchmarks/dosing_posterior.py --preset {preset} --samples {r['samples']} "
        f"--replicates {len(r['replicate_seeds'])}`: each powder calibrated on the FT4 (tiny "
        "preset, `calib optimise`, `calib noise --seeds 8 --at best`, `calib posterior`), then "
        f"the dosing wheel ({preset} preset, {r['speed_rpm']:g} rpm for {r['time_s']:g} s) at "
        f"{r['samples']} points of its posterior (draw seed 0) and {len(r['replicate_seeds'])} "
        "insertion seeds at its median, on the shared 2-core machine. `--again` rebuilds this "
        f"page from `benchmarks/results/dosing_posterior/{preset}/`.",
        "",
        "## Runs",
        "",
        "| powder | samples ok | replicates ok | CPU time a run (median) | posterior median |",
        "|---|---|---|---|---|",
    ]
    for p in (FREE, COHESIVE):
        s, k = samples[p], reps[p]
        wall = pd.concat([s["wall_time_s"], k["wall_time_s"]]).median()
        med = ", ".join(f"{n} {v:.3g}" for n, v in records[p]["median_point"].items())
        lines.append(
            f"| {p} | {(s['status'] == 'ok').sum()} of {len(s)} | {(k['status'] == 'ok').sum()} "
            f"of {len(k)} | {wall:.0f} s | {med} |"
        )
    for p in (FREE, COHESIVE):
        for row in pd.concat([samples[p], reps[p]]).itertuples():
            if row.status != "ok":
                lines.append(f"\n- {p}, run {row.run_id} failed: {row.reason}")
    lines += [
        "",
        "## The figures, powder by powder",
        "",
        "Median and 90 % interval over the posterior samples; the deck's own scatter is the "
        "standard deviation of the replicates at the posterior median; p is the permutation "
        "test's two-sided p-value of the difference of the means.",
        "",
        f"| figure | unit | {FREE} | its deck's std | {COHESIVE} | its deck's std | intervals "
        "overlap | p | differ |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def band(row, p):
        return f"{row[p + ' median']:.4g} [{row[p + ' low90']:.4g}, {row[p + ' high90']:.4g}]"

    def yes(v) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return "–"
        return "yes" if v else "no"

    for name, row in t.iterrows():
        lines.append(
            f"| {name} | {row['unit']} | {band(row, FREE)} | {row[FREE + ' runs_std']:.3g} | "
            f"{band(row, COHESIVE)} | {row[COHESIVE + ' runs_std']:.3g} | {yes(row['overlap90'])} "
            f"| {row['p_value']:.3g} | {yes(row['differ'])} |"
        )
    ratios = {p: records[p].get("width_ratio_to_prior", {}) for p in (FREE, COHESIVE)}
    if any(ratios.values()):
        lines += [
            "",
            "How much each calibration narrowed the dosing prediction: the posterior predictive's "
            "90 % width over the prior predictive's (the same number of points drawn uniformly "
            "from the experiment's box, `calib dosing predict --prior`; below 1: narrowed).",
            "",
            f"| figure | {FREE} | {COHESIVE} |",
            "|---|---|---|",
        ]
        for name in t.index:
            cells = [ratios[p].get(name) for p in (FREE, COHESIVE)]
            shown = ["–" if c is None else f"{c:.2f}" for c in cells]
            lines.append(f"| {name} | {shown[0]} | {shown[1]} |")

    def emptied(name: str) -> bool:
        """Every sample of both powders lost the whole dose unit on its first pass."""
        return name.startswith("bin_") and all(
            (s.loc[s["status"] == "ok", name] <= -99.5).all() for s in samples.values()
        )

    lines += [
        "",
        "## The paper's four findings",
        "",
        "| finding (paper) | free-flowing | cohesive | p | here |",
        "|---|---|---|---|---|",
    ]
    for name, sense, text in FINDINGS:
        row = t.loc[name]
        lines.append(
            f"| {text} | {band(row, FREE)} | {band(row, COHESIVE)} | {row['p_value']:.3g} | "
            f"{verdict(row, sense, emptied(name))} |"
        )
    return "\n".join(lines) + "\n"


def run(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="tiny", choices=["tiny", "quick", "paper"])
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--replicates", type=int, default=2)
    ap.add_argument(
        "--prior-samples", type=int, default=8, help="points of the prior predictive (0: none)"
    )
    ap.add_argument(
        "--sphere-radius-mm", type=float, default=None, help="the dosing spheres' radius (mm)"
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--root", type=Path, default=REPO / "calib-runs" / "bench-dosing")
    ap.add_argument("--again", action="store_true", help="from the kept tables, no LIGGGHTS")
    args = ap.parse_args(argv)
    kept = RESULTS / "dosing_posterior" / size_dir(args.preset, args.sphere_radius_mm)
    if not args.again:
        for powder in (FREE, COHESIVE):
            predict(powder, args.root / powder, args)
    for p in (FREE, COHESIVE):
        if not (kept / p / "predictive.csv").is_file():
            raise SystemExit(f"no kept prediction of {p} in {kept}: run without --again")
    out = RESULTS / f"dosing_posterior_{args.preset}.md"
    if json.loads((kept / FREE / "predictive.json").read_text())["samples"] == 0:
        text = seeds_page(args.preset, kept.parent)
        out.write_text(text)
        print(text)
        print(f"written {out}")
        return
    table = compare_predictions(kept / FREE, kept / COHESIVE, kept / "compare", (FREE, COHESIVE))
    # the figure goes to the docs' images, the table stays with the kept predictions
    figure = REPO / "docs" / "images" / "benchmarks" / f"dosing_posterior_{args.preset}.png"
    figure.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(kept / "compare" / "compare_predictive.png", figure)
    text = page(args.preset, table, kept)
    out.write_text(text)
    print(text)
    print(f"written {out}")


if __name__ == "__main__":
    run()
