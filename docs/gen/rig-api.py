"""docs/reference/rig-api.md: the rig interface (the base classes, the registry and a run's spec),
rendered by mkdocstrings from the docstrings of the code."""

import mkdocs_gen_files

PAGE = """# Rig API

The interface a rig implements and the functions the core finds rigs with: what
[Writing a rig](../rigs/writing-a-rig.md) builds on. Generated from the code's docstrings.

## The rig classes

::: calib.rigs.base.Rig

::: calib.rigs.base.CalibratedRig

::: calib.rigs.scalar.ScalarRig

::: calib.rigs.scalar.Scalar

::: calib.rigs.scalar.Measured

## Loading a settings table

::: calib.rigs.base.load_settings_table

## The registry

::: calib.rigs
    options:
      members: [get_rig, rig_names, rig_cli_modules, BUILT_IN]
      show_root_heading: false

## A run's spec

::: calib.rigs.base.run_spec

::: calib.runs.spec
"""

with mkdocs_gen_files.open("reference/rig-api.md", "w") as f:
    f.write(PAGE)
