"""The dosing wheel of the paper (hopper, wheel with dose units, vibrating floor), as a rig:
parametric geometry (``geometry``), deck (``deck``), spec, parse and runs (``run``) and the
paper's analyses (``analysis``).  Its runs go through the runner and every backend like any
other."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from ...errors import CalibError
from ...material.properties import Material
from ...material.timestep import Numerics
from ...runs.workspace import atomic_write_csv
from ..base import Rig
from . import deck
from .run import OUTPUTS, analyse_run, dosing_spec, parse, plan_from_spec

#: the file of a run's figures (``Dosing.metrics``), beside its result.json
METRICS_FILE = "dosing_metrics.csv"
#: the paper's analyses of one run as flat figures (``Dosing.metrics``) and their units: bodies
#: dosed, the flow's steadiness, the floor footprint, each dose unit's first-pass change
#: (bins 1 bottom to 4 top) and the compressive force per mass in each layer (H1 bottom to H4 top)
METRICS = {
    "bodies_out": "-",
    "mass_out_g": "g",
    "mean_flow_rate_g_s": "g/s",
    "flow_peakiness_cv": "-",
    "floor_covered_area_mm2": "mm2",
    **{f"bin_{k}_reduction_pct": "%" for k in range(1, 5)},
    **{f"force_per_mass_H{k}_N_kg": "N/kg" for k in range(1, 5)},
}


class Dosing(Rig):
    name = "dosing_wheel"
    label = "dosing"
    outputs = (*OUTPUTS, METRICS_FILE)  # the kept figures go with the dumps they come from
    presets = deck.PRESETS
    observables = {
        "mass_out_g": "g",
        "mass_sink_g": "g",
        "mean_flow_rate_g_s": "g/s",
        "particles_out": "-",
    }

    def settings(
        self,
        preset: str,
        *,
        speed_rpm: float | None = None,
        time_s: float | None = None,
        sphere_radius: float | None = None,
    ) -> deck.DosingSettings:
        """The run's settings: the preset's wheel speed, dosing time and particle size unless
        given (``sphere_radius`` in m)."""
        p = deck.get_preset(preset)
        return deck.DosingSettings(
            speed_rpm=p.speed_rpm if speed_rpm is None else speed_rpm,
            time_s=p.time_s if time_s is None else time_s,
            # the preset's own size is the preset's run, whichever way it was asked for
            sphere_radius=None
            if sphere_radius is None or math.isclose(sphere_radius, p.sphere_radius)
            else sphere_radius,
        )

    def spec(
        self,
        settings: deck.DosingSettings,
        material: Material,
        *,
        preset: str,
        seed: int,
        numerics: Numerics,
        build: str,
        template_dir: Path | None = None,
    ) -> dict:
        return dosing_spec(
            material,
            build=build,
            speed_rpm=settings.speed_rpm,
            time_s=settings.time_s,
            preset=preset,
            seed=seed,
            settings=settings,
            template_dir=template_dir,
            numerics=numerics,
        )

    def plan_from_spec(self, spec: dict) -> deck.DosingPlan:
        return plan_from_spec(spec)

    def write(self, run_dir: Path, plan: deck.DosingPlan, template_dir: Path | None = None) -> Path:
        return deck.write_dosing_deck(run_dir, plan, template_dir)

    def silent_steps(self, plan: deck.DosingPlan) -> int:
        return deck.silent_steps(plan)

    def parse(self, run_dir: Path, spec: dict, plan=None) -> dict:
        return parse(run_dir, spec)

    metrics_units = METRICS

    def metrics(self, run_dir: Path, result: dict) -> dict[str, float]:
        """The paper's analyses of a finished run (``calib dosing analyse``, its files written to
        ``run_dir/analysis``) as the flat figures of ``METRICS``, NaN where a run has none (a bin
        that never passed the outlet).  They are kept beside the result in ``METRICS_FILE``, so
        that a run exported without its dumps (``calib export``) still gives them."""
        run_dir = Path(run_dir)
        kept = run_dir / METRICS_FILE
        if not (run_dir / "particles.dump").is_file():
            if kept.is_file():
                row = pd.read_csv(kept).iloc[0]
                return {k: float(row[k]) if k in row else math.nan for k in METRICS}
            raise CalibError(
                "has neither its dumps nor its kept figures: run it again to analyse it",
                path=run_dir,
            )
        s = analyse_run(run_dir)
        out = {
            # a count LIGGGHTS prints as a float (39.00000000000001)
            "bodies_out": round(result["particles_out"]) if "particles_out" in result else None,
            "mass_out_g": s["mass_out_g"],
            "mean_flow_rate_g_s": s["mean_flow_rate_g_s"],
            "flow_peakiness_cv": s["flow_peakiness_cv"],
            "floor_covered_area_mm2": s["floor_covered_area_mm2"],
        }
        for k in range(1, 5):
            out[f"bin_{k}_reduction_pct"] = s["bin_reduction_rate_pct"].get(f"bin_{k}", math.nan)
            out[f"force_per_mass_H{k}_N_kg"] = s["layer_force_per_mass_N_kg"].get(f"H{k}", math.nan)
        out = {k: math.nan if v is None else float(v) for k, v in out.items()}
        atomic_write_csv(kept, pd.DataFrame([out]))
        return out


RIG = Dosing()
