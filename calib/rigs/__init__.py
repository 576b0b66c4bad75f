"""The rigs, found by name.

A rig is a package: its ``rig`` module holds the module-level ``RIG`` (a
``calib.rigs.base.Rig``), and an optional ``cli`` module adds its commands to ``calib``
(``register(app)``).  The built-in rigs are listed here; a rig in another package registers
itself with an entry point in the group ``calib.rigs`` (``my_rig = "my_package.my_rig.rig"``, the
module that holds its ``RIG``).
Nothing outside ``calib.rigs`` imports a rig's package: the core asks ``get_rig``, the
command line ``rig_cli_modules``.
"""

from __future__ import annotations

import importlib
from functools import cache
from importlib.metadata import entry_points

from ..errors import CalibError
from .base import CalibratedRig, Rig

__all__ = ["CalibratedRig", "Rig", "get_rig", "rig_cli_modules", "rig_names"]

BUILT_IN = {
    "ft4_bfe": "calib.rigs.ft4.rig",
    "dosing_wheel": "calib.rigs.dosing.rig",
    "heap": "calib.rigs.heap.rig",
    "compressibility": "calib.rigs.compressibility.rig",
    "shear_cell": "calib.rigs.shear_cell.rig",
    "contact": "calib.rigs.contact.rig",
}


@cache
def _modules() -> dict[str, str]:
    found = dict(BUILT_IN)
    for ep in entry_points(group="calib.rigs"):
        found.setdefault(ep.name, ep.module)  # "package.module" or "package.module:RIG": the module
    return found


def rig_names() -> list[str]:
    """The names of every rig: the built-in ones and those of the ``calib.rigs`` entry points."""
    return sorted(_modules())


@cache
def get_rig(name: str) -> Rig:
    """The rig called ``name`` (imported when first asked for)."""
    module = _modules().get(name)
    if module is None:
        raise CalibError(f"no rig named {name!r}; known: {', '.join(rig_names())}", field="deck")
    rig = importlib.import_module(module).RIG
    if rig.name != name:
        raise CalibError(
            f"the rig in {module} calls itself {rig.name!r}, registered as {name!r}", field="deck"
        )
    return rig


def rig_cli_modules() -> list[str]:
    """The ``cli`` modules of the rigs' packages that have one (their packages are imported, the
    rigs themselves not)."""
    from importlib.util import find_spec

    out = []
    for module in _modules().values():
        cli = module.rsplit(".", 1)[0] + ".cli"
        try:
            if find_spec(cli) is not None:
                out.append(cli)
        except ModuleNotFoundError:
            continue
    return out
