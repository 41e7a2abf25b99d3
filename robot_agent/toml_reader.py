"""Typed reading of TOML configuration files with errors that name the file and the key.

Every configuration problem becomes one :class:`ConfigError` whose text is a single line,
``FILE: KEY: what is wrong``, so a program can print it and exit with code 2 before any motor
moves. :class:`Table` wraps one TOML table and hands out checked values; asking for a key marks
it as used, and :meth:`Table.finish` reports keys nobody asked for (a typo in a key name must
not silently fall back to a default).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import Any

_MISSING = object()


class ConfigError(ValueError):
    """A bad configuration value; ``str()`` is one line: ``file: key: message``."""

    def __init__(self, file: str | FilePath | None, key: str | None, message: str) -> None:
        self.file = str(file) if file is not None else None
        self.key = key
        self.message = message
        where = ": ".join(part for part in (self.file, key) if part)
        super().__init__(f"{where}: {message}" if where else message)


def load_toml(file: str | FilePath) -> Table:
    """Read a TOML file into a :class:`Table`; unreadable or malformed files are ConfigErrors."""
    path = FilePath(file)
    try:
        with path.open("rb") as stream:
            data = tomllib.load(stream)
    except FileNotFoundError:
        raise ConfigError(path, None, "file not found") from None
    except IsADirectoryError:
        raise ConfigError(path, None, "is a directory, expected a TOML file") from None
    except PermissionError:
        raise ConfigError(path, None, "permission denied") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, None, f"not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(path, None, "not valid TOML (not UTF-8 text)") from None
    return Table(data, path, "")


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


class Table:
    """One TOML table of a file, with checked getters.

    ``prefix`` is the dotted key of this table inside the file ("" for the top level), used in
    error messages; ``file`` is the file the table came from (relative paths inside it are
    resolved against the file's folder by :meth:`file_path`).
    """

    def __init__(self, data: dict[str, Any], file: FilePath | None, prefix: str) -> None:
        self.data = data
        self.file = file
        self.prefix = prefix
        self._used: set[str] = set()

    # -- errors -------------------------------------------------------------------------------
    def key_name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str | None, message: str) -> ConfigError:
        """A ConfigError for ``key`` of this table (or the table itself when key is None)."""
        name = self.key_name(key) if key is not None else (self.prefix or None)
        return ConfigError(self.file, name, message)

    # -- access -------------------------------------------------------------------------------
    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self.error(key, "missing")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: float | object = _MISSING,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
    ) -> float:
        """A finite float (integers accepted), optionally bounded; ``positive`` means > 0."""
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {_type_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value}")
        if positive and value <= 0.0:
            raise self.error(key, f"must be > 0, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be >= {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.error(key, f"must be <= {maximum:g}, got {value:g}")
        return value

    def integer(
        self,
        key: str,
        default: int | object = _MISSING,
        *,
        minimum: int | None = None,
        maximum: int | None = None,
    ) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {_type_name(value)}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.error(key, f"must be <= {maximum}, got {value}")
        return value

    def boolean(self, key: str, default: bool | object = _MISSING) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_type_name(value)}")
        return value

    def string(self, key: str, default: str | object = _MISSING, *, choices: Sequence[str] | None = None) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {_type_name(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"unknown value {value!r}; expected one of {', '.join(choices)}")
        return value

    def numbers(
        self, key: str, default: Sequence[float] | object = _MISSING, *, length: int | None = None
    ) -> list[float]:
        """An array of finite numbers, optionally of a fixed length."""
        value = self.raw(key, default)
        if not isinstance(value, list | tuple):
            raise self.error(key, f"expected an array of numbers, got {_type_name(value)}")
        if length is not None and len(value) != length:
            raise self.error(key, f"expected {length} numbers, got {len(value)}")
        out = []
        for index, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, int | float):
                raise self.error(f"{key}[{index}]", f"expected a number, got {_type_name(item)}")
            if not math.isfinite(item):
                raise self.error(f"{key}[{index}]", f"expected a finite number, got {item}")
            out.append(float(item))
        return out

    def file_path(self, key: str, default: str | object = _MISSING) -> FilePath:
        """A path, resolved relative to the folder of the file this table came from."""
        value = self.string(key, default)
        path = FilePath(value).expanduser()
        if not path.is_absolute() and self.file is not None:
            path = self.file.parent / path
        return path

    def table(self, key: str, *, optional: bool = False) -> Table:
        """A sub-table; with ``optional`` a missing one is an empty table."""
        value = self.raw(key, {} if optional else _MISSING)
        if not isinstance(value, dict):
            raise self.error(key, f"expected a table, got {_type_name(value)}")
        return Table(value, self.file, self.key_name(key))

    def tables(self, key: str, *, optional: bool = False) -> list[Table]:
        """An array of tables (``[[key]]`` in TOML)."""
        value = self.raw(key, [] if optional else _MISSING)
        if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
            raise self.error(key, f"expected an array of tables, got {_type_name(value)}")
        return [Table(item, self.file, f"{self.key_name(key)}[{i}]") for i, item in enumerate(value)]

    def __iter__(self):
        """The keys of this table, in file order."""
        return iter(list(self.data))

    def __len__(self) -> int:
        return len(self.data)

    def finish(self) -> None:
        """Raise for the first key of this table that no getter asked for (a likely typo)."""
        for key in self.data:
            if key not in self._used:
                raise self.error(key, "unknown key")
