"""The one error type users see: a single line naming the file, the field or row, and the problem.

The CLI catches :class:`InputError` and prints ``error: <message>`` with exit
code 2, never a traceback. Planning code raises it for inputs it cannot use
(an infeasible assignment, an empty UE set) so scripts can tell bad input from
a crash.
"""

from __future__ import annotations


class InputError(Exception):
    """Bad user input: a config file, CSV, model file or argument that cannot be used."""

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))  # always one line


class InfeasibleError(InputError):
    """A planning problem with no allowed solution (e.g. every pair excluded)."""
