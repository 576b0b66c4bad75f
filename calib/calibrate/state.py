"""``proposals.json``: what a calibration has proposed, so that an interrupted one resumes to the
same history.  It holds the experiment's fingerprint (a resumed calibration whose experiment
changed would reinterpret its history, so it stops instead), the proposals in order, the proposal
generator's random state and, for the feasibility strategy, how far its screening went."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config.experiment import Experiment
from ..errors import CalibError
from ..material.timestep import Numerics
from ..runs.spec import normalise
from ..runs.workspace import atomic_write_text
from ..study import trial as trials

PROPOSALS = "proposals.json"
FORMAT = 2
#: what a proposal was placed for: the paper's model (its linear first estimate, then the
#: surrogates' least residual), P(meet) (feasibility), space-filling (too few finished runs), or
#: the posterior's shrinking after a match (--identify)
KINDS = ("model", "feasibility", "fill", "identify")


@dataclass(frozen=True)
class Proposal:
    iteration: int
    kind: str
    run_id: str  # its trial's id when it was proposed
    coded: tuple[float, ...]
    values: dict[str, float] | None = None  # SI; absent in the oldest files (then from ``coded``)
    p_meet: float | None = None

    def to_json(self) -> dict[str, Any]:
        out = {
            "iteration": self.iteration,
            "kind": self.kind,
            "run_id": self.run_id,
            "coded": list(self.coded),
            "values": self.values,
        }
        if self.p_meet is not None:
            out["p_meet"] = self.p_meet
        return out

    @classmethod
    def from_json(cls, d: dict) -> Proposal:
        return cls(
            int(d["iteration"]),
            d.get("kind", "model"),
            d.get("run_id", ""),
            tuple(float(v) for v in d["coded"]),
            d.get("values"),
            d.get("p_meet"),
        )


@dataclass
class LoopState:
    fingerprint: dict
    proposals: list[Proposal]
    rng: np.random.Generator
    #: the feasibility strategy's screening: how many of the design's trials it has asked for, and
    #: whether it stopped there (None: the whole design)
    screening_rows: int | None = None
    screening_stopped: bool = False
    path: Path = field(default=Path(PROPOSALS))

    def count(self, kind: str) -> int:
        return sum(p.kind == kind for p in self.proposals)

    @property
    def iteration(self) -> int:
        """The last iteration proposed (0 before the first)."""
        return max((p.iteration for p in self.proposals), default=0)

    def save(self) -> None:
        data = {
            "format": FORMAT,
            "experiment": self.fingerprint,
            "rng_state": self.rng.bit_generator.state,
            "proposals": [p.to_json() for p in self.proposals],
        }
        if self.screening_rows is not None:
            data["screening"] = {"rows": self.screening_rows, "stopped": self.screening_stopped}
        atomic_write_text(self.path, json.dumps(data, indent=1) + "\n")


def fingerprint(experiment: Experiment, targets: dict, tol: dict, seed: int) -> dict:
    """What a calibration's history means: the space, the targets, the tolerances, the fixed
    material and the rigs' settings."""
    return normalise(
        {
            "parameters": {
                p.name: {"low": p.low, "high": p.high, "scale": p.scale} for p in experiment.space
            },
            "targets": dict(targets),
            "tolerances": dict(tol),
            "material": {"model": experiment.material_model, **experiment.fixed},
            "preset": experiment.preset,
            "seed": experiment.seed,
            **trials.fingerprint(experiment),
            "loop_seed": seed,
            # only when set: a history written before [numerics] existed keeps its fingerprint
            **(
                {"numerics": experiment.numerics.as_dict()}
                if experiment.numerics != Numerics()
                else {}
            ),
            **({"strategy": experiment.strategy} if experiment.strategy != "paper" else {}),
        }
    )


def differences(old: Any, new: Any, where: str = "") -> list[str]:
    """The dotted keys where two nested tables differ."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            sub = f"{where}.{k}" if where else str(k)
            if k not in old or k not in new:
                out.append(sub)
            else:
                out += differences(old[k], new[k], sub)
        return out
    return [] if old == new else [where]


def load_state(
    root: Path, experiment: Experiment, targets: dict, tol: dict, seed: int
) -> LoopState:
    """The state in ``root`` (a new one where there is none); refused when the experiment changed
    since the first proposal (before it, a fix to the experiment during the screening is fine)."""
    path = Path(root) / PROPOSALS
    fp = fingerprint(experiment, targets, tol, seed)
    rng = np.random.default_rng(seed)
    if not path.is_file():
        return LoopState(fp, [], rng, path=path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        raise CalibError(
            "corrupt calibration state; delete it to restart the iterations", path=path
        ) from None
    if isinstance(data, list):  # format 1 (before run ids meant physics): proposals only
        return LoopState(fp, [Proposal.from_json(p) for p in data], rng, path=path)
    if not isinstance(data, dict) or not isinstance(data.get("proposals"), list):
        raise CalibError(
            "corrupt calibration state; delete it to restart the iterations", path=path
        )
    changed = differences(data.get("experiment", {}), fp) if data["proposals"] else []
    if changed:
        shown = ", ".join(changed[:4]) + (
            f" and {len(changed) - 4} more" if len(changed) > 4 else ""
        )
        raise CalibError(
            f"the experiment changed since this calibration started ({shown}); calibrate it in a "
            "new --workspace, or delete proposals.json to restart the iterations here",
            path=path,
            field="experiment",
        )
    if data.get("rng_state"):
        rng.bit_generator.state = data["rng_state"]
    screening = data.get("screening") or {}
    return LoopState(
        fp,
        [Proposal.from_json(p) for p in data["proposals"]],
        rng,
        screening.get("rows"),
        bool(screening.get("stopped", False)),
        path=path,
    )
