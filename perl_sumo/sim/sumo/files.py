"""The one reader of SUMO's input files: ``.sumocfg`` options, route and additional files, vTypes.

Every module that looks into a scenario's SUMO files (the validation
:mod:`perl_sumo.sim.sumo.check`, the demand model :mod:`perl_sumo.sim.sumo.demand`, the plant and
the car-following baselines) reads them through this module, so they all see the same files:

* a ``.sumocfg`` option under any spelling SUMO accepts in a configuration file: its long name or
  a synonym (:data:`OPTION_NAMES`; checked against SUMO 1.28, which accepts each of them in a
  ``.sumocfg`` and writes the long name with ``--save-configuration``), in any section;
* list values separated by commas or white space, relative to the ``.sumocfg``'s folder;
* gzipped inputs (any name, e.g. ``.rou.xml.gz``): detected by their magic bytes, as SUMO does;
* SUMO's load order: the additional files first, then the route files.
"""

from __future__ import annotations

import difflib
import gzip
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from perl_sumo.errors import ConfigError

OPTION_NAMES: dict[str, str] = {
    "net-file": "net-file",
    "net": "net-file",
    "n": "net-file",
    "route-files": "route-files",
    "routes": "route-files",
    "r": "route-files",
    "additional-files": "additional-files",
    "additional": "additional-files",
    "a": "additional-files",
    "begin": "begin",
    "b": "begin",
    "end": "end",
    "e": "end",
}
"""The ``.sumocfg`` options read here, under every spelling SUMO accepts -> the long name."""

TRAFFIC_TAGS = frozenset(
    {"vehicle", "flow", "trip", "person", "personFlow", "container", "containerFlow"}
)
"""Elements of a route or additional file that put traffic on the road."""

GZIP_MAGIC = b"\x1f\x8b"
"""The first two bytes of a gzipped file."""


@dataclass(frozen=True)
class SumoConfig:
    """The inputs a ``.sumocfg`` names (paths resolved against its folder, not checked)."""

    path: Path
    """The configuration [resolved path]."""
    net: Path | None
    """Its ``net-file``; ``None`` if it names none."""
    route_files: tuple[Path, ...] = ()
    """Its ``route-files``, in order."""
    additional_files: tuple[Path, ...] = ()
    """Its ``additional-files``, in order."""
    begin_s: float | None = None
    """Its ``begin`` if it gives one [s]."""
    end_s: float | None = None
    """Its ``end`` if it gives a non-negative one (SUMO's default -1: none) [s]."""

    @property
    def inputs(self) -> tuple[Path, ...]:
        """The additional files, then the route files: the order in which SUMO loads them."""
        return self.additional_files + self.route_files


def read_sumocfg(path: Path | str, key: str = "sumocfg") -> SumoConfig:
    """Read the options of :data:`OPTION_NAMES` from the configuration ``path``.

    Raises
    ------
    ConfigError
        ``"<key>: ..."``: the file is missing, unreadable or not XML, or ``begin``/``end`` is not
        a time.
    """
    path = Path(path).resolve()
    if not path.exists():
        raise ConfigError(f"{key}: file not found: {path}")
    options: dict[str, str] = {}
    for elem in parse_root(path, key).iter():
        name = OPTION_NAMES.get(tag_name(elem))
        if name is not None and elem.get("value") is not None:
            options[name] = elem.get("value", "").strip()
    folder = path.parent

    def resolve(name: str) -> Path:
        p = Path(name)
        return (p if p.is_absolute() else folder / p).resolve()

    begin = end = None
    if "begin" in options:
        begin = parse_time(options["begin"], f"{key}: {path}: begin")
    if "end" in options:
        end = parse_time(options["end"], f"{key}: {path}: end")
        end = None if end < 0 else end
    return SumoConfig(
        path,
        resolve(options["net-file"]) if options.get("net-file") else None,
        tuple(resolve(n) for n in split_list(options.get("route-files", ""))),
        tuple(resolve(n) for n in split_list(options.get("additional-files", ""))),
        begin,
        end,
    )


def open_xml(path: Path | str) -> IO[bytes] | gzip.GzipFile:
    """Open ``path`` for reading, gunzipping it if it starts with the gzip magic bytes."""
    with open(path, "rb") as fh:
        gzipped = fh.read(2) == GZIP_MAGIC
    if gzipped:
        return gzip.open(path, "rb")
    return open(path, "rb")


def parse_root(path: Path, key: str) -> ET.Element:
    """The root element of the XML file ``path`` (gzipped or not); ConfigError if unreadable."""
    try:
        with open_xml(path) as fh:
            return ET.parse(fh).getroot()
    except ET.ParseError as exc:
        raise ConfigError(f"{key}: {path} is not valid XML ({one_line(exc)})") from None
    except OSError as exc:
        raise ConfigError(f"{key}: cannot read {path} ({exc.strerror or exc})") from None


def iter_top(path: Path, key: str) -> Iterator[ET.Element]:
    """Stream the children of the root element of ``path`` (each with its subtree), dropping
    each once consumed; ConfigError if the file is unreadable or not XML."""
    try:
        with open_xml(path) as fh:
            depth, root = 0, None
            for event, elem in ET.iterparse(fh, events=("start", "end")):
                if event == "start":
                    depth += 1
                    if depth == 1:
                        root = elem
                    continue
                depth -= 1
                if depth == 1:
                    yield elem
                    assert root is not None
                    root.clear()
    except ET.ParseError as exc:
        raise ConfigError(f"{key}: {path} is not valid XML ({one_line(exc)})") from None
    except OSError as exc:
        raise ConfigError(f"{key}: cannot read {path} ({exc.strerror or exc})") from None


def find_vtype(config: SumoConfig, vtype: str, key: str = "sumocfg") -> dict[str, str] | None:
    """All attributes of vType ``vtype`` (top level or in a ``<vTypeDistribution>``) as the
    configuration's additional and route files define it; ``None`` if none does (SUMO's
    built-in types such as ``DEFAULT_VEHTYPE``)."""
    for path in config.inputs:
        for elem in iter_top(path, key):
            tag = tag_name(elem)
            candidates = [elem] if tag == "vType" else []
            if tag == "vTypeDistribution":
                candidates = [v for v in elem if tag_name(v) == "vType"]
            for v in candidates:
                if v.get("id") == vtype:
                    return dict(v.attrib)
    return None


def defines_traffic(config: SumoConfig, key: str = "sumocfg") -> bool:
    """Whether the configuration's additional or route files put any traffic on the road
    (an element of :data:`TRAFFIC_TAGS`)."""
    return any(tag_name(e) in TRAFFIC_TAGS for path in config.inputs for e in iter_top(path, key))


def defines_signals(config: SumoConfig, key: str = "sumocfg") -> bool:
    """Whether the network or the additional files define a traffic light (``<tlLogic>``)."""
    paths = [*([config.net] if config.net is not None else []), *config.additional_files]
    return any(tag_name(e) == "tlLogic" for path in paths for e in iter_top(path, key))


def split_list(value: str) -> list[str]:
    """A SUMO list option's entries (separated by commas and/or white space)."""
    return [v for v in re.split(r"[,\s]+", value) if v]


def tag_name(elem: ET.Element) -> str:
    """An element's tag without its XML namespace ("" for comments)."""
    return elem.tag.rsplit("}", 1)[-1] if isinstance(elem.tag, str) else ""


def one_line(exc: BaseException) -> str:
    """An exception's message on one line."""
    return " ".join(str(exc).split()) or type(exc).__name__


def parse_number(value: str, what: str) -> float:
    """A finite number; ConfigError ``"<what>: ..."`` otherwise."""
    try:
        x = float(value)
    except ValueError:
        raise ConfigError(f"{what}: '{value}' is not a number") from None
    if not math.isfinite(x):
        raise ConfigError(f"{what}: '{value}' is not a finite number")
    return x


def parse_time(value: str, what: str) -> float:
    """A SUMO time: seconds, or ``[[D:]H:]M:S`` [s]."""
    value = value.strip()
    if ":" not in value:
        return parse_number(value, what)
    parts = value.split(":")
    if len(parts) > 4:
        raise ConfigError(f"{what}: '{value}' is not a time")
    total = 0.0
    for part, unit in zip(reversed(parts), (1.0, 60.0, 3600.0, 86400.0), strict=False):
        total += parse_number(part, what) * unit
    return total


def fmt_s(t: float | None) -> str:
    """A time or length for a message: 3600 -> '3600', 4.615384 -> '4.615'."""
    if t is None:
        return "none"
    return f"{t:.3f}".rstrip("0").rstrip(".")


def hint(name: str, valid: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for a close match among ``valid``, or the list if short."""
    valid = list(valid)
    if not valid:
        return ""
    close = difflib.get_close_matches(name, valid[:5000], n=1)
    if close:
        return f" (did you mean '{close[0]}'?)"
    if len(valid) <= 10:
        return f" (defined: {', '.join(sorted(valid))})"
    return ""
