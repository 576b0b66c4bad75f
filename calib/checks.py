"""Checks of the values read from a TOML file: each mistake one ``calib.errors.CalibError``
naming the file and the field (``experiment.py`` and every rig's settings and measurements)."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any, NamedTuple

from .errors import CalibError


class KeyDoc(NamedTuple):
    """What the reference (``docs/reference/experiment-file.md``) says of one key of a TOML table:
    its meaning, its unit, the values allowed and, where neither the loader's kind of the key nor
    its default tells, its type; ``default`` says in words a default that is no value (``None``:
    another setting's, or one the deck derives)."""

    meaning: str
    unit: str = "-"
    allowed: str = ""
    type: str = ""
    default: str = ""


def fail(path: Path, field_: str, message: str) -> CalibError:
    return CalibError(message, path=path, field=field_)


def reraise(exc: CalibError, path: Path, field_: str | None = None) -> CalibError:
    """``exc`` (raised without a file) as the error of ``path``, at ``field_`` or its own field."""
    return CalibError(exc.detail, path=path, field=field_ or exc.field)


def join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def unknown(
    path: Path, where: str, key: str, known: Iterable[str], what: str = "field"
) -> CalibError:
    """``unknown field 'tolerence'; did you mean 'tolerance'? known: ...``"""
    names = sorted(known)
    close = difflib.get_close_matches(key, names, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ";"
    return fail(path, join(where, key), f"unknown {what} {key!r}{hint} known: {', '.join(names)}")


def check_keys(path: Path, where: str, table: dict[str, Any], known: Iterable[str]) -> None:
    known = tuple(known)
    for key in table:
        if key not in known:
            raise unknown(path, where, key, known)


def table(path: Path, where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise fail(path, where, f"must be a table, got {value!r}")
    return value


def string(path: Path, where: str, value: Any) -> str:
    if not isinstance(value, str):
        raise fail(path, where, f"must be a string, got {value!r}")
    return value


def boolean(path: Path, where: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise fail(path, where, f"must be true or false (a TOML boolean, unquoted), got {value!r}")
    return value


def positive_int(path: Path, where: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise fail(path, where, f"must be a positive integer, got {value!r}")
    return value


def number(path: Path, where: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(path, where, f"must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise fail(path, where, f"must be positive, got {value!r}")
    return float(value)


def choice(path: Path, where: str, value: Any, choices: Iterable[str]) -> str:
    choices = tuple(choices)
    if string(path, where, value) not in choices:
        raise fail(path, where, f"must be one of {', '.join(choices)}, got {value!r}")
    return value
