"""The one YAML reader for files users write (recipes, object sets, plans, grids, dataset cards).

PyYAML's safe loader builds no Python objects, but it still lets a small file cost unbounded
time and memory: aliases that expand exponentially (a "billion laughs" bomb), nesting deep
enough to exhaust the interpreter's stack, binary files read as text. This reader composes the
document with limits and refuses each of those, and every tag outside the YAML core schema
(``!!python/object``...), with ``file:line:column`` marks.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from tacticli.errors import FormatError, InputError

MAX_DEPTH = 64  # nesting of mappings and sequences
MAX_ALIASES = 100  # alias uses per document
MAX_ALIAS_NODES = 10_000  # nodes the aliases may add when expanded
MAX_BYTES = 16 << 20

_CORE = "tag:yaml.org,2002:"
# the tags a safe document may carry: what SafeLoader resolves plain scalars to, and the collections
KNOWN_TAGS = frozenset(
    _CORE + t for t in ("str", "int", "float", "bool", "null", "seq", "map", "timestamp", "merge")
)


class YamlError(FormatError):
    """A YAML file is malformed, not text or over a limit; the message starts file:line:column."""


def _where(file: str, mark: Any) -> str:
    return f"{file}:{mark.line + 1}:{mark.column + 1}" if mark is not None else file


class _Composer(yaml.SafeLoader):
    """SafeLoader whose composer counts depth and alias expansion and checks tags."""

    def __init__(self, text: str, file: str) -> None:
        super().__init__(text)
        self._file = file
        self._depth = 0
        self._aliases = 0
        self._alias_nodes = 0
        self._sizes: dict[int, int] = {}
        self._open: set[str] = set()  # anchors of the collections being composed

    def _fail(self, mark: Any, msg: str) -> YamlError:
        return YamlError(f"{_where(self._file, mark)}: {msg}")

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise self._fail(event.start_mark, f"more than {MAX_ALIASES} aliases")
            if event.anchor in self._open:
                raise self._fail(event.start_mark, "recursive alias")
            anchor = self.anchors.get(event.anchor)
            if anchor is not None:
                self._alias_nodes += self._size(anchor, event.start_mark)
                if self._alias_nodes > MAX_ALIAS_NODES:
                    raise self._fail(
                        event.start_mark,
                        f"aliases expand to more than {MAX_ALIAS_NODES:,} nodes",
                    )
            return super().compose_node(parent, index)
        self._depth += 1
        event = self.peek_event()
        if self._depth > MAX_DEPTH:
            raise self._fail(event.start_mark, f"nested deeper than {MAX_DEPTH} levels")
        anchor = getattr(event, "anchor", None)
        if anchor is not None:
            self._open.add(anchor)
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
            self._open.discard(anchor)
        if node.tag not in KNOWN_TAGS:
            raise self._fail(node.start_mark, f"unsupported tag {node.tag!r}")
        return node

    def _size(self, root: yaml.Node, mark: Any) -> int:
        """Nodes under ``root`` with aliases expanded (iterative; shared nodes memoised)."""
        stack: list[tuple[yaml.Node, bool]] = [(root, False)]
        open_: set[int] = set()
        while stack:
            node, done = stack.pop()
            key = id(node)
            if key in self._sizes and not done:
                continue
            kids = _children(node)
            if done:
                open_.discard(key)
                self._sizes[key] = 1 + sum(self._sizes[id(k)] for k in kids)
                if self._sizes[key] > MAX_ALIAS_NODES:
                    raise self._fail(mark, f"aliases expand to more than {MAX_ALIAS_NODES:,} nodes")
                continue
            if key in open_:
                raise self._fail(mark, "recursive alias")
            open_.add(key)
            stack.append((node, True))
            stack.extend((k, False) for k in kids if id(k) not in self._sizes)
        return self._sizes[id(root)]


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for kv in node.value for n in kv]
    return []


def read_text(path: str | os.PathLike[str], what: str = "") -> str:
    """A file's text; a missing, huge or binary (not UTF-8, NUL bytes) file is a one-line error."""
    p = Path(path)
    label = f"cannot read {what}" if what else "cannot read"
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_BYTES + 1)
    except OSError as exc:
        raise InputError(f"{label}: {exc.strerror}", path=p) from exc
    if len(data) > MAX_BYTES:
        raise YamlError(f"{p}: larger than {MAX_BYTES >> 20} MiB; expected a YAML text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise YamlError(f"{p}:{line}:1: not a text file (not UTF-8); expected YAML") from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise YamlError(f"{p}:{line}:1: not a text file (NUL byte); expected YAML") from None
    return text


def compose(text: str, file: str) -> yaml.Node | None:
    """The document's node tree (marks kept), within the limits above."""
    loader = _Composer(text, file)
    try:
        return loader.get_single_node()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        raise YamlError(f"{_where(file, mark)}: not valid YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise YamlError(f"{file}: not valid YAML: {exc}".splitlines()[0]) from None
    except RecursionError:  # a limit above should always come first
        raise YamlError(f"{file}: nested too deeply") from None
    finally:
        loader.dispose()


def construct(node: yaml.Node | None) -> Any:
    """The plain value (dicts, lists, str, numbers, bools, None, dates) of a composed node."""
    if node is None:
        return None
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_document(node)
    finally:
        loader.dispose()


def loads(text: str, file: str = "<string>") -> Any:
    """Parse YAML text safely (see the module docstring)."""
    return construct(compose(text, file))


def load_yaml(path: str | os.PathLike[str], what: str = "") -> Any:
    """The parsed document; a missing file or bad YAML raises a one-line error naming the file."""
    return loads(read_text(path, what), str(path))
