"""CDR of flat messages in one ``struct`` call: the hot path under :mod:`agent.codec`.

A message is *flat* when, once its nested messages are unrolled, it holds only primitives, strings and
fixed-size arrays of primitives (the fleet's RelativePosition, ControlPoint and ControlVelocity, nav_msgs/Odometry,
Twist, TwistStamped). Its layout (the leaves in wire order) is read from the typestore's own definitions, never
restated; for each combination of string lengths one :class:`struct.Struct` with the CDR alignment padding built
in packs or unpacks the whole message at once.

Decoding here accepts only the canonical form, exactly what :func:`Layout.encode` would write for the values it
finds (little-endian, nothing after the last field, every string ending in its NUL and valid UTF-8);
anything else returns ``None`` and the caller decodes with rosbags as before, so what is accepted, and every
error message, stays rosbags' own.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

CDR_LE = b"\x00\x01\x00\x00"
"""Encapsulation header of little-endian plain CDR, as rosbags and every ROS 2 RMW write it."""
_PRIMITIVES = {
    "bool": "?",
    "byte": "B",
    "char": "B",
    "int8": "b",
    "uint8": "B",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
    "float32": "f",
    "float64": "d",
}
STRUCTS_KEPT = 64
"""Structs kept per layout (one per combination of string lengths seen): a hostile sender varying its lengths
costs a rebuild, never memory."""
_NODE_BASE, _NODE_NAME, _NODE_ARRAY = 1, 2, 3
_U32 = struct.Struct("<I")


Leaf = tuple[str, str, int]
"""A leaf in wire order: its dotted path, its struct code (``""`` for a string) and its count (1 unless an array)."""


def leaves(ts: Any, typename: str, prefix: str = "") -> list[Leaf] | None:
    """The leaves of ``typename`` in the typestore ``ts``, nested messages unrolled; ``None`` if any field is a
    sequence, a bounded string or an array of non-primitives (no fixed layout: the caller keeps rosbags)."""
    out: list[Leaf] = []
    for name, (node, detail) in ts.get_msgdef(typename).fields:
        path = prefix + name
        if node == _NODE_BASE and detail == ("string", 0):
            out.append((path, "", 1))
        elif node == _NODE_BASE and detail[0] in _PRIMITIVES:
            out.append((path, _PRIMITIVES[detail[0]], 1))
        elif node == _NODE_NAME:
            inner = leaves(ts, detail, path + ".")
            if inner is None:
                return None
            out.extend(inner)
        elif node == _NODE_ARRAY and detail[0][0] == _NODE_BASE and detail[0][1][0] in _PRIMITIVES:
            out.append((path, _PRIMITIVES[detail[0][1][0]], int(detail[1])))
        else:
            return None
    return out


class Layout:
    """The CDR layout of one flat message type: :meth:`encode` and :meth:`decode` take and give its leaves' values
    in wire order (a string as ``str``, an array as a tuple)."""

    def __init__(self, typename: str, leaf_list: Sequence[Leaf]) -> None:
        self.typename = typename
        self.leaves = tuple(leaf_list)
        self.paths = tuple(p for p, _, _ in self.leaves)
        self._walk = tuple((code, 4 if not code else struct.calcsize(code), count) for _, code, count in self.leaves)
        self._skips = _skips(self._walk)
        fixups: list[tuple[int, int]] = []  # where a string (2 items) or an array (count items) sits in the flat tuple
        at = 0
        for code, _, count in self._walk:
            if not code:
                fixups.append((at, 0))
                at += 2
            else:
                if count > 1:
                    fixups.append((at, count))
                at += count
        self._fixups = tuple(reversed(fixups))
        self._struct = lru_cache(maxsize=STRUCTS_KEPT)(self._build)

    def index(self, path: str) -> int:
        """Where the leaf ``path`` (e.g. ``pose.pose.position.x``) is in the values."""
        return self.paths.index(path)

    def _build(self, lengths: tuple[int, ...]) -> struct.Struct:
        """The struct of the body when the strings are ``lengths`` bytes long (without their NUL)."""
        fmt, off, s = ["<"], 0, iter(lengths)
        for code, size, count in self._walk:
            if pad := -off % size:
                fmt.append(f"{pad}x")
                off += pad
            if not code:
                n = next(s) + 1
                fmt.append(f"I{n}s")
                off += 4 + n
            else:
                fmt.append(f"{count}{code}")
                off += size * count
        return struct.Struct("".join(fmt))

    def encode(self, values: Sequence[Any]) -> bytes:
        """CDR (encapsulation header included) of the leaves' ``values``, byte for byte what rosbags writes."""
        args: list[Any] = []
        lengths: list[int] = []
        for (_, code, count), v in zip(self.leaves, values, strict=True):
            if not code:
                b = v.encode()
                lengths.append(len(b))
                args += (len(b) + 1, b)
            elif count == 1:
                args.append(v)
            else:
                if len(v) != count:
                    raise ValueError(f"{self.typename}: {count} values expected, got {len(v)}")
                args.extend(v)
        return CDR_LE + self._struct(tuple(lengths)).pack(*args)

    def decode(self, raw: bytes | memoryview) -> list[Any] | None:
        """The leaves' values of a canonical payload; ``None`` for anything else (the caller's slow path decides)."""
        total = len(raw)
        if total < 4 or raw[:4] != CDR_LE:
            return None
        lengths: list[int] = []
        off = 0
        for skip in self._skips:
            if skip is None:  # a string: its length, aligned to 4
                off += -off % 4
                if off + 8 > total:
                    return None
                (n,) = _U32.unpack_from(raw, 4 + off)
                if n == 0 or 4 + off + 4 + n > total:
                    return None
                lengths.append(n - 1)
                off += 4 + n
            else:
                off += skip[off % 8]
        st = self._struct(tuple(lengths))
        if 4 + st.size != total:
            return None
        out = list(st.unpack_from(raw, 4))
        for at, count in self._fixups:
            if count:
                out[at : at + count] = [tuple(out[at : at + count])]
                continue
            n, b = out[at], out[at + 1]
            if b[-1:] != b"\x00" or n != len(b):
                return None
            try:
                out[at : at + 2] = [b[:-1].decode()]
            except UnicodeDecodeError:
                return None
        return out


def _skips(walk: Sequence[tuple[str, int, int]]) -> tuple[tuple[int, ...] | None, ...]:
    """The walk to the strings' lengths: ``None`` for a string, and for each run of fixed leaves between them how
    far it reaches from each start offset modulo 8 (alignment makes that depend on where it starts)."""
    out: list[tuple[int, ...] | None] = []
    run: list[tuple[int, int]] = []

    def close() -> None:
        if run:
            ends = []
            for start in range(8):
                off = start
                for size, count in run:
                    off += -off % size + size * count
                ends.append(off - start)
            out.append(tuple(ends))
            run.clear()

    for code, size, count in walk:
        if not code:
            close()
            out.append(None)
        else:
            run.append((size, count))
    close()
    return tuple(out)
