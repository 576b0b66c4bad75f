"""A material: a complete, validated set of SI property values for one contact model, and the
LIGGGHTS lines that set it (atom type 1 the powder, type 2 every wall)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import CalibError
from .adhesion import to_si
from .catalogue import (
    CATALOGUE,
    CONTACT_MODELS,
    LIGGGHTS_HARD_LIMIT,
    LIGGGHTS_SOFT_LIMIT,
    check_value,
)


@dataclass(frozen=True)
class Material:
    """A complete, validated set of SI property values for one contact model."""

    model: str
    values: dict[str, float] = field(default_factory=dict)

    @classmethod
    def build(
        cls,
        model: str,
        values: dict[str, float],
        *,
        where: str = "material",
        radius: float | None = None,
    ) -> Material:
        """The material of ``values`` (SI) over the model's defaults.  A stress Bond number
        stays unresolved until the sphere ``radius`` (m) is known (here or ``at_size``)."""
        if model not in CONTACT_MODELS:
            raise CalibError(
                f"contact_model must be one of {CONTACT_MODELS}, got {model!r}",
                field="contact_model",
            )
        full: dict[str, float] = {}
        for name, prop in CATALOGUE.items():
            if model in prop.models and prop.sets is None:
                full[name] = prop.default
        for name, v in values.items():
            check_value(name, v, where=f"{where}.{name}")
            if model not in CATALOGUE[name].models:
                raise CalibError(
                    f"{name} does not belong to contact model {model!r} (it is used by "
                    f"{', '.join(CATALOGUE[name].models)})",
                    field=f"{where}.{name}",
                )
            full[name] = float(v)
        for name in values:
            target = CATALOGUE[name].sets
            if target is None:
                continue
            if target in values:
                raise CalibError(f"give {target} or {name}, not both", field=f"{where}.{name}")
            # the SI value (and a wall twin that follows it) comes when the size is known
            full.pop(target)
            if f"{target}_wall" not in values:
                full.pop(f"{target}_wall", None)
        # a wall twin that was not given follows its particle value
        for name in list(full):
            twin = f"{name}_wall"
            if twin in full and twin not in values:
                full[twin] = full[name]
        material = cls(model=model, values=full)
        return material.at_size(radius, where=where) if radius is not None else material

    def replaced(self, overrides: dict[str, float], *, where: str = "--set") -> Material:
        """This material with ``overrides``: a value replaces whatever set its property before (an
        SI value its stress Bond number, and back), and a wall twin that followed its particle
        value follows the new one."""
        base = dict(self.values)
        for name in overrides:
            si = CATALOGUE[name].sets or name
            for other in [n for n in base if n != name and (CATALOGUE[n].sets or n) == si]:
                base.pop(other)
            twin = f"{si}_wall"
            if twin in base and twin not in overrides and base[twin] == self.values.get(si):
                base.pop(twin)
        return Material.build(self.model, {**base, **overrides}, where=where)

    @property
    def resolved(self) -> bool:
        """True when every value is SI (no stress Bond number waits for a particle size)."""
        return not any(CATALOGUE[name].sets for name in self.values)

    def check_resolved(self) -> None:
        """Refuse a material whose stress Bond numbers are not SI values yet."""
        if not self.resolved:
            raise CalibError(
                "a stress Bond number has no SI value before the particle size is known "
                "(Material.at_size)",
                field="material",
            )

    def at_size(self, radius: float, *, where: str = "material") -> Material:
        """This material for spheres of ``radius`` (m): stress Bond numbers become SI values."""
        if self.resolved:
            return self
        values = {k: v for k, v in self.values.items() if CATALOGUE[k].sets is None}
        for name, bond in self.values.items():
            target = CATALOGUE[name].sets
            if target is None:
                continue
            try:
                si = to_si(name, bond, values, self.model, radius)
            except CalibError as exc:
                raise CalibError(exc.detail, field=f"{where}.{name}") from None
            prop = CATALOGUE[target]
            if not prop.low <= si <= prop.high:
                raise CalibError(
                    f"{name} = {bond:g} is {target} = {si:.4g} {prop.unit} for spheres of "
                    f"{radius * 1e3:g} mm, outside its range "
                    f"[{prop.low:g}, {prop.high:g}] {prop.unit}",
                    field=f"{where}.{name}",
                )
            values[target] = si
            twin = f"{target}_wall"
            if twin in CATALOGUE and twin not in values:
                values[twin] = si
        return Material(self.model, dict(sorted(values.items())))

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def pair(self, name: str) -> tuple[float, float, float, float]:
        """peratomtypepair 2 matrix (11, 12, 21, 22) of a property with a wall twin."""
        pp = self.values[name]
        pw = self.values.get(f"{name}_wall", pp)
        return (pp, pw, pw, pw)

    def _moduli(self) -> tuple[float, float]:
        v = self.values
        return v["youngs_modulus"], v.get("youngs_modulus_wall", v["youngs_modulus"])

    @property
    def soft(self) -> bool:
        """A modulus below what LIGGGHTS accepts in SI units without ``soft_particles yes``
        (it stops with "youngsModulus >= 5e6 required" otherwise)."""
        return min(self._moduli()) < LIGGGHTS_SOFT_LIMIT

    @property
    def hard(self) -> bool:
        """A modulus above what LIGGGHTS accepts in SI units without ``hard_particles yes`` (a
        steel wall; it stops with "youngsModulus <= 1e9 required" otherwise)."""
        return max(self._moduli()) > LIGGGHTS_HARD_LIMIT

    def switches(self) -> dict[str, bool]:
        """The LIGGGHTS switches this material needs (for a deck's plan, hashed into its run id):
        empty for a material between the two limits, so that its decks keep their ids."""
        return {
            k: True
            for k, on in (("soft_particles", self.soft), ("hard_particles", self.hard))
            if on
        }

    def property_lines(self) -> list[str]:
        """``fix ... property/global`` lines for LIGGGHTS (2 atom types)."""
        self.check_resolved()
        v = self.values
        lines = [f"{switch} yes" for switch in self.switches()]
        lines += [
            "fix m_E all property/global youngsModulus peratomtype "
            f"{v['youngs_modulus']:.9g} {v['youngs_modulus_wall']:.9g}",
            "fix m_nu all property/global poissonsRatio peratomtype "
            f"{v['poisson_ratio']:.9g} {v['poisson_ratio']:.9g}",
        ]

        def pair_line(tag: str, prop: str, name: str) -> str:
            return f"fix m_{tag} all property/global {prop} peratomtypepair 2 " + " ".join(
                f"{x:.9g}" for x in self.pair(name)
            )

        lines.append(pair_line("e", "coefficientRestitution", "restitution"))
        lines.append(pair_line("mu", "coefficientFriction", "friction"))
        lines.append(pair_line("mur", "coefficientRollingFriction", "rolling_friction"))
        if self.model == "eepa":
            k = v["plasticity_ratio"]
            lines.append(
                "fix m_k2 all property/global UnloadingStiffness peratomtypepair 2 "
                f"{k:.9g} {k:.9g} {k:.9g} {k:.9g}"
            )
            kc = v["adhesion_stiffness_ratio"]
            lines.append(
                "fix m_kc all property/global coefficientAdhesionStiffness peratomtypepair 2 "
                f"{kc:.9g} {kc:.9g} {kc:.9g} {kc:.9g}"
            )
            f0 = v["pull_off_force"]
            lines.append(
                "fix m_f0 all property/global pullOffForce peratomtypepair 2 "
                f"{f0:.9g} {f0:.9g} {f0:.9g} {f0:.9g}"
            )
            lines.append(pair_line("gs", "surfaceEnergy", "surface_energy"))
            lines.append(
                "fix m_cex all property/global adhesionExponent scalar "
                f"{v['adhesion_exponent']:.9g}"
            )
            lines.append(
                f"fix m_dex all property/global overlapExponent scalar {v['overlap_exponent']:.9g}"
            )
        else:
            lines.append(pair_line("ced", "cohesionEnergyDensity", "cohesion_energy_density"))
        return lines

    def pair_style(self) -> str:
        """The ``model ...`` arguments shared by ``pair_style gran`` and ``fix wall/gran``."""
        if self.model == "eepa":
            return "model edinburgh tangential history rolling_friction epsd2"
        return "model hertz tangential history cohesion sjkr2 rolling_friction epsd2"
