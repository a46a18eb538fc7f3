"""The errors a user can cause, and how the command line reports them.

Every mistake a user can make (a bad option, an out-of-range duration, a broken file)
raises a subclass of `PuncturesError`. The CLI turns it into one line on stderr and the
exit code the error carries, never a traceback; library users catch the class they need.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_DAMAGED = 1  # the data checked is damaged or a check failed
EXIT_USAGE = 2  # a usage error or bad input


class PuncturesError(Exception):
    """Base class: a problem the user can fix, reported as one line."""

    exit_code = EXIT_USAGE


class InvalidInput(PuncturesError, ValueError):
    """A value, option or file field is wrong.

    `field` names what is wrong (a dotted path for nested files, such as
    `protocol.delay_ms`), `message` says why and what is allowed.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


class DamagedData(PuncturesError):
    """Data on disk is damaged, truncated or was tampered with."""

    exit_code = EXIT_DAMAGED
