"""Reading configuration files with every input bounded before use.

Formation, scenario, fleet, inventory and Zenoh files all come through :func:`read_text_file`: a regular file
(a FIFO or a device would block or never end), at most :data:`MAX_FILE_BYTES`, valid UTF-8. YAML is scanned
before it is composed, so a document nested deeper than :data:`MAX_YAML_DEPTH` or with more than
:data:`MAX_YAML_ALIASES` aliases (whose expansion grows exponentially) is refused with one line instead of a
``RecursionError`` or a long stall. Each problem is raised as the caller's error class (``FormationError`` or
``ConfigError``), naming the file.
"""

from __future__ import annotations

import json
import math
import os
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

import yaml
from pydantic import ValidationError

from agent.errors import TriformError

MAX_FILE_BYTES: Final = 4 * 1024 * 1024
"""Largest configuration file read (bytes); the project's own are a few kB, a 1000-robot fleet file ~100 kB."""
MAX_YAML_DEPTH: Final = 64
"""Deepest nesting of YAML collections accepted; the project's files nest 4 levels."""
MAX_YAML_ALIASES: Final = 1000
"""Most YAML aliases (``*name``) accepted in one file."""
MAX_YAML_NODES: Final = 1_000_000
"""Most values a file may stand for once its aliases are expanded (what a validator walks through)."""

ErrorFactory = Callable[[str, list[str]], TriformError]


def read_text_file(path: Path, error: ErrorFactory) -> str:
    """The text of ``path``, a regular UTF-8 file of at most :data:`MAX_FILE_BYTES`; else ``error(path, [...])``."""
    src = str(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise error(src, [f"cannot read: {exc.strerror or exc}"]) from None
    if not stat.S_ISREG(st.st_mode):
        raise error(src, ["not a regular file"])
    if st.st_size > MAX_FILE_BYTES:
        raise error(src, [f"{st.st_size} bytes, more than the {MAX_FILE_BYTES} a configuration file may have"])
    try:
        # Opening without O_NONBLOCK cannot hang here: the file was a regular one a moment ago, and a swap for a
        # FIFO in between is refused by the size cap on what is read.
        with open(path, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise error(src, [f"cannot read: {exc.strerror or exc}"]) from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(src, [f"more than the {MAX_FILE_BYTES} bytes a configuration file may have"])
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise error(src, [f"not UTF-8 text (byte {exc.start}, line {line})"]) from None


_OPEN = (
    yaml.BlockMappingStartToken,
    yaml.BlockSequenceStartToken,
    yaml.FlowMappingStartToken,
    yaml.FlowSequenceStartToken,
)
_CLOSE = (yaml.BlockEndToken, yaml.FlowMappingEndToken, yaml.FlowSequenceEndToken)


_Loader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader where PyYAML was built with it (10x faster), else the pure-Python one; same results."""


def _yaml_bounds_problem(text: str) -> str | None:
    """What makes ``text`` too deep or too aliased to compose, or ``None``; the scanner is iterative."""
    depth = aliases = 0
    for token in yaml.scan(text, Loader=_Loader):
        if isinstance(token, _OPEN):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                line = token.start_mark.line + 1
                return f"nested more than {MAX_YAML_DEPTH} levels deep (line {line})"
        elif isinstance(token, _CLOSE):
            depth -= 1
        elif isinstance(token, yaml.AliasToken):
            aliases += 1
            if aliases > MAX_YAML_ALIASES:
                return f"more than {MAX_YAML_ALIASES} YAML aliases"
    return None


def _expanded_size(root: yaml.Node) -> int | None:
    """How many nodes ``root`` stands for with every alias expanded, or ``None`` if an alias refers to itself."""
    size: dict[int, int] = {}
    open_: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            kids: list[yaml.Node] = []
            if isinstance(node, yaml.SequenceNode):
                kids = list(node.value)
            elif isinstance(node, yaml.MappingNode):
                kids = [n for pair in node.value for n in pair]
            size[key] = 1 + sum(size[id(k)] for k in kids)
            open_.discard(key)
            continue
        if key in size:
            continue
        if key in open_:
            return None
        open_.add(key)
        stack.append((node, True))
        if isinstance(node, yaml.SequenceNode):
            stack.extend((k, False) for k in node.value if id(k) not in size)
        elif isinstance(node, yaml.MappingNode):
            stack.extend((k, False) for pair in node.value for k in pair if id(k) not in size)
    return size[id(root)]


def parse_yaml_documents(text: str, source: str, error: ErrorFactory) -> list[Any]:
    """Every non-empty YAML document of ``text``; bounds checked first (see the module's docstring)."""
    try:
        problem = _yaml_bounds_problem(text)
        if problem is not None:
            raise error(source, [problem])
        loader = _Loader(text)
        docs: list[Any] = []
        try:
            while loader.check_node():
                root = loader.get_node()
                n = _expanded_size(root)
                if n is None:
                    raise error(source, ["a YAML alias refers to a value that contains it"])
                if n > MAX_YAML_NODES:
                    too_many = f"stands for {n} values with its aliases expanded, more than {MAX_YAML_NODES}"
                    raise error(source, [too_many])
                doc = loader.construct_document(root)
                if doc is not None:
                    docs.append(doc)
        finally:
            loader.dispose()
        return docs
    except yaml.YAMLError as exc:
        raise error(source, [f"not valid YAML: {exc}".replace("\n", " ")]) from None
    except (RecursionError, MemoryError):
        raise error(source, ["too deeply nested or too large to read"]) from None


def read_yaml_documents(path: Path, error: ErrorFactory) -> list[Any]:
    """Every non-empty YAML document of the file ``path``, read with :func:`read_text_file`."""
    return parse_yaml_documents(read_text_file(path, error), str(path), error)


def read_yaml(path: Path, error: ErrorFactory) -> Any:
    """The one YAML document of ``path`` (``None`` when empty); more than one is an error."""
    docs = read_yaml_documents(path, error)
    if len(docs) > 1:
        raise error(str(path), [f"holds {len(docs)} YAML documents, expected one"])
    return docs[0] if docs else None


def pydantic_problems(err: ValidationError) -> list[str]:
    """One line per validation problem: ``field.sub[2]: message`` (``<root>`` for the document itself, unless a
    check of the whole document raised it: its message names the fields)."""
    out = []
    for e in err.errors():
        loc = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in e["loc"]).lstrip(".")
        if not loc and e["type"] == "value_error":  # a whole-document check names its own fields
            out.append(str(e["msg"]).removeprefix("Value error, "))
        else:
            out.append(f"{loc or '<root>'}: {e['msg']}")
    return out


def finite_json(value: Any) -> tuple[Any, int]:
    """``value`` with every non-finite float replaced by ``None`` (and numpy scalars and arrays made plain),
    and how many were replaced: JSON has no NaN or infinity, and a reader must not meet them."""
    replaced = 0

    def clean(v: Any) -> Any:
        nonlocal replaced
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        if hasattr(v, "tolist") and callable(v.tolist):  # numpy scalars and arrays
            return clean(v.tolist())
        if isinstance(v, float) and not math.isfinite(v):
            replaced += 1
            return None
        return v

    return clean(value), replaced


def dumps_strict(value: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``value`` (see :func:`finite_json`); a type JSON cannot hold is a ``TypeError``."""
    return json.dumps(finite_json(value)[0], indent=indent, allow_nan=False)


def write_json(path: Path, value: Any, indent: int | None = 2) -> None:
    """Write ``value`` as strict JSON, atomically (a reader never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(dumps_strict(value, indent) + "\n")
    tmp.replace(path)
