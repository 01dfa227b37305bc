"""Exceptions that the CLI turns into one-line messages instead of tracebacks."""


class PerlSumoError(Exception):
    """Base of every error that is the user's input, not a bug."""


class ConfigError(PerlSumoError):
    """A scenario file or parameter is wrong; the message names the file and the key."""


class PlantError(PerlSumoError):
    """The plant cannot go on (for example a platoon vehicle left the simulation)."""
