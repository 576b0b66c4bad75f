"""The ``calib`` command line: parses arguments and calls the library, nothing else.

Every user mistake is a ``calib.errors.CalibError``: one line on stderr, exit code 2, no
traceback.  Each command group is a module of this package, each rig's own commands its ``cli``
module (``calib dosing ...``, ``calib bfe``).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import signal
import sys
from typing import Annotated

import typer

from .. import __version__
from ..errors import CalibError
from ..rigs import rig_cli_modules
from ..runner.interrupt import interrupted, interruptible
from . import archive, calibrate, fields, screening, simulate, studies

# plain help (no rich markup: it would eat "[cluster.slurm]" and other bracketed words in help
# texts)
app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help=(
        "Calibrate the DEM contact parameters of a powder in LIGGGHTS against the FT4 BFE test and "
        "its test cycle, compressibility, shear cell and heap: screening (run plackett-burman), "
        "calibration (optimise), posterior (posterior), and what the posterior predicts for "
        "another experiment's rig (predict).  Then predict a dosing wheel with the calibrated "
        "powder (dosing run) and coarse-grain its dumps into continuum fields (cg)."
    ),
)


def _version(value: bool) -> None:
    if value:
        try:
            version = importlib.metadata.version("calib")
        except (
            importlib.metadata.PackageNotFoundError
        ):  # a source tree on PYTHONPATH, not installed
            version = f"{__version__} (not installed)"
        typer.echo(f"calib {version}")
        raise typer.Exit(0)


@app.callback()
def _options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", is_eager=True, callback=_version, help="print calib's version and exit"
        ),
    ] = False,
) -> None:
    pass


for group in (simulate, screening, calibrate, studies, fields, archive):
    group.register(app)
for module in rig_cli_modules():
    importlib.import_module(module).register(app)
#: the app as one Click command: what ``docs/reference/cli.md`` renders (mkdocs-click) and what
#: ``tests/unit/test_docs.py`` parses the documentation's command lines with
click_command = typer.main.get_command(app)


def _stop(signum: int) -> int:
    line, code = interrupted(signum)
    typer.echo(line, err=True)
    return code


def main(argv: list[str] | None = None) -> int:
    """Console entry point: CalibError -> one line on stderr, exit code 2 (1 for RunFailed, a
    simulation the command needs failed); Ctrl-C, SIGTERM and SIGHUP stop the running simulations
    and say how to resume (exit code 128 + the signal)."""
    with interruptible() as received:
        try:
            code = app(
                args=argv, standalone_mode=False
            )  # typer turns KeyboardInterrupt into exit code 130
        except CalibError as exc:
            if received:
                return _stop(received[0])
            typer.echo(f"calib: error: {exc}", err=True)
            return getattr(exc, "exit_code", 2)
        except typer.Exit as exc:
            code = exc.exit_code
        except (typer.Abort, KeyboardInterrupt):
            return _stop(received[0] if received else signal.SIGINT)
        except Exception as exc:
            if (
                received
            ):  # the clean-up after a signal failed in another way: still say how to resume
                return _stop(received[0])
            # click's usage errors (typer vendors click, so recognise them by their interface)
            if hasattr(exc, "show") and hasattr(exc, "exit_code"):
                exc.show()
                return int(exc.exit_code) or 2
            raise
        if received:
            return _stop(received[0])
        return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
