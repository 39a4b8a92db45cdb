"""How values, types and conditions are written in messages, docs and TOML output."""

from __future__ import annotations

import difflib
import math
from collections.abc import Sequence
from typing import Any

# A condition on a sibling key in the same section: (key, allowed values); None = key absent.
Condition = tuple[str, tuple[Any, ...]]

TYPE_DESC = {
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "true or false",
    "list[float]": "a list of numbers",
    "list[int]": "a list of integers",
}
"""Schema type name -> how messages describe it."""


def num(x: float) -> str:
    """Compact number formatting for ranges."""
    return f"{x:g}"


def toml_str(s: str) -> str:
    """A TOML basic string literal."""
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif o < 0x20 or o == 0x7F:
            out.append(f"\\u{o:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def toml_value(v: Any) -> str:
    """Serialise a schema value (bool, int, float, str, list/tuple of those) as TOML."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite float {v!r}")
        return repr(v)
    if isinstance(v, str):
        return toml_str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def fmt_value(v: Any) -> str:
    """A value as it appears in messages (TOML-like, but NaN/inf shown as such)."""
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{...}"
    if isinstance(v, str):
        return "'" + v.replace("\\", "\\\\").replace("'", "\\'") + "'"
    try:
        return toml_value(v)
    except (TypeError, ValueError):
        return repr(v)


def toml_type_name(v: Any) -> str:
    """The TOML type name of a parsed value, for wrong-type messages."""
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, dict):
        return "table"
    return type(v).__name__


def condition_text(cond: Condition, section: str = "") -> str:
    """``without k`` / ``when k = 'a'`` / ``when k is one of 'a', 'b'`` (``section.k`` if given)."""
    key, allowed = cond
    if section:
        key = f"{section}.{key}"
    if allowed == (None,):
        return f"without {key}"
    if len(allowed) == 1:
        return f"when {key} = {fmt_value(allowed[0])}"
    return f"when {key} is one of " + ", ".join(fmt_value(a) for a in allowed)


def condition_holds(cond: Condition, values: Any) -> bool:
    """Whether ``values`` (one section's key -> value mapping) satisfies ``cond``."""
    key, allowed = cond
    return values.get(key) in allowed


def suggest(word: str, candidates: Sequence[str]) -> str:
    """'; did you mean 'x'?' or ''."""
    match = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f"; did you mean '{match[0]}'?" if match else ""
