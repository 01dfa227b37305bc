"""SUMO's options as the installed SUMO knows them, and the options a ``.sumocfg`` or a command
line gives.

The option table is SUMO's own (``sumo --save-template``, read once per process): every option's
long name, its synonyms, its section (``output``, ``report``, ...) and its type (``BOOL``,
``FILE``, ...). A ``.sumocfg`` may spell an option by its long name or a synonym, in any section
(SUMO 1.28 and 1.29 accept both); a command line gives ``--name value``, ``--name=value``, ``-x
value`` or, for a ``BOOL``, ``--name`` alone (SUMO takes a following ``true``/``false`` as its
value).
"""

from __future__ import annotations

import functools
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from perl_sumo.errors import ConfigError
from perl_sumo.sim.sumo.files import parse_root, tag_name

BOOL_VALUES = frozenset({"true", "false", "1", "0", "on", "off", "yes", "no", "t", "f", "x", "-"})
"""The words SUMO reads as a boolean value."""


@dataclass(frozen=True)
class Option:
    """One SUMO option."""

    name: str
    """Its long name (``summary-output``)."""
    section: str
    """Its section in SUMO's configuration template (``output``, ``report``, ...)."""
    type: str
    """SUMO's type name (``BOOL``, ``FILE``, ``STR``, ``TIME``, ...)."""


@functools.cache
def option_table() -> dict[str, Option]:
    """Every spelling SUMO accepts (long name, synonym) -> its :class:`Option`, from the
    installed ``sumo --save-template``; ConfigError if SUMO cannot say."""
    import sumolib

    binary = sumolib.checkBinary("sumo")
    with tempfile.TemporaryDirectory(prefix="perl_sumo_options_") as tmp:
        path = Path(tmp) / "template.xml"
        done = subprocess.run(
            [binary, "--save-template", str(path)], capture_output=True, timeout=60, check=False
        )
        if done.returncode != 0 or not path.exists():
            raise ConfigError(f"{binary} --save-template failed: cannot read SUMO's options")
        root = ET.parse(path).getroot()
    table: dict[str, Option] = {}
    for section in root:
        for elem in section:
            option = Option(elem.tag, section.tag, elem.get("type", "STR"))
            for spelling in [elem.tag, *(elem.get("synonymes") or "").split()]:
                table.setdefault(spelling, option)
    return table


def option(spelling: str) -> Option | None:
    """The option SUMO knows by ``spelling`` (without dashes), or ``None``."""
    return option_table().get(spelling)


def sumocfg_options(path: Path, key: str = "sumocfg") -> dict[str, str]:
    """The options a ``.sumocfg`` sets: long name -> value (an option SUMO does not know is
    left out: SUMO itself refuses it when it starts)."""
    out: dict[str, str] = {}
    for elem in parse_root(Path(path), key).iter():
        known = option(tag_name(elem))
        if known is not None and elem.get("value") is not None:
            out[known.name] = elem.get("value", "").strip()
    return out


def split_args(args: Sequence[str], key: str) -> list[tuple[Option, str]]:
    """``args`` (SUMO command-line arguments) as (option, value) pairs, a ``BOOL`` given alone
    as ``true``; ConfigError ``"<key>: ..."`` naming an argument that is not an option SUMO
    knows or an option without its value."""
    out: list[tuple[Option, str]] = []
    j = 0
    while j < len(args):
        arg = str(args[j])
        if not arg.startswith("-") or arg in ("-", "--"):
            raise ConfigError(f"{key}: {arg!r} is not an option (give '--name', then its value)")
        name, eq, value = arg.lstrip("-").partition("=")
        known = option(name)
        if known is None:
            raise ConfigError(f"{key}: {arg!r} is not an option of this SUMO (sumo --help)")
        j += 1
        if not eq:
            nxt = str(args[j]) if j < len(args) else None
            if known.type == "BOOL":
                value = "true"
                if nxt is not None and nxt.lower() in BOOL_VALUES:
                    value, j = nxt, j + 1
            elif nxt is None:
                raise ConfigError(f"{key}: {arg} needs a value")
            else:
                value, j = nxt, j + 1
        out.append((known, value))
    return out


def is_true(value: str) -> bool:
    """Whether SUMO reads the boolean option value ``value`` as true."""
    return value.strip().lower() in ("true", "1", "on", "yes", "t", "x")
