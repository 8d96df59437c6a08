"""Checked reading of configuration mappings (scenario files, gains).

Every reader takes the dotted path of the field it reads, so an error names the field,
says what is wrong and what is accepted, e.g.
``plant.mass: must be > 0 (kg), got -1.0``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type, non-finite or out of range.

    ``field`` is the dotted path of the offending field (``faults[1].schedule``).
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


def join(path: str, key: str | int) -> str:
    """Dotted path of ``key`` inside ``path`` (``a.b``, ``a[2]``)."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


def mapping(value: Any, path: str, allowed: Iterable[str] | None = None,
            required: Iterable[str] = ()) -> Mapping[str, Any]:
    """``value`` as a mapping; unknown keys (outside ``allowed``) and missing required keys are
    errors."""
    if value is None:
        value = {}
    if not isinstance(value, Mapping):
        raise ConfigError(path, f"must be a mapping, got {type(value).__name__}")
    if allowed is not None:
        allowed = list(allowed)
        unknown = sorted(str(k) for k in value if k not in allowed)
        if unknown:
            raise ConfigError(join(path, unknown[0]),
                              f"unknown key; expected one of: {', '.join(allowed)}")
    for key in required:
        if key not in value:
            raise ConfigError(join(path, key), "is required")
    return value


def number(value: Any, path: str, *, low: float | None = None, high: float | None = None,
           low_open: bool = False, high_open: bool = False, unit: str = "") -> float:
    """A finite real number, optionally inside a range (closed unless ``*_open``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(path, f"must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(path, f"must be finite, got {value}")
    suffix = f" ({unit})" if unit else ""
    if low is not None and (value <= low if low_open else value < low):
        raise ConfigError(path, f"must be {'>' if low_open else '>='} {low:g}{suffix}, "
                          f"got {value:g}")
    if high is not None and (value >= high if high_open else value > high):
        raise ConfigError(path, f"must be {'<' if high_open else '<='} {high:g}{suffix}, "
                          f"got {value:g}")
    return value


def integer(value: Any, path: str, *, low: int | None = None, high: int | None = None) -> int:
    """An integer (bool is refused), optionally inside a closed range."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(path, f"must be an integer, got {type(value).__name__} {value!r}")
    value = int(value)
    if low is not None and value < low:
        raise ConfigError(path, f"must be >= {low}, got {value}")
    if high is not None and value > high:
        raise ConfigError(path, f"must be <= {high}, got {value}")
    return value


def vector(value: Any, path: str, length: int, **limits: Any) -> np.ndarray:
    """A list of ``length`` numbers, each checked as by :func:`number`. A scalar is refused."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(path, f"must be a list of {length} numbers, "
                          f"got {type(value).__name__} {value!r}")
    if len(value) != length:
        raise ConfigError(path, f"must have {length} elements, got {len(value)}")
    return np.array([number(v, join(path, i), **limits) for i, v in enumerate(value)])


def boolean(value: Any, path: str) -> bool:
    """true or false (a YAML boolean; 0, 1 and strings are refused)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(path, f"must be true or false, got {type(value).__name__} {value!r}")
    return bool(value)


def choice(value: Any, path: str, options: Sequence[str]) -> str:
    """One of ``options`` (a string)."""
    if not isinstance(value, str) or value not in options:
        raise ConfigError(path, f"must be one of {', '.join(options)}; got {value!r}")
    return value


def sequence(value: Any, path: str) -> list[Any]:
    """A list (``None`` reads as empty)."""
    if value is None:
        return []
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise ConfigError(path, f"must be a list, got {type(value).__name__}")
    return list(value)


def fraction(value: Any, path: str) -> float:
    """A number in [0, 1] (a loss of effectiveness)."""
    return number(value, path, low=0.0, high=1.0)


def time(value: Any, path: str) -> float:
    """A time >= 0 (s)."""
    return number(value, path, low=0.0, unit="s")


def stop_after(value: Any, path: str, start: float) -> float:
    """The end of a window that starts at ``start`` (s): a time > start."""
    stop = number(value, path, unit="s")
    if stop <= start:
        raise ConfigError(path, f"must be > start ({start:g} s), got {stop:g}")
    return stop


def axes(value: Any, path: str, **limits: Any) -> tuple[float, float, float]:
    """A gain per axis: a list of 3 numbers, or one number for all three, each checked as by
    :func:`number`."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        value = [value] * 3
    elif isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(path, f"must be a number or a list of 3 numbers (one per axis), got "
                          f"{type(value).__name__} {value!r}")
    return tuple(vector(value, path, 3, **limits).tolist())


def key(field: dataclasses.Field[Any]) -> str:
    """The name of a configuration field in a file: the field's, or its ``key`` metadata where
    the file's name is a Python keyword (``lambda`` is read into ``lambda_``)."""
    return field.metadata.get("key", field.name)


def as_mapping(section: Any) -> dict[str, Any]:
    """A typed configuration section (a dataclass) as a scenario file writes it: ``type`` first
    where the section has one, tuples as lists, nested sections as mappings."""
    out = {"type": section.type} if hasattr(type(section), "type") else {}
    for f in dataclasses.fields(section):
        out[key(f)] = _plain(getattr(section, f.name))
    return out


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return as_mapping(value)
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value
