"""The FT4 powder rheometer's basic flowability energy (BFE) test, as a rig.

Geometry (``geometry``), deck (``deck``), spec and plan (``spec``), parse (``parse``), Eq. 1 and
the curves (``analysis``), the experiment file's ``[ft4]`` and ``[measured]`` tables
(``measurement``), ``calib bfe`` (``cli``).

Responses: the BFE (mJ), the poured bulk density (g/mL) and the torque at tenths of the traverse
(mN·m).  Errors: the BFE's and the bulk density's relative errors, and the torque curve's NRMSE.
With the FT4's whole test cycle on (``[ft4]`` conditioning, upward_traverse, test_cycles,
flow_rate_speeds_mm_s) the rig configured by those settings (``FT4.configured``) also
measures the conditioned bulk density, the specific energy, the stability and flow rate indices,
each with its relative error.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import CalibError
from ..base import CalibratedRig, calib_lines, curve_nrmse, finite, relative_error
from . import analysis, deck, measurement
from .geometry import blade_mesh, vessel_mesh
from .parse import parse
from .presets import PRESETS, get_preset
from .spec import CURVE, RESULT_VERSION, TRAVERSES, plan_from_spec

TORQUE_PREFIX = analysis.TORQUE_PREFIX

#: an FT4 export's standard uncertainties (coefficients of variation) when the experiment gives
#: none: an assumption, not a measured figure (docs/rigs/ft4.md).  The flow energies at 5 %: the
#: scatter of repeats of a conditioned bed on one instrument is of a few per cent, and a sample
#: drawn again adds to it; the split vessel's densities at 1 %: a mass to 1 mg over a 25 mL
#: volume is far finer, and the fill's packing is what varies.
FT4_UNCERTAINTY = {
    "bfe_mJ": 0.05,
    "specific_energy_mJ_g": 0.05,
    "bulk_density_g_ml": 0.01,
    "conditioned_bulk_density_g_ml": 0.01,
}

#: the cycle's observables: unit, tolerance key, default tolerance, error name, label
CYCLE = {
    "conditioned_bulk_density_g_ml": (
        "g/mL",
        "conditioned_bulk_density",
        0.02,
        "conditioned_bulk_density_error",
        "conditioned bulk density",
    ),
    "specific_energy_mJ_g": ("mJ/g", "specific_energy", 0.05, "specific_energy_error", "SE"),
    "stability_index": ("-", "stability_index", 0.05, "stability_index_error", "stability index"),
    "flow_rate_index": ("-", "flow_rate_index", 0.05, "flow_rate_index_error", "flow rate index"),
}


def torque_keys(targets) -> list[str]:
    """The torque-at-fraction keys among ``targets``, top of the traverse first."""
    return sorted(
        (k for k in targets if k.startswith(TORQUE_PREFIX)),
        key=lambda k: int(k[len(TORQUE_PREFIX) : -3]),
    )


class FT4(CalibratedRig):
    name = "ft4_bfe"
    label = "FT4"
    outputs = ("ft4_raw*.txt", "ft4_speed*.txt", CURVE, TRAVERSES, "split.dump", "poured.dump")
    twin_curves = (CURVE,)
    settings_table = "ft4"
    result_version = RESULT_VERSION
    template = deck.TEMPLATE
    presets = PRESETS
    #: relative BFE error, relative bulk-density error, torque-curve NRMSE (fractions); the
    #: experiment's ``[targets]`` override them
    default_tolerances = {"bfe": 0.05, "bulk_density": 0.02, "torque_nrmse": 0.10}
    observables = {
        "bfe_mJ": "mJ",
        "bulk_density_g_ml": "g/mL",
        **{analysis.torque_key(f): "mN m" for f in analysis.TORQUE_FRACTIONS},
    }
    main_responses = ("bfe_mJ", "bulk_density_g_ml")
    relative_tolerances = {
        "bfe_mJ": ("bfe", "BFE"),
        "bulk_density_g_ml": ("bulk_density", "bulk density"),
    }
    plotted_responses = ("bfe_mJ", "bulk_density_g_ml", "torque_mNm_at_50pct")
    settings_keys = measurement.SETTINGS_KEYS
    settings_docs = measurement.DOCS
    measured_keys = measurement.MEASURED_KEYS
    measured_docs = measurement.MEASURED_DOCS
    full_settings = {
        "conditioning": True,
        "upward_traverse": True,
        "test_cycles": 3,
        "flow_rate_speeds_mm_s": [100, 10],
    }
    error_tolerances = {
        "bfe_error": ("bfe", "BFE"),
        "bulk_density_error": ("bulk_density", "bulk density"),
        "torque_nrmse": ("torque_nrmse", "torque curve NRMSE"),
    }

    def __init__(self, settings: deck.FT4Settings | None = None):
        #: the settings this rig is configured for (None: the paper's single descent, unconfigured)
        self.settings = settings
        #: the FT4 cycle's observables these settings measure
        self.cycle_keys = (
            tuple(measurement.cycle_observables(settings)) if settings is not None else ()
        )
        if self.cycle_keys:
            c = {k: CYCLE[k] for k in self.cycle_keys}
            self.observables = {**FT4.observables, **{k: v[0] for k, v in c.items()}}
            self.default_tolerances = {**FT4.default_tolerances, **{v[1]: v[2] for v in c.values()}}
            self.main_responses = (*FT4.main_responses, *c)
            self.plotted_responses = (*FT4.plotted_responses, *c)
            self.relative_tolerances = {
                **FT4.relative_tolerances,
                **{k: (v[1], v[4]) for k, v in c.items()},
            }
            self.error_tolerances = {
                **FT4.error_tolerances,
                **{v[3]: (v[1], v[4]) for v in c.values()},
            }

    def configured(self, settings) -> FT4:
        """The rig as these settings make it: the FT4 cycle's observables and errors when it is
        on."""
        return _configured(settings) if settings is not None and settings.cycle else RIG

    # --- running ---------------------------------------------------------------------------------
    def plan_from_spec(self, spec: dict) -> deck.DeckPlan:
        return plan_from_spec(spec)

    def meshes(self, plan):
        return [vessel_mesh(plan.vessel), blade_mesh(plan.blade)]

    def settings_dict(self, settings) -> dict:
        return deck.settings_dict(settings)

    def write(self, run_dir: Path, plan: deck.DeckPlan, template_dir: Path | None = None) -> Path:
        return deck.write_ft4_deck(run_dir, plan, template_dir)

    def silent_steps(self, plan: deck.DeckPlan) -> int:
        return deck.silent_steps(plan)

    def parse(self, run_dir: Path, spec: dict, plan: deck.DeckPlan | None = None) -> dict:
        return parse(run_dir, spec, plan)

    def progress_total(self, plan: deck.DeckPlan) -> int:
        """The force/torque samples the traverses write (the conditioning before the split, whose
        length the deck finds, counted as long as a test descent)."""
        return sum(t.steps or plan.traverse_steps for t in plan.traverses) // plan.output_every

    def watch(self, run_dir: Path) -> tuple[str, int]:
        """The stage a running FT4 deck has reached, and the force/torque samples written so far."""
        marks = calib_lines(Path(run_dir))
        raws = sorted(Path(run_dir).glob("ft4_raw*.txt"))
        if "split_atoms" in marks or raws:
            n = sum(1 for raw in raws for line in raw.open() if line[:1].isdigit())
            return "blade traversing", n
        if "bed_top" in marks or "settled" in marks:
            return "splitting the bed", 0
        if "inserted_atoms" in marks:
            return "settling", 0
        return "filling", 0

    def describe(self, r: dict) -> list[str]:
        """What ``calib simulate`` prints of a result: the deck, then the BFE and bulk density."""
        deck, lines = r.get("deck", {}), []
        if deck:
            lines += [
                f"particles       {r.get('particles', '?')} {deck.get('particle_shape')} "
                f"(sphere radius {deck.get('sphere_radius_mm'):g} mm), "
                f"contact model {deck.get('contact_model')}",
                f"timestep        {deck.get('timestep_s'):.3g} s (limited by "
                f"{deck.get('limited_by')}; Rayleigh time {deck.get('rayleigh_time_s'):.3g} s)",
                f"blade           {deck.get('blade_diameter_mm'):g} mm, "
                f"{deck.get('rotation_rpm'):.1f} rpm, "
                f"descending {deck.get('descent_speed_mm_s'):.2f} mm/s from "
                f"{deck.get('start_height_mm'):.2f} to {deck.get('stop_height_mm'):.2f} mm",
            ]
        if r.get("status") == "ok":
            # the split's solid fraction is the conditioned bed's when the deck conditions
            packing = (
                "poured"
                if "conditioned_bulk_density_g_ml" in r
                else f"solid fraction {r.get('solid_fraction', float('nan')):.3f}"
            )
            lines += [
                f"BFE             {r['bfe_mJ']:.4g} mJ",
                f"bulk density    {r['bulk_density_g_ml']:.4g} g/mL ({packing})",
            ]
            for key in CYCLE:
                if key in r:
                    unit, _, _, _, label = CYCLE[key]
                    lines.append(f"{label:<15} {r[key]:.4g} {'' if unit == '-' else unit}".rstrip())
            for label, energy in r.get("traverse_energy_mJ", {}).items():
                lines.append(f"  {label:<22} {energy:.4g} mJ")
        return lines

    # --- calibrating -----------------------------------------------------------------------------
    def load_settings(self, path: Path, table: dict) -> deck.FT4Settings:
        return measurement.load_settings(path, table)

    def load_measurement(self, path: Path, table: dict) -> measurement.Measured:
        return measurement.load_measured(path, table, self.settings)

    def targets(self, measured, settings, preset: str) -> dict[str, float]:
        """The measured responses: BFE (given, else Eq. 1 on the measured curve), bulk density,
        torque at fractions of the measured traverse."""
        m = measured
        targets: dict[str, float] = {}
        if m.curve is not None:
            # the blade the simulations use (the coarse presets narrow it), so that measured and
            # simulated BFE go through Eq. 1 with the same radius
            blade = deck.deck_blade(settings, get_preset(preset))
            targets["bfe_mJ"] = (
                analysis.bfe_from_curve(m.curve, blade.diameter, settings.helix_angle) * 1e3
            )
            targets.update(analysis.torque_at_fractions(m.curve))
        if m.bfe_mJ is not None:
            targets["bfe_mJ"] = m.bfe_mJ
        if m.bulk_density_g_ml is not None:
            targets["bulk_density_g_ml"] = m.bulk_density_g_ml
        targets.update({k: v for k, v in m.cycle.items() if k in self.cycle_keys})
        return targets

    def responses_of(self, result: dict) -> dict[str, float]:
        return {
            "bfe_mJ": result.get("bfe_mJ", np.nan),
            "bulk_density_g_ml": result.get("bulk_density_g_ml", np.nan),
            **result.get("torque_curve", {}),
            **{k: result.get(k, np.nan) for k in self.cycle_keys},
        }

    def errors_table(self, responses, targets, rows: int) -> dict[str, np.ndarray]:
        """``bfe_error`` = |BFE - BFE*| / BFE*, ``bulk_density_error`` = |rho - rho*| / rho*,
        ``torque_nrmse`` = RMS over the traverse fractions of (T - T*) / RMS of T*, and each cycle
        observable's relative error (NaN where a response or its target is missing)."""
        out = {CYCLE[k][3]: relative_error(responses, k, targets, rows) for k in self.cycle_keys}
        return {
            "bfe_error": relative_error(responses, "bfe_mJ", targets, rows),
            "bulk_density_error": relative_error(responses, "bulk_density_g_ml", targets, rows),
            "torque_nrmse": curve_nrmse(responses, torque_keys(targets), targets, rows),
            **out,
        }

    def residual_terms(self, targets, tolerances, known) -> list[tuple[str, float, float]]:
        """BFE and bulk density with their tolerance as the scale; each torque point with the
        curve's tolerance times its RMS times sqrt(n), so that the torque points together weigh
        as one error."""
        terms = [
            (k, targets[k], tolerances[CYCLE[k][1]] * abs(targets[k]))
            for k in self.cycle_keys
            if k in targets and k in known
        ]
        if "bfe_mJ" in targets and "bfe_mJ" in known:
            terms.append(("bfe_mJ", targets["bfe_mJ"], tolerances["bfe"] * abs(targets["bfe_mJ"])))
        if "bulk_density_g_ml" in targets and "bulk_density_g_ml" in known:
            rho = targets["bulk_density_g_ml"]
            terms.append(("bulk_density_g_ml", rho, tolerances["bulk_density"] * rho))
        keys = [k for k in torque_keys(targets) if k in known]
        if keys:
            rms = max(float(np.sqrt(np.mean([targets[k] ** 2 for k in keys]))), 1e-30)
            terms += [
                (k, targets[k], tolerances["torque_nrmse"] * rms * math.sqrt(len(keys)))
                for k in keys
            ]
        return terms

    def twin_measurement(
        self, run_dir: Path, result: dict, out_dir: Path, name: str = "measured"
    ) -> dict:
        """A run as the ``[measured]`` table of a twin experiment: its bulk density, the cycle's
        numbers it measures, and its curve written to ``out_dir/<name>_ft4.csv``."""
        curve = pd.read_csv(Path(run_dir) / CURVE, comment="#")
        with open(Path(out_dir) / f"{name}_ft4.csv", "w") as fh:
            fh.write(
                f"# TWIN TARGET, not an instrument measurement: calib run {result['run_id']} at "
                "the parameters in truth.toml\n"
            )
            curve[list(measurement.CURVE_COLUMNS)].to_csv(fh, index=False, float_format="%.9g")
        missing = [k for k in self.cycle_keys if not finite(result.get(k))]
        if missing:
            raise CalibError(f"the twin run measured no {', '.join(missing)}", path=run_dir)
        return {
            "bulk_density_g_ml": float(result["bulk_density_g_ml"]),
            "curve": f"{name}_ft4.csv",
            **{k: float(result[k]) for k in self.cycle_keys},
        }

    def default_uncertainty(self, measured) -> dict[str, float]:
        """An FT4 export's BFE and bulk densities without a stated uncertainty: ``FT4_UNCERTAINTY``
        (an assumption, docs/rigs/ft4.md; give the instrument's repeats in
        ``[measured.uncertainty]``).  None for what is a simulation (a twin's, a stand-in curve)."""
        simulated = self.simulated_targets(measured)
        return {k: cv for k, cv in FT4_UNCERTAINTY.items() if k not in simulated}

    def simulated_targets(self, measured) -> set[str]:
        """The targets that are themselves one simulation: all of a twin target's, the BFE of a
        stand-in curve (the bulk density beside it is measured), none of a measurement's."""
        kind = measured.curve_kind
        if kind == "twin target":
            return set(self.response_names())
        if kind == "stand-in":
            return {"bfe_mJ", *(k for k in self.response_names() if k.startswith(TORQUE_PREFIX))}
        return set()

    def plot_calibration(
        self, root: Path, history: pd.DataFrame, best_dir: Path, measured, targets: dict, tol: dict
    ) -> None:
        """``calibration_curves.png``: the best run's torque and force curves over the measured
        ones, against the fraction of the traverse; ``calibration_bfe.png``: every run's BFE and the
        target."""
        from matplotlib.figure import Figure

        best_dir = Path(best_dir)
        curve = pd.read_csv(best_dir / CURVE, comment="#")
        fig = Figure(figsize=(9, 3.5), dpi=120)
        axes = fig.subplots(1, 2)
        meas = measured.curve

        def frac(h):
            return (h.max() - h) / (h.max() - h.min())

        for ax, col, label in (
            (axes[0], "torque_mNm", "Torque (mN·m)"),
            (axes[1], "force_N", "Vertical force (N)"),
        ):
            ax.plot(
                frac(curve["height_mm"]),
                curve[col],
                label=f"simulated (best run {best_dir.name[:8]})",
            )
            if meas is not None:
                ax.plot(frac(meas["height_mm"]), meas[col], "k--", label=measured.curve_kind)
            ax.set_xlabel("fraction of the traverse (0 = top)")
            ax.set_ylabel(label)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(Path(root) / "calibration_curves.png")
        fig = Figure(figsize=(6, 3.5), dpi=120)
        ax = fig.subplots()
        ok = history["status"] == "ok"
        ax.plot(history["run"][ok], history["bfe_mJ"][ok], "o", label="runs")
        ax.plot(history["run"][~ok], np.zeros((~ok).sum()), "rx", label="failed")
        if "bfe_mJ" in targets:
            t = targets["bfe_mJ"]
            ax.axhline(t, color="k", label="target")
            ax.axhspan(
                t * (1 - tol["bfe"]),
                t * (1 + tol["bfe"]),
                color="0.85",
                label=f"±{tol['bfe'] * 100:g} %",
            )
        ax.set_xlabel("run")
        ax.set_ylabel("BFE (mJ)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(Path(root) / "calibration_bfe.png")


RIG = FT4()


@functools.lru_cache(maxsize=64)
def _configured(settings: deck.FT4Settings) -> FT4:
    return FT4(settings)
