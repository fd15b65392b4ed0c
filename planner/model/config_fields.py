"""Typed field access for TOML tables with one-line errors naming file and field.

Used at every configuration boundary (robot, servo map, scene). Each accessor either
returns a value of the promised type or raises :class:`~planner.errors.ConfigError`.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError

__all__ = ["Fields", "load_toml", "existing_file", "read_utf8", "MAX_PATH_CHARS", "MAX_TEXT_FILE_BYTES"]

MAX_PATH_CHARS = 4096  # Linux's PATH_MAX
MAX_NAME_CHARS = 255  # Linux's NAME_MAX, per path component
MAX_TEXT_FILE_BYTES = 256 << 20  # a robot, scene or motion file larger than this is refused before it is read


def existing_file(path: str | Path, expected: str) -> Path:
    """``path`` as a Path to an existing regular file; otherwise :class:`ConfigError` saying why (no such file,
    a NUL byte in the name, a name too long, not a regular file, not readable)."""
    text = str(path)
    shown = Path(text[:80] + "..." if len(text) > 80 else text.replace("\0", "\\0"))
    if "\0" in text:
        raise ConfigError(shown, "<file>", expected, "the path contains a NUL byte")
    if len(text) > MAX_PATH_CHARS or any(len(part) > MAX_NAME_CHARS for part in Path(text).parts):
        raise ConfigError(shown, "<file>", expected, f"the path is too long ({len(text)} characters; a name may have "
                          f"{MAX_NAME_CHARS}, a path {MAX_PATH_CHARS})")
    p = Path(text)
    try:
        regular = p.is_file()
    except OSError as exc:
        raise ConfigError(p, "<file>", expected, exc.strerror or str(exc)) from None
    if not regular:
        raise ConfigError(p, "<file>", expected, "no such file" if not p.exists() else "not a regular file")
    return p


def _decode_error(p: Path, data: bytes, exc: UnicodeDecodeError) -> ConfigError:
    line = data.count(b"\n", 0, exc.start) + 1
    return ConfigError(p, f"<line {line}>", "UTF-8 text", f"byte 0x{data[exc.start]:02x} at offset {exc.start} is not "
                       "UTF-8: save the file as UTF-8")


def read_utf8(path: str | Path, expected: str) -> str:
    """The text of a UTF-8 file (at most MAX_TEXT_FILE_BYTES), or :class:`ConfigError` naming the offending byte's
    line."""
    p = existing_file(path, expected)
    try:
        size = p.stat().st_size
        if size > MAX_TEXT_FILE_BYTES:
            raise ConfigError(p, "<file>", expected, f"{size} bytes, more than the {MAX_TEXT_FILE_BYTES >> 20} MiB "
                              "a text file may have")
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(p, "<file>", expected, exc.strerror or str(exc)) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _decode_error(p, data, exc) from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O, encoding and syntax problems into :class:`ConfigError`."""
    text = read_utf8(path, "an existing TOML file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(Path(path), "<syntax>", "valid TOML", str(exc)) from None


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class Fields:
    """A view on one TOML table that knows where it came from.

    ``Fields(data, path, "servos.l_el").number("min_position_rad")`` raises a
    ``ConfigError`` mentioning ``servos.l_el.min_position_rad`` when the key is
    missing, not a number, or not finite.
    """

    def __init__(self, data: Mapping[str, Any], path: str | Path | None, prefix: str = "") -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(path, prefix or "<root>", "a table", _show(data))
        self.data = data
        self.path = None if path is None else Path(path)
        self.prefix = prefix

    # -- helpers -----------------------------------------------------------------
    def name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, expected: str, got: Any = "") -> ConfigError:
        return ConfigError(self.path, self.name(key), expected, got if isinstance(got, str) else _show(got))

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise self.error(key, "this field to be present", "missing")
        return default

    # -- typed accessors -------------------------------------------------------------
    def table(self, key: str, default: Any = None) -> Fields:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, Mapping):
            raise self.error(key, "a table", value)
        return Fields(value, self.path, self.name(key))

    def tables(self, key: str, default: Any = None) -> list[Fields]:
        """An array of tables (``[[key]]``)."""
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
            raise self.error(key, "an array of tables", value)
        return [Fields(v, self.path, f"{self.name(key)}[{i}]") for i, v in enumerate(value)]

    def string(self, key: str, default: str | None = None, *, choices: Sequence[str] | None = None) -> str:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, str) or not value:
            raise self.error(key, "a non-empty string", _show(value))
        if choices is not None and value not in choices:
            raise self.error(key, "one of " + ", ".join(repr(c) for c in choices), _show(value))
        return value

    def number(self, key: str, default: float | None = None, *, minimum: float | None = None,
               maximum: float | None = None, positive: bool = False) -> float:
        value = self._get(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, "a number", value)
        x = float(value)
        if not math.isfinite(x):
            raise self.error(key, "a finite number", value)
        if positive and x <= 0.0:
            raise self.error(key, "a number > 0", value)
        if minimum is not None and x < minimum:
            raise self.error(key, f"a number >= {minimum:g}", value)
        if maximum is not None and x > maximum:
            raise self.error(key, f"a number <= {maximum:g}", value)
        return x

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        value = self._get(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, "an integer", value)
        if minimum is not None and value < minimum:
            raise self.error(key, f"an integer >= {minimum}", value)
        if maximum is not None and value > maximum:
            raise self.error(key, f"an integer <= {maximum}", value)
        return value

    def boolean(self, key: str, default: bool | None = None) -> bool:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            raise self.error(key, "true or false", value)
        return value

    def vector(self, key: str, size: int, default: Sequence[float] | None = None, *,
               positive: bool = False, limit: float | None = None) -> np.ndarray:
        """A list of ``size`` finite numbers (each > 0 if ``positive``; within +-``limit`` if given)."""
        value = self._get(key, _REQUIRED if default is None else list(default))
        ok = isinstance(value, list) and len(value) == size and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        if not ok:
            raise self.error(key, f"a list of {size} numbers", value)
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.error(key, f"a list of {size} finite numbers", value)
        if positive and np.any(arr <= 0.0):
            raise self.error(key, f"a list of {size} numbers > 0", value)
        if limit is not None and np.any(np.abs(arr) > limit):
            raise self.error(key, f"a list of {size} numbers within +-{limit:g}", value)
        return arr

    def strings(self, key: str, default: Sequence[str] | None = None) -> list[str]:
        value = self._get(key, _REQUIRED if default is None else list(default))
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise self.error(key, "a list of non-empty strings", value)
        return list(value)

    def file(self, key: str, default: str | None = None) -> Path:
        """A path relative to the configuration file's folder; must exist."""
        rel = self.string(key, default)
        base = self.path.parent if self.path is not None else Path.cwd()
        p = (base / rel).resolve()
        if not p.is_file():
            raise self.error(key, "a path to an existing file (relative to this file)", f"{rel!r}: no such file")
        return p

    def keys(self) -> list[str]:
        return list(self.data.keys())

    def reject_unknown(self, allowed: Sequence[str]) -> None:
        """Refuse keys that are not in ``allowed`` (catches typos)."""
        for key in self.data:
            if key not in allowed:
                raise self.error(key, "a known field: " + ", ".join(sorted(allowed)), "unknown field")


class _Required:
    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return "<required>"


_REQUIRED: Any = _Required()
