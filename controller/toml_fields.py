"""Reading TOML files into checked values, with one-line errors that say where and what.

Usage::

    data = read_toml(path, what="tour file")              # ConfigError on I/O or syntax
    x = number(table.get("hold"), "tour.toml: waypoint 3", "hold", "a number >= 0")
    check_keys(table, ("hold", "name"), where)            # unknown keys, with "did you mean"

Every error reads ``<where>: key '<key>': expected <what>, got <value> (<its kind>)``, on one
line: control characters in keys and strings are shown escaped (``"a\\nb"``). Numbers are read
without overflow (a 400-digit integer is refused, not converted to inf) and, where the caller
gives a range, checked against it. Shared by the tour files (:mod:`controller.tour`) and the
gimbal config (:mod:`controller.config`).
"""

from __future__ import annotations

import difflib
import math
import sys
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from controller.errors import ConfigError

__all__ = [
    "boolean",
    "check_keys",
    "error",
    "escaped",
    "kind",
    "loads_toml",
    "number",
    "read_toml",
    "show",
    "string",
    "table",
    "vector",
    "wrong",
]


def loads_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text; a syntax error becomes a ``ConfigError`` naming ``source``, line, column."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        # tomllib's message carries "(at line L, column C)".
        raise ConfigError(f"{source}: expected valid TOML, got a syntax error: {err}") from None
    except RecursionError:
        # tomllib parses nested arrays and inline tables recursively: ~500 levels exhaust it.
        raise ConfigError(
            f"{source}: expected arrays and inline tables nested a few levels deep, got "
            "nesting too deep to read"
        ) from None
    except ValueError as err:
        # int() refuses more than sys.get_int_max_str_digits() digits (4300 by default).
        if "digits" not in str(err):
            raise
        raise ConfigError(
            f"{source}: expected numbers of a sensible size, got an integer of more than "
            f"{sys.get_int_max_str_digits()} digits"
        ) from None


def read_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """Read and parse the UTF-8 TOML file at ``path``; every failure is one ``ConfigError``."""
    source = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as err:
        raise ConfigError(f"{source}: expected a readable {what}, got {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{source}: expected UTF-8 text, got byte {err.object[err.start]:#04x} at offset "
            f"{err.start}"
        ) from None
    return loads_toml(text, source)


def show(value: Any) -> str:
    """A value as it would be written in TOML (true, nan, "text"), cut short if long."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float) and not math.isfinite(value):
        text = "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    elif isinstance(value, int) and value.bit_length() > 200:
        text = f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    elif isinstance(value, int | float):
        text = repr(value)
    elif isinstance(value, str):
        text = '"' + escaped(value.replace("\\", "\\\\").replace('"', '\\"')) + '"'
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(show(v) for v in value) + "]"
    elif isinstance(value, Mapping):
        text = "{ " + ", ".join(f"{k} = {show(v)}" for k, v in value.items()) + " }"
    else:  # dates and times
        text = str(value)
    return text if len(text) <= 80 else text[:77] + "..."


#: TOML's short escapes; other control characters are shown as \\uXXXX.
_ESCAPES = {"\n": "\\n", "\t": "\\t", "\r": "\\r", "\b": "\\b", "\f": "\\f"}


def escaped(text: str) -> str:
    """``text`` with every character that is not printable (newlines, controls, line and
    paragraph separators) escaped, so that a message stays one line."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else _ESCAPES.get(c, f"\\u{ord(c):04x}") for c in text)


def kind(value: Any) -> str:
    for types, name in [
        (bool, "a boolean"),
        (int, "an integer"),
        (float, "a float"),
        (str, "a string"),
        (list | tuple, "an array"),
        (Mapping, "a table"),
    ]:
        if isinstance(value, types):
            return name
    return "a date/time"


def error(where: str, key: str, expected: str, got: str) -> ConfigError:
    return ConfigError(f"{where}: key '{key}': expected {expected}, got {got}")


def wrong(where: str, key: str, expected: str, value: Any) -> ConfigError:
    """The error for a value of the wrong type or out of range: shows the value and its kind."""
    return error(where, key, expected, f"{show(value)} ({kind(value)})")


def check_keys(
    table: Mapping[str, Any], valid: Sequence[str], where: str, prefix: str = ""
) -> None:
    for key in table:
        if key not in valid:
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
            raise ConfigError(
                f"{where}: unknown key '{prefix}{escaped(show(key)[1:-1])}'{hint}; expected one "
                "of: " + ", ".join(prefix + v for v in valid)
            )


def _finite(value: Any) -> float | None:
    """``value`` as a finite float, or None (not a number, a bool, NaN, inf, or an integer too
    large for a float)."""
    # bool is an int in Python but `deg = true` is a mistake, not 1 degree.
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def number(
    value: Any,
    where: str,
    key: str,
    what: str = "a finite number",
    *,
    lo: float | None = None,
    hi: float | None = None,
) -> float:
    """A finite number within [``lo``, ``hi``] where given; ``what`` says what is expected
    (with the range, for the message)."""
    x = _finite(value)
    if x is None or (lo is not None and x < lo) or (hi is not None and x > hi):
        raise wrong(where, key, what, value)
    return x


def vector(value: Any, n: int, where: str, key: str, what: str) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise wrong(where, key, what, value)
    if len(value) != n:
        raise error(where, key, what, f"{show(value)} ({len(value)} elements)")
    out = []
    for i, v in enumerate(value, start=1):
        x = _finite(v)
        if x is None:
            detail = (
                kind(v)
                if isinstance(v, bool) or not isinstance(v, int | float)
                else ("too large" if isinstance(v, int) else "not finite")
            )
            raise error(
                where,
                key,
                f"{what}, all finite numbers",
                f"{show(value)} (element {i} is {detail})",
            )
        out.append(x)
    return tuple(out)


def table(value: Any, where: str, key: str, what: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise wrong(where, key, what, value)
    return value


def string(value: Any, where: str, key: str) -> str:
    if not isinstance(value, str):
        raise wrong(where, key, "a string", value)
    return value


def boolean(value: Any, where: str, key: str) -> bool:
    if not isinstance(value, bool):
        raise wrong(where, key, "true or false", value)
    return value
