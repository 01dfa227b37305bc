"""Exceptions that the CLI turns into one-line messages instead of tracebacks."""

from __future__ import annotations

import difflib
import reprlib
from collections.abc import Iterable

SHOW_CHARS = 80
"""Longest quotation of a user's value in a message [characters]."""

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = SHOW_CHARS
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 8


class PerlSumoError(Exception):
    """Base of every error that is the user's input, not a bug."""


class ConfigError(PerlSumoError):
    """A scenario file or parameter is wrong; the message names the file and the key."""


class PlantError(PerlSumoError):
    """The plant cannot go on (for example a platoon vehicle left the simulation)."""


class RouteEnd(PlantError):
    """The platoon's leader arrived at the end of its route: the run ends there normally
    (status ``ok``, its end time in the record), not ``aborted``."""


def show(value: object, limit: int = SHOW_CHARS) -> str:
    """``value`` quoted for a message: its repr on one line, at most ``limit`` characters.

    The repr is bounded before it is built (nested and long containers are elided), so a huge
    or self-similar value (a YAML alias bomb) costs no more than a short one.
    """
    return clip(_REPR.repr(value), limit)


def clip(text: str, limit: int = SHOW_CHARS) -> str:
    """``text`` (a message part that may hold a user's value) on one line, cut to ``limit``."""
    text = " ".join(str(text).splitlines())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def did_you_mean(name: str, valid: Iterable[str]) -> str:
    """A message suffix: ``" (did you mean 'x'?)"`` for a close match, else the valid names."""
    valid = [str(v) for v in valid]
    if not valid:
        return " (none defined)"
    close = difflib.get_close_matches(str(name)[:SHOW_CHARS], valid, n=1)
    if close:
        return f" (did you mean {show(close[0])}?)"
    listed = ", ".join(show(v, 40).strip("'\"") for v in valid[:12])
    return f" (valid: {listed}{', ...' if len(valid) > 12 else ''})"
