"""Exceptions that the CLI turns into one-line messages instead of tracebacks."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class PerlSumoError(Exception):
    """Base of every error that is the user's input, not a bug."""


class ConfigError(PerlSumoError):
    """A scenario file or parameter is wrong; the message names the file and the key."""


class PlantError(PerlSumoError):
    """The plant cannot go on (for example a platoon vehicle left the simulation)."""


def did_you_mean(name: str, valid: Iterable[str]) -> str:
    """A message suffix: ``" (did you mean 'x'?)"`` for a close match, else the valid names."""
    valid = list(valid)
    close = difflib.get_close_matches(name, valid, n=1)
    if close:
        return f" (did you mean '{close[0]}'?)"
    return f" (valid: {', '.join(valid)})"
