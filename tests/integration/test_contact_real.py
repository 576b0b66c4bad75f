"""Real LIGGGHTS single-contact runs against calib's closed forms (calib.material.contact).

Each case presses one 1 mm sphere onto another (or onto a plane wall), unloads and pulls off,
and requires max |F_LIGGGHTS - F_closed form| <= 1 % of the peak force at every sample.  The
closed form includes the normal damping at the imposed velocity.  Each run is about a second.
"""

from __future__ import annotations

import json

import pandas as pd
import pytest

from calib.material.properties import Material
from calib.rigs.contact.deck import ContactSettings
from calib.rigs.contact.rig import run_contact

pytestmark = pytest.mark.liggghts

PEAK = 5e-3  # N
FAST = dict(samples_approach=100, steps_per_sample=400)

CASES = {
    # name: (model, values, pair, turns)
    "eepa": ("eepa", {}, "sphere-sphere", (1.0,)),
    "eepa_f0": ("eepa", {"pull_off_force": -0.06 * PEAK}, "sphere-sphere", (1.0,)),
    # surface energy 5 J/m2: f_min = 1.5 pi gamma a about 40 % of the peak; load, unload into the
    # adhesive branch, re-load from it past the first maximum, pull off
    "eepa_adhesive": (
        "eepa",
        {"surface_energy": 5.0, "pull_off_force": -0.06 * PEAK},
        "sphere-sphere",
        (0.7, 0.3, 1.0),
    ),
    # 50 J/m2: f_min above k2 dp^1.5 / 2, the code's cap acts
    "eepa_capped": ("eepa", {"surface_energy": 50.0}, "sphere-sphere", (1.0,)),
    "hertz_sjkr2": ("hertz_sjkr2", {"cohesion_energy_density": 5e4}, "sphere-sphere", (1.0,)),
    "eepa_wall": (
        "eepa",
        {"pull_off_force": -0.06 * PEAK, "surface_energy": 5.0, "youngs_modulus_wall": 5e7},
        "sphere-wall",
        (1.0,),
    ),
    "hertz_sjkr2_wall": (
        "hertz_sjkr2",
        {"cohesion_energy_density": 5e4, "youngs_modulus_wall": 5e7},
        "sphere-wall",
        (1.0,),
    ),
    # a meso-scale modulus below LIGGGHTS' SI floor of 5 MPa: the deck must switch soft_particles on
    # (without it LIGGGHTS stops: "youngsModulus >= 5e6 required for SI units")
    "eepa_soft": (
        "eepa",
        {"youngs_modulus": 1e6, "surface_energy": 2.0, "pull_off_force": -0.06 * PEAK},
        "sphere-sphere",
        (1.0,),
    ),
    # a steel wall (200 GPa), above LIGGGHTS' SI ceiling of 1 GPa: hard_particles on
    "eepa_steel_wall": (
        "eepa",
        {"youngs_modulus_wall": 2e11, "pull_off_force": -0.06 * PEAK},
        "sphere-wall",
        (1.0,),
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_contact_matches_closed_form(name, liggghts_bin, tmp_path, png):
    model, values, pair, turns = CASES[name]
    material = Material.build(model, values)
    result = run_contact(
        material,
        pair=pair,
        peak_force_N=PEAK,
        out_dir=tmp_path,
        binary=liggghts_bin,
        radius_m=1e-3,
        settings=ContactSettings(**FAST, turns=turns),
    )
    assert result["status"] == "ok", result["reason"]
    assert result["max_deviation"] <= 0.01, result
    table = pd.read_csv(tmp_path / "contact.csv")
    assert list(table.columns[:7]) == [
        "step",
        "time_s",
        "overlap_um",
        "normal_velocity_mm_s",
        "force_mN",
        "closed_form_mN",
        "branch",
    ]
    # the closed form's first branch (loading, or contact) drawn in blue under the samples
    assert png(tmp_path / "contact.png", (7, 4.5), 120).share("tab:blue") > 1e-3
    assert json.loads((tmp_path / "result.json").read_text())["status"] == "ok"
    # the peak is reached: largest repulsion = peak + damping at the turning point
    assert table.force_mN.max() == pytest.approx(
        PEAK * 1e3 + result["damping_at_peak_mN"], rel=1e-3
    )
    on = table.overlap_um > 0
    last = table[on].iloc[-1]
    f0 = values.get("pull_off_force", 0.0) * 1e3
    if name in ("eepa_f0", "eepa_wall"):
        # below the plastic overlap only f0 (and the damping) is left
        assert last.force_mN == pytest.approx(
            f0 - result["damping_at_peak_mN"], abs=1e-3 * PEAK * 1e3
        )
        assert set(table.branch) >= {"loading", "unloading", "unloaded", "separated"}
    if name == "eepa_wall":
        assert (
            table.force_mN.min() > f0 - 0.01 * PEAK * 1e3
        )  # surface energy: no adhesion at a wall
    if name in ("eepa_adhesive", "eepa_capped"):
        assert table.force_mN.min() < -0.3 * PEAK * 1e3
        assert "adhesive" in set(table.branch)
    if name.startswith("hertz"):
        assert table.force_mN.min() < 0  # cohesion pulls before the contact opens
