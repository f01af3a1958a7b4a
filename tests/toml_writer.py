"""A small TOML writer for tests that mutate the shipped files (tomllib only reads).

Top-level tables become ``[name]`` sections and arrays of tables ``[[name]]``; anything deeper
is written inline. Strings are basic strings with every control character escaped.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def key(name: str) -> str:
    return name if _BARE.fullmatch(name) else string(name)


def string(text: str) -> str:
    out = []
    for c in text:
        if c == '"':
            out.append('\\"')
        elif c == "\\":
            out.append("\\\\")
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return string(v)
    if isinstance(v, list | tuple):
        depth, inner = 0, v  # [[[...]]] without recursion: fuzzers nest 600 deep
        while isinstance(inner, list | tuple) and len(inner) == 1:
            if not isinstance(inner[0], list | tuple):
                break
            depth, inner = depth + 1, inner[0]
        if depth:
            return "[" * depth + value(inner) + "]" * depth
        return "[" + ", ".join(value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{key(k)} = {value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {type(v).__name__}")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


def dumps(data: Mapping[str, Any]) -> str:
    """``data`` as TOML text that ``tomllib.loads`` reads back equal."""
    lines = [
        f"{key(k)} = {value(v)}"
        for k, v in data.items()
        if not isinstance(v, Mapping) and not _is_table_array(v)
    ]
    for k, v in data.items():
        if isinstance(v, Mapping):
            lines.append(f"\n[{key(k)}]")
            lines += [f"{key(a)} = {value(b)}" for a, b in v.items()]
        elif _is_table_array(v):
            for item in v:
                lines.append(f"\n[[{key(k)}]]")
                lines += [f"{key(a)} = {value(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"
