"""docs/reference/observables.md: what a run of each rig measures (its ``observables``, with their
units), from the rigs themselves; a rig's optional measurements are those its ``full_settings``
switch on."""

import tempfile

import mkdocs_gen_files

from calib.rigs import CalibratedRig, get_rig, rig_names

out = [
    "# Observables\n\n"
    "What one run of each rig measures: the numbers in its `result.json` and in the trials' "
    "columns (a response model is fitted to each of a calibrated rig's). Generated from the "
    "rigs at build time.\n\n"
]
with tempfile.TemporaryDirectory() as tmp:
    for name in rig_names():
        rig = get_rig(name)
        out.append(f'## {rig.label or name} {{#{name.replace("_", "-")}}}\n\n`deck = "{name}"`')
        extra, when = {}, ""
        if isinstance(rig, CalibratedRig):
            t = rig.settings_table
            out.append(f", settings in [`[{t}]`](experiment-file.md#{t.replace('_', '-')})")
            if rig.full_settings:
                full = rig.configured(rig.load_settings(tmp, dict(rig.full_settings)))
                extra = {k: u for k, u in full.observables.items() if k not in rig.observables}
                when = f"when `[{t}]` asks for it"
        out.append(".\n\n| observable | unit | measured |\n|---|---|---|\n")
        out += [f"| `{k}` | {u} | always |\n" for k, u in rig.observables.items()]
        out += [f"| `{k}` | {u} | {when} |\n" for k, u in extra.items()]
        out.append("\n")

with mkdocs_gen_files.open("reference/observables.md", "w") as f:
    f.write("".join(out))
