"""``calib dosing compare`` of two dosing predictions: the intervals, the permutation test and
its verdict on synthetic tables with a known answer, and the refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.cli import main
from calib.errors import CalibError
from calib.rigs import get_rig
from calib.study.dosing import compare_predictions

FIGURES = list(get_rig("dosing_wheel").metrics_units)


def _prediction(d: Path, bodies, *, preset="tiny", source="experiments/powder_a") -> Path:
    """A prediction directory as calib dosing predict writes it: ``bodies`` per sample, every
    other figure 1.0 (the same in every sample), and two replicates."""
    d.mkdir(parents=True)
    rows = [
        {
            "sample": i + 1,
            "posterior_row": i,
            "status": "ok",
            "reason": "",
            **dict.fromkeys(FIGURES, 1.0),
        }
        for i in range(len(bodies))
    ]
    table = pd.DataFrame(rows)
    table["bodies_out"] = bodies
    table.loc[len(table)] = {
        **rows[0],
        "sample": len(rows) + 1,
        "status": "failed",
        "bodies_out": 1e6,
    }
    table.to_csv(d / "predictive.csv", index=False)
    pd.DataFrame(
        [
            {"insertion_seed": s, "status": "ok", **dict.fromkeys(FIGURES, 1.0), "bodies_out": b}
            for s, b in ((1, 100.0), (2, 104.0))
        ]
    ).to_csv(d / "replicates.csv", index=False)
    (d / "predictive.json").write_text(json.dumps({"source": source, "preset": preset}))
    return d


def test_two_powders_apart_differ_and_alike_do_not(tmp_path):
    a = _prediction(tmp_path / "a", [100.0, 101, 102, 103, 104, 105, 106, 107])
    b = _prediction(
        tmp_path / "b",
        [120.0, 121, 122, 123, 124, 125, 126, 127],
        source="x/powder_b/experiment.toml",
    )
    table = compare_predictions(a, b, tmp_path / "out").set_index("metric")
    row = table.loc["bodies_out"]
    assert row["powder_a median"] == pytest.approx(103.5)  # the failed sample is left out
    assert row["powder_b median"] == pytest.approx(123.5)
    assert row["powder_a low90"] == pytest.approx(np.percentile(np.arange(100, 108), 5))
    assert row["powder_a runs_std"] == pytest.approx(np.std([100, 104], ddof=1))
    assert not row["overlap90"]
    # every one of the 12 870 relabellings (exact): the observed split and its mirror are the
    # two most extreme
    assert row["p_value"] == pytest.approx(2 / 12870, rel=1e-6)
    assert row["differ"]
    same = table.loc["flow_peakiness_cv"]
    assert same["overlap90"] and same["p_value"] == 1.0 and not same["differ"]
    assert (tmp_path / "out" / "compare_predictive.png").read_bytes()[:4] == b"\x89PNG"
    assert pd.read_csv(tmp_path / "out" / "compare.csv").shape[0] == len(FIGURES)


def test_interleaved_samples_do_not_differ(tmp_path):
    a = _prediction(tmp_path / "a", [100.0, 102, 104, 106, 108, 110])
    b = _prediction(tmp_path / "b", [101.0, 103, 105, 107, 109, 111], source="experiments/powder_b")
    row = compare_predictions(a, b, tmp_path / "out").set_index("metric").loc["bodies_out"]
    assert row["overlap90"] and row["p_value"] > 0.5 and not row["differ"]


def test_predictions_of_two_presets_or_a_run_and_a_prediction_are_refused(tmp_path, capsys):
    a = _prediction(tmp_path / "a", [1.0, 2.0])
    b = _prediction(tmp_path / "b", [1.0, 2.0], preset="quick")
    with pytest.raises(CalibError, match="tiny and the quick"):
        compare_predictions(a, b, tmp_path / "out")
    run = tmp_path / "run"
    run.mkdir()
    (run / "result.json").write_text("{}")
    capsys.readouterr()
    assert main(["dosing", "compare", str(a), str(run), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err.strip()
    assert "is not a dosing prediction" in err and str(run) in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o2").exists()


def test_predictions_of_two_particle_sizes_are_refused(tmp_path):
    """The force per mass goes as 1/d and the floor area is counted in cells one diameter wide:
    two sizes' figures are not comparable, so their predictions are not compared."""
    a = _prediction(tmp_path / "a", [1.0, 2.0])
    b = _prediction(tmp_path / "b", [1.0, 2.0])
    for d, size in ((a, 1.0), (b, 0.7)):
        record = json.loads((d / "predictive.json").read_text())
        (d / "predictive.json").write_text(json.dumps({**record, "sphere_radius_mm": size}))
    with pytest.raises(CalibError, match="spheres of 1 and 0.7 mm radius"):
        compare_predictions(a, b, tmp_path / "out")
    assert not (tmp_path / "out").exists()
