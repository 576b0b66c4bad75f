"""The angle of repose, as a rig: a heap formed by lifting a filled cylinder off a plate (or, at a
slot preset, two gates off a strip of a slab periodic along y: a ridge).

Settings ``[heap]`` (``.deck.HeapSettings``), deck (``deck``), spec (``spec``), parse
(``parse``), the silhouette and its flanks (``analysis``).  Response: the angle of repose (deg),
the heap's equivalent cone (``analysis``); its error is relative.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ...checks import KeyDoc
from ..base import PARTICLE_DOCS, calib_lines, load_settings_table
from ..scalar import Measured, Scalar, ScalarRig, load_scalars, scalar_docs, scalar_keys
from . import deck
from .parse import HEAP_DUMP, SPEED, parse
from .plot import plot_heap
from .presets import PRESETS
from .spec import RESULT_VERSION, plan_from_spec

#: ``[heap]`` key -> (attribute, factor to SI; None: a string)
_KEYS = {
    "particle_shape": ("particle_shape", None),
    "aspect_ratio": ("aspect_ratio", 1.0),
    "contact_model": ("contact_model", None),
    "lift_speed_mm_s": ("lift_speed", 1e-3),
    "fill_ratio": ("fill_ratio", 1.0),
    "plate_ratio": ("plate_ratio", 1.0),
    "settle_speed_mm_s": ("settle_speed", 1e-3),
    "plate_friction": ("plate_friction", None),
}
#: the reference's entry of each ``[heap]`` key (docs/reference/experiment-file.md)
DOCS = {
    **PARTICLE_DOCS,
    "lift_speed_mm_s": KeyDoc("the speed the cylinder is lifted at", "mm/s", "[1, 1000]"),
    "fill_ratio": KeyDoc(
        "the settled fill's height over the bore (the particle count assumes a solid fraction of "
        f"{deck.PACKING_GUESS:g})",
        allowed="[0.3, 4]",
    ),
    "plate_ratio": KeyDoc("the plate's radius over the cylinder's", allowed="[1.5, 10]"),
    "settle_speed_mm_s": KeyDoc(
        "the rms particle speed under which the fill and the heap count as settled",
        "mm/s",
        "(0, 100]",
    ),
    "plate_friction": KeyDoc(
        "the plate's surface: rough (a sliding friction of 1: the heap's base sticks, so its angle "
        "is the powder's whatever the wall friction) or wall (the wall friction: a plate the base "
        "can slide on)",
        allowed=", ".join(deck.PLATE_FRICTIONS),
        type="string",
    ),
}


def load_settings(path: Path, raw: Any) -> deck.HeapSettings:
    return load_settings_table(path, "heap", raw, _KEYS, deck.HeapSettings)


class Heap(ScalarRig):
    name = "heap"
    label = "heap"
    outputs = (HEAP_DUMP, SPEED)
    settings_table = "heap"
    result_version = RESULT_VERSION
    template = deck.TEMPLATE
    presets = PRESETS
    scalars = {
        "angle_of_repose_deg": Scalar(
            "deg", "angle_of_repose", 0.05, "angle of repose", (1.0, 89.0)
        )
    }
    main_responses = ("angle_of_repose_deg",)
    plotted_responses = ("angle_of_repose_deg",)
    settings_keys = _KEYS
    settings_docs = DOCS
    measured_keys = scalar_keys(scalars)
    measured_docs = scalar_docs(scalars)

    def plan_from_spec(self, spec: dict) -> deck.HeapPlan:
        return plan_from_spec(spec)

    def meshes(self, plan):
        return deck.meshes(plan).values()

    def write(self, run_dir: Path, plan: deck.HeapPlan, template_dir: Path | None = None) -> Path:
        return deck.write_heap_deck(run_dir, plan, template_dir)

    def silent_steps(self, plan: deck.HeapPlan) -> int:
        return deck.silent_steps(plan)

    def parse(self, run_dir: Path, spec: dict, plan: deck.HeapPlan | None = None) -> dict:
        return parse(run_dir, spec, plan or plan_from_spec(spec))

    def watch(self, run_dir: Path) -> tuple[str, int]:

        marks = calib_lines(Path(run_dir))
        for mark, stage in (
            ("lifted", "the heap settling"),
            ("bed_top", "lifting the cylinder"),
            ("inserted_atoms", "settling the fill"),
        ):
            if mark in marks:
                return stage, 0
        return "filling", 0

    def describe(self, r: dict) -> list[str]:
        d, lines = r.get("deck", {}), []
        if d:
            lines += [
                f"particles       {d.get('particles_inserted')} {d.get('particle_shape')} "
                f"(sphere radius {d.get('sphere_radius_mm'):g} mm), "
                f"contact model {d.get('contact_model')}",
                f"timestep        {d.get('timestep_s'):.3g} s (limited by {d.get('limited_by')})",
                (
                    f"slot            {d.get('bore_mm'):g} mm between the gates, "
                    f"{d.get('slot_width_mm'):g} mm thick (periodic), "
                    if d.get("geometry") == "slot"
                    else f"cylinder        {d.get('bore_mm'):g} mm bore, "
                )
                + f"lifted at {d.get('lift_speed_mm_s'):g} mm/s from a "
                f"{r.get('fill_height_mm', float('nan')):.3g} mm fill",
            ]
        if r.get("status") == "ok" and d.get("geometry") == "slot":
            flanks = ", ".join(f"{k} {v:.1f}" for k, v in r.get("flank_angles_deg", {}).items())
            lines += [
                f"angle of repose {r['angle_of_repose_deg']:.2f} deg, the fitted flanks "
                f"({flanks} deg; the equivalent ridge "
                f"{r.get('equivalent_angle_deg', float('nan')):.1f} deg)",
                f"heap            {r['heap_height_mm']:.3g} mm high, "
                f"toe at {r['toe_radius_mm']:.3g} mm from the crest",
            ]
        elif r.get("status") == "ok":
            flanks = ", ".join(f"{k} {v:.1f}" for k, v in r.get("flank_angles_deg", {}).items())
            lines += [
                f"angle of repose {r['angle_of_repose_deg']:.2f} deg, the equivalent cone "
                f"(quadrants {flanks} deg; the silhouette's fit "
                f"{r.get('surface_angle_deg', float('nan')):.1f} deg)",
                f"heap            {r['heap_height_mm']:.3g} mm high, "
                f"toe at {r['toe_radius_mm']:.3g} mm",
            ]
        return lines

    def load_settings(self, path: Path, table: dict) -> deck.HeapSettings:
        return load_settings(path, table)

    def load_measurement(self, path: Path, table: dict) -> Measured:
        values, source = load_scalars(path, table, self.scalars)
        return Measured(values, source)

    def plot_calibration(
        self, root: Path, history, best_dir: Path, measured, targets: dict, tol: dict
    ) -> None:
        """``calibration_heap.png``: the best run's heap seen from the side, with its fitted
        flanks."""

        plot_heap(
            Path(best_dir), Path(root) / "calibration_heap.png", targets.get("angle_of_repose_deg")
        )


RIG = Heap()
