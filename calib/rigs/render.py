"""Jinja rendering of LIGGGHTS decks.

Templates are looked up first in the user's template directory (an override of any packaged
template or partial, same file name), then in the packaged ``templates/``.  Undefined variables
are errors (StrictUndefined), so a template never renders a silent blank into a deck.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import jinja2

from ..errors import CalibError
from ..material.particles import bisphere_offsets, prime_seed
from ..material.properties import Material
from ..material.timestep import Numerics
from ..resources import data_dir


def environment(user_dir: Path | None = None) -> jinja2.Environment:
    search = []
    if user_dir is not None:
        user_dir = Path(user_dir)
        if not user_dir.is_dir():
            raise CalibError("template directory does not exist", path=user_dir)
        search.append(str(user_dir))
    search.append(str(data_dir("templates")))
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(search),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
    env.filters["g"] = _g
    return env


def _g(value: float) -> str:
    """A number as LIGGGHTS reads it, stable to the byte: 9 significant digits."""
    return f"{float(value):.9g}"


def render(name: str, context: dict, user_dir: Path | None = None) -> str:
    env = environment(user_dir)
    try:
        return env.get_template(name).render(**context)
    except jinja2.TemplateNotFound as exc:
        raise CalibError(
            f"template {exc.name!r} not found", path=user_dir or data_dir("templates")
        ) from None
    except jinja2.UndefinedError as exc:
        raise CalibError(
            f"template {name}: {exc.message}", path=user_dir or data_dir("templates")
        ) from None
    except jinja2.TemplateSyntaxError as exc:
        raise CalibError(
            f"template syntax error line {exc.lineno}: {exc.message}", path=exc.filename
        ) from None


def template_version(name: str, user_dir: Path | None = None) -> str:
    """Hash of the template and of every template it includes, as resolved on the search path
    (so a user override changes it, and an unrelated template does not).  The sources are read
    each time (an edited template is another version); only their parse is remembered."""
    env = environment(user_dir)
    h = hashlib.sha256()
    todo, seen = [name], set()
    while todo:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        try:
            source, filename, _ = env.loader.get_source(env, current)
        except jinja2.TemplateNotFound:
            raise CalibError(
                f"template {current!r} not found", path=user_dir or data_dir("templates")
            ) from None
        h.update(current.encode() + b"\0" + source.encode())
        todo.extend(_referenced(source))
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=256)
def _referenced(source: str) -> tuple[str, ...]:
    """The templates a source includes or imports, sorted.  Parsing the FT4 deck takes some 30 ms
    and a calibration asks for a spec's version hundreds of times."""
    from jinja2 import meta

    return tuple(
        sorted(t for t in meta.find_referenced_templates(environment().parse(source)) if t)
    )


def partials_context(
    material: Material,
    *,
    shape: str,
    sphere_radius: float,
    aspect_ratio: float,
    seed: int,
    n_particles: int,
    numerics: Numerics,
) -> dict:
    """The variables of the shared material and particle partials (every deck that includes
    them)."""
    return {
        "seeds": {
            name: prime_seed(seed, i)
            for i, name in enumerate(("template", "distribution", "insert"))
        },
        "material": material,
        "property_lines": material.property_lines(),
        "pair_model": material.pair_style(),
        "model_switches": numerics.model_switches(),
        "multisphere": shape == "bisphere",
        "sphere_radius": sphere_radius,
        "sphere_offset": bisphere_offsets(sphere_radius, aspect_ratio),
        "density": material["density"],
        "n_particles": n_particles,
    }


#: a third wall type's pair values: a property's entry is a number as text ("0": a smooth
#: surface; "1": a rough one, on which a grain sticks before it slides) or "powder" (the
#: powder-powder value)
THIRD_TYPE_SMOOTH = {"coefficientFriction": "0", "coefficientRollingFriction": "0"}
THIRD_TYPE_ROUGH = {"coefficientFriction": "1"}


def third_wall_type_lines(lines: list[str], overrides: dict[str, str]) -> list[str]:
    """The material's property lines (two atom types: 1 the powder, 2 the walls) for three, where
    type 3 is a wall like type 2 but for the properties in ``overrides`` (see ``THIRD_TYPE_SMOOTH``
    and ``THIRD_TYPE_POWDER``)."""
    out = []
    for line in lines:
        words = line.split()
        if "peratomtype" in words:
            k = words.index("peratomtype")
            out.append(" ".join([*words[: k + 1], *words[k + 1 :], words[-1]]))
        elif "peratomtypepair" in words:
            k = words.index("peratomtypepair")
            v11, v12, _, v22 = words[k + 2 :]
            given = overrides.get(words[k - 1])
            if given is None:
                v13, v23, v33 = v12, v22, v22
            else:
                v13 = v23 = v33 = v11 if given == "powder" else given
            matrix = [v11, v12, v13, v12, v22, v23, v13, v23, v33]
            out.append(" ".join([*words[:k], "peratomtypepair", "3", *matrix]))
        else:
            out.append(line)
    return out
