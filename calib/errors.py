"""The one error type for user mistakes.

Anything the user can fix (a bad file, a bad value, a missing binary) raises ``CalibError``
with one line that names the file, the field and what is wrong.  The CLI turns it into that line
on stderr and exit code 2.  A simulation that ran and failed is *not* an error: it is data
(``status`` and ``reason`` in its ``result.json``).
"""

from __future__ import annotations


class CalibError(Exception):
    """A user mistake, reported as one line and exit code 2."""

    def __init__(self, message: str, *, path: object | None = None, field: str | None = None):
        self.path = None if path is None else str(path)
        self.field = field
        self.detail = message
        parts = []
        if self.path:
            parts.append(self.path)
        if field:
            parts.append(field)
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class RunFailed(CalibError):
    """A simulation a command needs failed (it is recorded in its run directory): one line and exit
    code 1, as for a command whose runs failed."""

    exit_code = 1


class SetupError(CalibError):
    """This machine or cluster cannot run any simulation (LIGGGHTS does not start, workers cannot
    see the workspace): it stops a study, and no run is marked failed for it."""
