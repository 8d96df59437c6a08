"""Checked reading of configuration files and mappings (scenario files, gains).

Every reader takes the dotted path of the field it reads, so an error names the field,
says what is wrong and what is accepted, e.g.
``plant.mass: must be > 0 (kg), got -1.0``. :func:`read_yaml` reads every configuration file
by the rules of docs/scenarios.md ("The file"): UTF-8, no anchors, aliases, merge keys nor
duplicate keys, and ``1e9`` a number.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type, non-finite or out of range.

    ``field`` is the dotted path of the offending field (``faults[1].schedule``).
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class _Loader(yaml.SafeLoader):
    """YAML 1.1 safe loading, stricter where a configuration file gains nothing from the
    freedom: an anchor or alias (a few lines of aliases expand to gigabytes, the "billion
    laughs") and a merge key are refused, a duplicate key is an error where YAML keeps the
    last, and ``1e9`` is a number where YAML 1.1 wants ``1.0e+9``."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or event.anchor is not None:
            sign = "*" if isinstance(event, yaml.AliasEvent) else "&"
            raise ConfigError("", f"{_where(event.start_mark)}: YAML anchors and aliases are not "
                              f"accepted ({sign}{event.anchor}); write the value out")
        return super().compose_node(parent, index)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        seen: dict[Any, Any] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                raise ConfigError("", f"{_where(key_node.start_mark)}: YAML merge keys (<<) are "
                                  "not accepted; write the keys out")
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.setdefault(key, key_node.start_mark)
            except TypeError:           # an unhashable key: the constructor names it
                continue
            if first is not key_node.start_mark:
                raise ConfigError("", f"{_where(key_node.start_mark)}: duplicate key {key!r} "
                                  f"(first at line {first.line + 1})")
        return super().construct_mapping(node, deep=deep)


# an exponent without a dot or without a sign (1e9, 3e0, 1.5e3): YAML 1.1 reads them as strings
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def _where(mark: Any) -> str:
    return f"{mark.name}, line {mark.line + 1}"


def read_yaml(path: str | Path, what: str = "file") -> Any:
    """The YAML document of the file at ``path`` (``what`` names it in errors: ``scenario
    file``), read by :func:`parse_yaml`; a :class:`ConfigError` says what is wrong with the
    file: missing, a directory, unreadable, not UTF-8."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError("", f"{what} {path} is a directory, not a file")
    if not path.exists():
        raise ConfigError("", f"{what} {path} does not exist")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError("", f"{what} {path} cannot be read: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        utf16 = " (it looks like UTF-16)" if data[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        raise ConfigError("", f"{path} is not UTF-8 text: byte {exc.start} is "
                          f"{data[exc.start:exc.start + 1]!r}{utf16}; save it as UTF-8") from None
    return parse_yaml(text, str(path))


def parse_yaml(text: str, source: str) -> Any:
    """The YAML document in ``text`` (``source`` names it in errors: a file, a topic), by the
    rules of :class:`_Loader`; a :class:`ConfigError` says where it is not valid YAML."""
    loader = _Loader(text)
    loader.name = source
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        raise ConfigError("", f"{source} is not valid YAML: {exc}") from None
    except RecursionError:
        raise ConfigError("", f"{source} nests its lists or mappings too deeply") from None
    finally:
        loader.dispose()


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
           low_open: bool = False, high_open: bool = False, unit: str = "",
           physical: tuple[float, float] | None = None) -> float:
    """A finite real number, optionally inside a range (closed unless ``*_open``) and inside
    ``physical``, the closed range of values a real vehicle has (docs/scenarios.md, "Bounds"):
    outside it no run means anything, and the float math of the run breaks."""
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
    if physical is not None and not physical[0] <= value <= physical[1]:
        raise ConfigError(path, f"must be in [{physical[0]:g}, {physical[1]:g}]{suffix}, the "
                          f"physical range (docs/scenarios.md, Bounds), got {value:g}")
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


def told_delay(configs: Sequence[Any], delays: Sequence[float] | None) -> list[Any]:
    """``configs`` (controller or observer sections) with each run's ``measurement_delay_s``
    resolved: its own where it tells one, else the run's measurement delay in ``delays`` (the
    scenario's ``sensor.delay_s``); as they are where ``delays`` is None."""
    if delays is None:
        return list(configs)
    return [dataclasses.replace(c, measurement_delay_s=d) if c.measurement_delay_s is None else c
            for c, d in zip(configs, delays)]
