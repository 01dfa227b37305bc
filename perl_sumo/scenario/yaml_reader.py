"""Reading a scenario file's YAML safely: no duplicate keys, bounded alias expansion, one-line
errors for unreadable, binary, oversized or malformed files."""

from __future__ import annotations

import typing
from pathlib import Path

import yaml

from perl_sumo.errors import ConfigError, clip, show

MAX_FILE_BYTES = 16 * 2**20
"""Largest scenario file read [bytes]; the shipped one is a few kB."""

MAX_NODES = 100_000
"""Most YAML nodes a file may hold once its aliases are expanded (the shipped file has a few
hundred); more is refused before anything is built, so an alias bomb cannot hang the loader."""

_MERGE_TAG = "tag:yaml.org,2002:merge"


class StrictLoader(yaml.SafeLoader):
    """A SafeLoader that refuses repeated mapping keys and documents too large once expanded."""

    def __init__(self, text: str, label: str) -> None:
        super().__init__(text)
        self.label = label

    def compose_document(self) -> yaml.Node:
        node = super().compose_document()
        _check_size(node, self.label)
        return node

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict:
        if isinstance(node, yaml.MappingNode):
            seen: dict[typing.Any, yaml.Mark] = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node, deep=True)
                mark = key_node.start_mark
                try:
                    first = seen.get(key)
                except TypeError:  # unhashable: SafeLoader's own error says so
                    continue
                if first is not None:
                    at = (
                        f"line {first.line + 1}"
                        if first.line != mark.line
                        else f"column {first.column + 1} of the same line"
                    )
                    raise ConfigError(
                        f"{self.label}: line {mark.line + 1}: duplicate key {show(key)} "
                        f"(first given at {at})"
                    )
                seen[key] = mark
        return super().construct_mapping(node, deep)


def _check_size(root: yaml.Node, label: str) -> None:
    """Refuse a document whose aliases expand to more than MAX_NODES nodes, or a cyclic one."""
    sizes: dict[int, int] = {}
    open_: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in open_:
            raise ConfigError(
                f"{label}: line {node.start_mark.line + 1}: an alias refers to a node that "
                f"contains it (a recursive structure)"
            )
        open_.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            children: typing.Iterable[yaml.Node] = node.value
        elif isinstance(node, yaml.MappingNode):
            children = (n for pair in node.value for n in pair)
        else:
            children = ()
        for child in children:
            total += size(child)
            if total > MAX_NODES:
                raise ConfigError(
                    f"{label}: line {node.start_mark.line + 1}: the YAML expands to more than "
                    f"{MAX_NODES} nodes once its aliases are resolved (an alias bomb?)"
                )
        open_.discard(key)
        sizes[key] = total
        return total

    size(root)


def read_yaml(path: Path) -> typing.Any:
    """The data of the YAML file ``path``; ConfigError (one line, naming the file) otherwise."""
    label = str(path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ConfigError(
                f"{label}: file is larger than {MAX_FILE_BYTES // 2**20} MiB; "
                f"a scenario file is a few kB"
            )
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{label}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{label}: is a folder, not a scenario file") from None
    except OSError as exc:
        raise ConfigError(f"{label}: cannot read ({exc.strerror or exc})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{label}: not a UTF-8 text file (byte {exc.start} is "
            f"{show(data[exc.start : exc.start + 1])})"
        ) from None
    try:
        loader = StrictLoader(text, label)  # refuses non-printable characters at once
        try:
            return loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.reader.ReaderError as exc:
        char = exc.character if isinstance(exc.character, int) else ord(exc.character)
        raise ConfigError(
            f"{label}: not a YAML text file (character #x{char:04x} at position "
            f"{exc.position} is not allowed)"
        ) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{label}: malformed YAML{at}: {clip(problem)}") from None
    except RecursionError:
        raise ConfigError(f"{label}: malformed YAML: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ConfigError(f"{label}: malformed YAML: {clip(str(exc))}") from None
