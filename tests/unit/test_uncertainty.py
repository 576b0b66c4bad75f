"""[measured.uncertainty]: a measured value's own uncertainty, read, resolved and counted once in
the posterior's likelihood."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from calib.cli import main
from calib.config.experiment import load_experiment
from calib.errors import CalibError
from calib.study import trial as trials

QUICKSTART = Path(__file__).resolve().parents[2] / "experiments" / "quickstart"

BASE = """
name = "t"
preset = "tiny"
[ft4]
contact_model = "hertz_sjkr2"
[material]
youngs_modulus = { value = 5, unit = "MPa" }
[parameters.friction]
low = 0.2
high = 0.8
[measured]
source = "FT4 export, 2026"
bulk_density_g_ml = 1.25
bfe_mJ = 4.0
"""


def experiment(tmp_path, extra: str):
    path = tmp_path / "experiment.toml"
    path.write_text(textwrap.dedent(BASE) + textwrap.dedent(extra))
    return load_experiment(path)


def test_a_cv_a_standard_deviation_and_a_pattern_are_read_and_resolved(tmp_path):
    exp = experiment(
        tmp_path,
        """
        [measured.uncertainty]
        bfe_mJ = 0.04
        bulk_density_g_ml = { std = 0.025 }
        "torque_mNm_at_*" = { cv = 0.1 }
        """,
    )
    m = exp.measurements[0]
    assert m.uncertainty["bfe_mJ"] == ("cv", 0.04)
    assert m.uncertainty["torque_mNm_at_50pct"] == ("cv", 0.1)
    # the standard deviation over the target: 0.025 g/mL of 1.25 g/mL
    u = trials.target_uncertainty(exp)
    assert u["bfe_mJ"] == pytest.approx(0.04)
    assert u["bulk_density_g_ml"] == pytest.approx(0.02)


def test_an_ft4_export_without_one_takes_the_documented_default_and_a_twin_none(tmp_path):
    from calib.rigs.ft4.rig import FT4_UNCERTAINTY

    u = trials.target_uncertainty(experiment(tmp_path, ""))
    assert u == {k: FT4_UNCERTAINTY[k] for k in ("bfe_mJ", "bulk_density_g_ml")}
    # a twin target is a simulation: its scatter is the runs', not an instrument's
    assert trials.target_uncertainty(load_experiment(QUICKSTART)) == {}


@pytest.mark.parametrize(
    "extra, field, words",
    [
        ("[measured.uncertainty]\nbfe = 0.05\n", "measured.uncertainty.bfe", "no response"),
        ("[measured.uncertainty]\nbfe_mJ = 1.5\n", "measured.uncertainty.bfe_mJ", "below 1"),
        ("[measured.uncertainty]\nbfe_mJ = -0.1\n", "measured.uncertainty.bfe_mJ", "positive"),
        (
            "[measured.uncertainty]\nbfe_mJ = { sd = 0.1 }\n",
            "measured.uncertainty.bfe_mJ",
            "unknown field",
        ),
        (
            "[measured.uncertainty]\nbfe_mJ = { cv = 0.1, std = 0.2 }\n",
            "measured.uncertainty.bfe_mJ",
            "one of cv",
        ),
    ],
)
def test_bad_uncertainties_are_one_line_naming_the_field(tmp_path, capsys, extra, field, words):
    with pytest.raises(CalibError) as info:
        experiment(tmp_path, extra)
    message = str(info.value)
    assert field in message and words in message, message
    argv = ["run", "plackett-burman", str(tmp_path), "--dry-run", "--workspace", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "Traceback" not in err[0]
    assert sorted(q.name for q in tmp_path.iterdir()) == ["experiment.toml"]  # nothing written
