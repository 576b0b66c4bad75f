"""Units at the edges: what the experiment file may write, converted once to SI.

Only the handful of units a powder engineer writes for contact parameters are known; anything
else is refused with the list of accepted spellings, rather than guessed.
"""

from __future__ import annotations

from ..errors import CalibError

#: SI unit -> {accepted spelling: factor to SI}
CONVERSIONS: dict[str, dict[str, float]] = {
    "-": {"-": 1.0, "": 1.0, "1": 1.0},
    "Pa": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "GPa": 1e9},
    "kg/m3": {"kg/m3": 1.0, "g/cm3": 1e3, "g/mL": 1e3, "g/ml": 1e3},
    "J/m2": {"J/m2": 1.0, "mJ/m2": 1e-3},
    "J/m3": {"J/m3": 1.0, "kJ/m3": 1e3, "MJ/m3": 1e6},
    "N": {"N": 1.0, "mN": 1e-3, "uN": 1e-6},
    "m": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
    "s": {"s": 1.0, "ms": 1e-3},
}


def factor_to_si(unit: str | None, si_unit: str, *, where: str = "") -> float:
    """Factor f so that value_SI = f * value_in_unit; ``unit`` None means the SI unit."""
    if unit is None:
        return 1.0
    table = CONVERSIONS.get(si_unit, {si_unit: 1.0})
    if unit not in table:
        accepted = ", ".join(repr(u) for u in table if u)
        raise CalibError(
            f"unit {unit!r} is not a unit of {si_unit}; use one of {accepted}", field=where or None
        )
    return table[unit]
