"""One contact pressed, unloaded and pulled off in LIGGGHTS, over calib's closed form, as a rig:
the deck (``deck``), its spec, parse and comparison (``run``).  The closed forms themselves are the
material's (``calib.material.contact``)."""

from __future__ import annotations

from pathlib import Path

from ...material.properties import Material
from ..base import Rig
from . import deck, run


class ContactRig(Rig):
    name = "contact"
    label = "contact"
    outputs = (deck.RAW, run.CSV, run.PNG)
    observables = {"max_deviation_pct": "%", "min_force_mN": "mN", "max_force_mN": "mN"}

    def plan_from_spec(self, spec: dict) -> deck.ContactPlan:
        return run.plan_from_spec(spec)

    def write(
        self, run_dir: Path, plan: deck.ContactPlan, template_dir: Path | None = None
    ) -> Path:
        return deck.write_contact_deck(run_dir, plan, template_dir)

    def silent_steps(self, plan: deck.ContactPlan) -> int:
        return plan.total_steps  # thermo prints once: the prescribed motion cannot run away

    def spheres(self, plan: deck.ContactPlan) -> int:
        return 1 if plan.pair == "sphere-wall" else 2

    def parse(self, run_dir: Path, spec: dict, plan=None) -> dict:
        return run.parse(run_dir, plan or self.plan_from_spec(spec))


RIG = ContactRig()


def run_contact(
    material: Material,
    *,
    pair: str = "sphere-sphere",
    peak_force_N: float | None = None,
    out_dir: Path,
    binary: str,
    radius_m: float | None = None,
    settings: deck.ContactSettings | None = None,
    timeout_s: float = 120.0,
) -> dict:
    """Press, unload and pull off one contact in LIGGGHTS in ``out_dir``; returns the result
    (status, the deviation from the closed form as a fraction of the peak force, the files)."""
    spec = run.contact_spec(
        material, pair=pair, peak_force_N=peak_force_N, radius_m=radius_m, settings=settings
    )
    return RIG.execute(Path(out_dir), spec, binary, timeout_s=timeout_s)
