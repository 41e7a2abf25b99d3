"""TOML text from plain tables (the standard library reads TOML but does not write it).

Enough for the files the tools generate: strings, booleans, integers, finite floats, arrays of
those, nested tables and arrays of tables. Keys are bare where TOML allows it, quoted otherwise.
"""

from __future__ import annotations

import json
import math
import re

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _string(text: str) -> str:
    """A TOML basic string: JSON's escapes, which TOML shares, and DEL escaped too (TOML wants it)."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _key(key: str) -> str:
    return key if _BARE.fullmatch(key) else _string(key)


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"TOML has no finite value for {value}")
        return repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(item) for item in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _is_table_array(value) -> bool:
    return isinstance(value, list | tuple) and bool(value) and all(isinstance(item, dict) for item in value)


def dumps(table: dict, _prefix: str = "") -> str:
    """The TOML text of ``table`` (``tomllib.loads(dumps(t)) == t`` for the supported types)."""
    lines, nested = [], []
    for key, value in table.items():
        if isinstance(value, dict) or _is_table_array(value):
            nested.append((key, value))
        else:
            lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in nested:
        name = f"{_prefix}{_key(key)}"
        if isinstance(value, dict):
            lines.append(f"\n[{name}]")
            lines.append(dumps(value, f"{name}.").rstrip("\n"))
        else:
            for item in value:
                lines.append(f"\n[[{name}]]")
                lines.append(dumps(item, f"{name}.").rstrip("\n"))
    return "\n".join(line for line in lines if line != "").lstrip("\n") + "\n"
