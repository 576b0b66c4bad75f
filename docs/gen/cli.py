"""docs/reference/cli.md: every command and option of ``calib``, rendered by mkdocs-click from the
Typer app itself (``calib.cli.app.click_command``), each command under its full name."""

import mkdocs_gen_files

PAGE = """# Command line

Every command of `calib` and each of its options, from the command line's own definition. Each
command's `--help` prints the same.

::: mkdocs-click
    :module: calib.cli.app
    :command: click_command
    :prog_name: calib
    :depth: 1
    :style: plain
    :list_subcommands: true
"""

with mkdocs_gen_files.open("reference/cli.md", "w") as f:
    f.write(PAGE)
