"""The one exception the command line shows as a one-line message: bad input.

``UserError`` names the file, field or option, the value and what is allowed. It subclasses
``ValueError`` so library callers can keep catching that. Any other exception is a bug and keeps
its traceback.
"""

from __future__ import annotations


class UserError(ValueError):
    """Bad input: a file, field or option whose value is not allowed (the message says which)."""


class UnknownName(UserError, KeyError):
    """A name (robot, controller, terrain, condition, ...) that is not among the allowed ones."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""
