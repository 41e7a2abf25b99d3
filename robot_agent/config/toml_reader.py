"""Decoding TOML configuration files into msgspec Structs, with errors that name the file and the key.

Each configuration file has a schema: a :class:`msgspec.Struct` whose fields are the file's keys,
with their types, bounds (``msgspec.Meta`` constraints) and defaults, and unknown keys forbidden
(``forbid_unknown_fields``): a typo in a key name must not silently fall back to a default.
:func:`decode` turns a file's content into its Struct, and every problem into one
:class:`ConfigError` whose text is a single line, ``FILE: KEY: what is wrong``, so a program can
print it and exit with code 2 before any motor moves. What a schema cannot say (one bound
depending on another key, a formation checked on its path) is checked by the code that builds
the run-time objects from the Structs; :class:`Place` names the file and the key for its errors.
"""

from __future__ import annotations

import math
import os
import re
import stat
import tomllib
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Annotated, Any, TypeVar

import msgspec
from msgspec import Meta, inspect

T = TypeVar("T")

MAX_CONFIG_BYTES = 1 << 20
"""The largest configuration file read [bytes] (a TOML file or a waypoint CSV)."""

Finite = Annotated[float, Meta(description="a finite number")]
Positive = Annotated[float, Meta(gt=0.0)]
NonNegative = Annotated[float, Meta(ge=0.0)]


class Schema(msgspec.Struct, forbid_unknown_fields=True, kw_only=True, omit_defaults=True, frozen=True):
    """Base of every configuration file's Struct: unknown keys are errors, every field is named.

    Subclasses say ``frozen=True`` again (msgspec inherits it; mypy's view of Structs does not)."""


class ConfigError(ValueError):
    """A bad configuration value; ``str()`` is one line: ``file: key: message``."""

    def __init__(self, file: str | FilePath | None, key: str | None, message: str) -> None:
        self.file = str(file) if file is not None else None
        self.key = key
        self.message = message
        where = ": ".join(part for part in (self.file, key) if part)
        super().__init__(f"{where}: {message}" if where else message)


@dataclass(frozen=True)
class Place:
    """Where a decoded table came from: its ``file`` (relative file names inside it are resolved
    against the file's folder) and its dotted ``key`` inside the file ("" for the top level)."""

    file: FilePath | None
    key: str = ""

    def key_name(self, key: str) -> str:
        return f"{self.key}.{key}" if self.key else key

    def at(self, key: str) -> Place:
        """The place of the sub-table ``key``."""
        return Place(self.file, self.key_name(key))

    def error(self, key: str | None, message: str) -> ConfigError:
        """A ConfigError for ``key`` of this table (or the table itself when key is None)."""
        return ConfigError(self.file, self.key_name(key) if key is not None else (self.key or None), message)

    def file_path(self, value: str) -> FilePath:
        """A file named in this table, relative to the folder of the file the table came from."""
        path = FilePath(value).expanduser()
        if not path.is_absolute() and self.file is not None:
            path = self.file.parent / path
        return path


def given_keys(table: msgspec.Struct) -> list[str]:
    """The keys a decoded table's file gave, of those whose absence is None (in field order)."""
    return [name for name in table.__struct_fields__ if getattr(table, name) is not None]


def read_config_bytes(file: str | FilePath) -> bytes:
    """The bytes of a configuration file: a regular file of at most :data:`MAX_CONFIG_BYTES`.

    A device (``/dev/zero``), a FIFO or a socket is refused before anything is read: opened
    non-blocking, so a FIFO without a writer cannot hang the reader, and checked with ``fstat``
    on the open descriptor (the name cannot be swapped between the check and the read)."""
    path = FilePath(file)
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except FileNotFoundError:
        raise ConfigError(path, None, "file not found") from None
    except PermissionError:
        raise ConfigError(path, None, "permission denied") from None
    except OSError as exc:
        raise ConfigError(path, None, f"cannot be opened ({exc.strerror})") from None
    mode = os.fstat(descriptor).st_mode
    if not stat.S_ISREG(mode):
        os.close(descriptor)
        if stat.S_ISDIR(mode):
            raise ConfigError(path, None, "is a directory, expected a file")
        raise ConfigError(path, None, "not a regular file (a device, FIFO or socket)")
    with os.fdopen(descriptor, "rb") as stream:  # a directory opens too, and is refused above
        try:
            data = stream.read(MAX_CONFIG_BYTES + 1)
        except OSError as exc:
            raise ConfigError(path, None, f"cannot be read ({exc.strerror})") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(path, None, f"larger than {MAX_CONFIG_BYTES >> 20} MiB, not a configuration file")
    return data


def read_toml(file: str | FilePath) -> dict[str, Any]:
    """The content of a TOML file; unreadable, special, oversized or malformed files are ConfigErrors."""
    path = FilePath(file)
    data = read_config_bytes(path)
    try:
        return tomllib.loads(data.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, None, f"not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(path, None, "not valid TOML (not UTF-8 text)") from None


def load(file: str | FilePath, schema: type[T]) -> tuple[T, Place]:
    """A TOML file decoded into ``schema``, and its place (for the builder's own checks)."""
    place = Place(FilePath(file))
    return decode(read_toml(file), schema, place), place


def decode(data: Any, schema: type[T], place: Place) -> T:
    """``data`` (a file's content or one of its tables, at ``place``) as a ``schema`` Struct.

    Every number must be finite (TOML allows nan and inf; no key of ours does), integers are
    accepted where numbers are, and nothing else is converted."""
    _check_finite(data, place)
    try:
        return msgspec.convert(data, schema, strict=True)
    except msgspec.ValidationError as exc:
        raise _config_error(str(exc), data, schema, place) from None


def _check_finite(data: Any, place: Place, key: str = "") -> None:
    if isinstance(data, float) and not math.isfinite(data):
        raise place.error(key or None, f"expected a finite number, got {data}")
    if isinstance(data, dict):
        for name, value in data.items():
            _check_finite(value, place, f"{key}.{name}" if key else str(name))
    elif isinstance(data, list):
        for index, value in enumerate(data):
            _check_finite(value, place, f"{key}[{index}]")


# -- msgspec's messages, as ours ------------------------------------------------------------------

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$")
_PART = re.compile(r"\.([^.\[]+)|\[(\d+|\.\.\.)\]")
_NAMES = {
    "int": "an integer",
    "float": "a number",
    "str": "a string",
    "bool": "true or false",
    "array": "an array",
    "object": "a table",
    "date": "a date",
    "time": "a time",
    "datetime": "a date-time",
}
_GOT = {**_NAMES, "bool": "a boolean"}
_MESSAGES: list[tuple[re.Pattern[str], str]] = [
    (re.compile(r"Object missing required field `(?P<field>[^`]+)`"), "missing"),
    (re.compile(r"Object contains unknown field `(?P<field>[^`]+)`"), "unknown key"),
    (re.compile(r"Expected `(?P<expected>[\w |]+)`, got `(?P<got>\w+)`"), "type"),
    (re.compile(r"Expected `(?:int|float)` (?P<op>[<>]=?) (?P<bound>[-0-9.e+]+)"), "bound"),
    (re.compile(r"Expected `(?:array|object)` of length (?P<n>\d+), got (?P<m>\d+)"), "length"),
    (re.compile(r"Expected `(?:array|object|str)` of length >= (?P<n>\d+)"), "at least"),
    (re.compile(r"Invalid enum value (?P<value>.+)"), "choice"),
]


def _config_error(text: str, data: Any, schema: type, place: Place) -> ConfigError:
    match = _AT.match(text)
    what, path = (match.group("what"), match.group("path") or "") if match else (text, "")
    parts: list[str | int] = []
    for name, index in _PART.findall(path):
        parts.append(name if name else ("..." if index == "..." else int(index)))
    parts = _known_keys(parts, data, schema)
    key = _key(parts)
    for pattern, kind in _MESSAGES:
        found = pattern.match(what)
        if found is None:
            continue
        if kind in ("missing", "unknown key"):
            return place.error(_key([*parts, found.group("field")]), kind)
        if kind == "type":
            expected = " or ".join(
                _NAMES.get(name, name) for name in found.group("expected").split(" | ") if name != "null"
            )
            got = found.group("got")
            return place.error(key or None, f"expected {expected}, got {_GOT.get(got, got)}")
        value = _value_at(data, parts)
        if kind == "bound" and isinstance(value, int | float):
            bound = float(found.group("bound"))
            return place.error(key or None, f"must be {found.group('op')} {bound:g}, got {value:g}")
        if kind == "length":
            return place.error(key or None, f"expected {found.group('n')} values, got {found.group('m')}")
        if kind == "at least" and found.group("n") == "1":
            return place.error(key or None, "must not be empty")
        if kind == "choice":
            choices = ", ".join(_choices(_type_at(inspect.type_info(schema), parts)))
            return place.error(key or None, f"unknown value {value!r}; expected one of {choices}")
        break
    return place.error(key or None, what[:1].lower() + what[1:])


def _key(parts: list[str | int]) -> str:
    key = ""
    for part in parts:
        key += f"[{part}]" if isinstance(part, int) else (f".{part}" if key else str(part))
    return key


def _known_keys(parts: list[str | int], data: Any, schema: type) -> list[str | int]:
    """``parts`` with msgspec's ``[...]`` (a key of a table of free keys) replaced by the first
    key whose value alone, in place of the whole table, fails to decode."""
    known: list[str | int] = []
    for part in parts:
        table = _value_at(data, known)
        if part == "..." and isinstance(table, dict):
            for name, value in table.items():
                try:
                    msgspec.convert(_replaced(data, known, {name: value}), schema, strict=True)
                except msgspec.ValidationError:
                    part = name
                    break
        known.append(part)
    return known


def _replaced(data: Any, parts: list[str | int], new: Any) -> Any:
    """A copy of ``data`` with the value at ``parts`` replaced by ``new``."""
    if not parts:
        return new
    head, rest = parts[0], parts[1:]
    if isinstance(data, dict):
        return {**data, head: _replaced(data[head], rest, new)}
    copy = list(data)
    copy[head] = _replaced(copy[head], rest, new)  # type: ignore[index]
    return copy


def _unwrap(info: inspect.Type) -> inspect.Type:
    while True:
        if isinstance(info, inspect.Metadata):
            info = info.type
        elif isinstance(info, inspect.UnionType):
            info = next((t for t in info.types if not isinstance(t, inspect.NoneType)), info.types[0])
        else:
            return info


def _step(info: inspect.Type, part: str | int) -> inspect.Type:
    info = _unwrap(info)
    if isinstance(info, inspect.StructType):
        return next((field.type for field in info.fields if field.encode_name == part), inspect.AnyType())
    if isinstance(info, inspect.ListType | inspect.VarTupleType | inspect.SetType):
        return info.item_type
    if isinstance(info, inspect.TupleType) and isinstance(part, int) and part < len(info.item_types):
        return info.item_types[part]
    if isinstance(info, inspect.DictType):
        return info.value_type
    return inspect.AnyType()


def _type_at(info: inspect.Type, parts: list[str | int]) -> inspect.Type:
    for part in parts:
        info = _step(info, part)
    return _unwrap(info)


def _choices(info: inspect.Type) -> list[str]:
    if isinstance(info, inspect.LiteralType):
        return [str(value) for value in info.values]
    if isinstance(info, inspect.EnumType):
        return [str(member.value) for member in info.cls]
    return []


def _value_at(data: Any, parts: list[str | int]) -> Any:
    for part in parts:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def json_schema(schema: type, title: str, description: str) -> dict[str, Any]:
    """The JSON Schema (2020-12) of a configuration file, for editors (Taplo, Even Better TOML)."""
    document = msgspec.json.schema(schema)
    header = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "description": description}
    return {**header, **document}
