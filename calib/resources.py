"""Where the packaged templates, inputs and experiments live.

An installed wheel carries them inside the package (``calib/_data/...``, see pyproject.toml);
a source checkout has them at the top of the repository.  Both are found the same way.
"""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """``templates``, ``liggghts_inputs`` or ``experiments``."""
    for candidate in (_PKG / "_data" / name, _PKG.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"calib's packaged {name!r} directory is missing (broken install?)")
