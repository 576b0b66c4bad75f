"""docs/reference/experiment-file.md: every table and key experiment.toml accepts, from the loader
itself (calib.config.experiment's KEY_DOCS, the material catalogue, each calibration rig's
tables); a default is what the loader makes of a file that gives none."""

import tempfile
from pathlib import Path

import mkdocs_gen_files

from calib.config import experiment as ex
from calib.config.units import CONVERSIONS
from calib.material.catalogue import CATALOGUE
from calib.rigs import CalibratedRig, get_rig, rig_names

TYPES = {bool: "boolean", int: "integer", float: "number", str: "string", tuple: "list of numbers"}
KINDS = {None: "string", bool: "boolean", int: "integer"}
HEAD = "| key | type | unit | default | allowed | meaning |\n|---|---|---|---|---|---|\n"
#: the sections of this page that a top-level key's table has
SECTIONS = {"parameters", "material", "calibration", "numerics", "measurements", "measured"}


def anchor(name: str) -> str:
    return name.replace("_", "-")


def toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    return f'"{v}"' if isinstance(v, str) else f"{v:g}"


def row(key, doc, value=None, kind="", link="") -> str:
    """One key's line: the doc's type, else the loader's kind, else the default's type."""
    default = doc.default or ("—" if value is None else f"`{toml(value)}`")
    name = f"[`{key}`](#{link})" if link else f"`{key}`"
    cells = [name, doc.type or kind or TYPES.get(type(value), ""), doc.unit, default]
    cells += [doc.allowed or "—", doc.meaning]
    cells = [str(c).replace("|", "\\|").replace("<", "&lt;") for c in cells]
    return "| " + " | ".join(cells) + " |\n"


def table(name, source=None, **values) -> str:
    """The table's keys, their defaults read from ``source`` (or ``values``)."""
    docs = ex.KEY_DOCS[name]
    out = [HEAD]
    for k in ex.TABLE_KEYS[name]:
        d = docs[k]
        value = None if d.default or d.type else values.get(k, getattr(source, k, None))
        out.append(row(k, d, value, link=k if name == "" and k in SECTIONS else ""))
    return "".join(out)


with tempfile.TemporaryDirectory() as tmp:
    (Path(tmp) / "experiment.toml").write_text("[parameters.friction]\nlow = 0.1\nhigh = 0.5\n")
    exp = ex.load_experiment(tmp)
    rigs = [get_rig(n) for n in rig_names() if isinstance(get_rig(n), CalibratedRig)]
    settings = {r.name: r.load_settings(exp.path, {}) for r in rigs}
    full = {r.name: r.configured(r.load_settings(exp.path, dict(r.full_settings))) for r in rigs}

out = [
    "# Experiment file\n\n"
    "Every table and key `experiment.toml` accepts; the loader refuses any other key and names "
    "the known ones. Generated from calib's loader at build time; a default is what the loader "
    "takes when the file does not give the key. Units are part of the key's name where it has "
    "one (`tip_speed_mm_s`).\n\n## Top level {#top-level}\n\n",
    table("", exp, deck=exp.measurements[0].rig_name),
]
out += [
    f"| [`{r.settings_table}`](#{anchor(r.settings_table)}) | table | - | — | — "
    f'| the {r.label} settings (`deck = "{r.name}"`) |\n'
    for r in rigs
]
out.append(
    "\n## `[parameters.NAME]` {#parameters}\n\nOne table per calibrated property; NAME is a "
    "property of [`[material]`](#material).\n\n" + table("parameters.NAME", exp.space["friction"])
)
out.append(
    "\n## `[material]` {#material}\n\n`NAME = value` in the property's SI unit, or "
    '`NAME = { value = ..., unit = "..." }`:\n\n' + table("material.NAME")
)
out.append(
    "\nThe properties (`NAME`), each for the contact models named:\n\n"
    "| property | SI unit | units accepted | default | range | models | meaning |\n"
    "|---|---|---|---|---|---|---|\n"
)
for p in CATALOGUE.values():
    units = ", ".join(u for u in CONVERSIONS.get(p.unit, {p.unit: 1}) if u)
    rng = f"{'(' if p.low_open else '['}{p.low:g}, {p.high:g}]"
    sets = f" (sets {p.sets})" if p.sets else ""
    out.append(
        f"| `{p.name}` | {p.unit} | {units} | {p.default:g} | {rng} | {', '.join(p.models)} "
        f"| {p.description}{sets} |\n"
    )
out.append("\n## `[calibration]` {#calibration}\n\n" + table("calibration", exp))
out.append("\n## `[numerics]` {#numerics}\n\n" + table("numerics", exp.numerics))
out.append(
    "\n## `[[measurements]]` {#measurements}\n\n" + table("measurements") + "| `<rig's table>` "
    "| table | - | — | — | its settings ([measurements.ft4]), over the top-level table |\n"
)
out.append(
    "\n## `[measured]` and `[targets]` {#measured}\n\nEach rig's own: see its section below. "
    "`[targets]` holds a tolerance per error, `<tolerance>_tolerance`.\n\n## Rigs {#rigs}\n\n"
)
for rig in rigs:
    t, s = rig.settings_table, settings[rig.name]
    out.append(f'### `[{t}]` {{#{anchor(t)}}}\n\nThe {rig.label} (`deck = "{rig.name}"`).\n\n')
    out.append(HEAD)
    for key, (attr, kind) in rig.settings_keys.items():
        value = getattr(s, attr)
        if isinstance(kind, float) and value is not None:
            value = value / kind
        elif isinstance(kind, tuple):
            value, kind = tuple(v / kind[1] for v in value), tuple
        kind = KINDS.get(kind, TYPES.get(kind, "number"))
        out.append(row(key, rig.settings_docs[key], value, kind))
    out.append(f"\n#### The {rig.label}'s `[measured]` {{#{anchor(t)}-measured}}\n\n" + HEAD)
    out += [row(k, rig.measured_docs[k]) for k in rig.measured_keys]
    out.append(f"\n#### The {rig.label}'s `[targets]` {{#{anchor(t)}-targets}}\n\n" + HEAD)
    configured = full[rig.name]
    labels = dict(configured.error_tolerances.values())
    for tol, default in configured.default_tolerances.items():
        doc = ex.TARGET_DOC._replace(meaning=ex.TARGET_DOC.meaning.format(label=labels[tol]))
        out.append(row(f"{tol}_tolerance", doc, default))
    out.append("\n")

with mkdocs_gen_files.open("reference/experiment-file.md", "w") as f:
    f.write("".join(out))
