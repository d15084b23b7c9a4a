"""YAML configuration loaded into frozen dataclasses and validated once, at load time.

Every block of brakehil (plant, ECU, harness) describes its settings as frozen
dataclasses. This module turns a YAML file into such a dataclass and rejects,
with a message naming the file, the key and the reason:

- an unknown key, a missing key, a value of the wrong type (``dacite``, strict);
- a value outside the range the field declares in its metadata:
  ``field(metadata={"gt": 0.0, "le": 1.0, "unit": "-"})`` with the keys
  ``gt``, ``ge``, ``lt``, ``le`` (numbers) and ``unit`` (documentation only).

Integers are accepted where a float is expected (YAML writes ``1962`` for a
float mass); nothing else is coerced.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import typing
from pathlib import Path
from typing import Any, TypeVar

import dacite
import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file is malformed; the message names file, key and reason."""

    def __init__(self, path: str | Path, key: str, reason: str) -> None:
        self.path, self.key, self.reason = str(path), key, reason
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(f"{where}: {reason}")


def _to_float(value: Any) -> float:
    # bool is an int subclass; ``true`` is never a valid number.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"expected a number, got {type(value).__name__} {value!r}")
    return float(value)


def _check_ranges(obj: Any, path: Path, prefix: str = "") -> None:
    for f in dataclasses.fields(obj):
        key = f"{prefix}{f.name}"
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            _check_ranges(value, path, key + ".")
            continue
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if not math.isfinite(v):
                raise ConfigError(path, key, f"must be finite, got {v!r}")
            md = f.metadata
            for name, ok, word in (
                ("gt", lambda a, b: a > b, ">"),
                ("ge", lambda a, b: a >= b, ">="),
                ("lt", lambda a, b: a < b, "<"),
                ("le", lambda a, b: a <= b, "<="),
            ):
                if name in md and not ok(v, md[name]):
                    unit = f" {md['unit']}" if "unit" in md else ""
                    raise ConfigError(path, key, f"must be {word} {md[name]}{unit}, got {v!r}")


def from_mapping(cls: type[T], data: Any, path: str | Path = "<mapping>") -> T:
    """Build and validate ``cls`` from a plain mapping (already parsed YAML)."""
    path = Path(path)
    if not isinstance(data, dict):
        raise ConfigError(path, "", f"top level must be a mapping, got {type(data).__name__}")
    hooks = {float: _to_float}
    config = dacite.Config(strict=True, type_hooks=hooks, cast=[tuple])
    try:
        obj = dacite.from_dict(cls, data, config=config)
    except dacite.UnexpectedDataError as exc:
        keys = ", ".join(sorted(exc.keys))
        raise ConfigError(path, keys, "unknown key") from None
    except dacite.MissingValueError as exc:
        raise ConfigError(path, exc.field_path or "", "missing key") from None
    except dacite.WrongTypeError as exc:
        want = getattr(exc.field_type, "__name__", str(exc.field_type))
        raise ConfigError(
            path, exc.field_path or "", f"wrong type: expected {want}, got {exc.value!r}"
        ) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(path, "", f"invalid value: {exc}") from None
    except dacite.DaciteError as exc:
        raise ConfigError(path, "", str(exc)) from None
    _check_ranges(obj, path)
    return obj


def load(cls: type[T], path: str | Path) -> T:
    """Load the YAML file ``path`` into the frozen dataclass ``cls``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ConfigError(path, "", f"malformed YAML: {where}{getattr(exc, 'problem', exc)}") from None
    return from_mapping(cls, data, path)


def to_mapping(obj: Any) -> dict[str, Any]:
    """Plain, JSON-compatible mapping of a settings dataclass (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(obj)))


def config_hash(*objs: Any) -> str:
    """Stable SHA-256 (hex, 16 chars) of one or more settings dataclasses."""
    blob = json.dumps([to_mapping(o) for o in objs], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def type_hints(cls: type) -> dict[str, Any]:
    """Resolved type hints of a settings dataclass (for documentation tools)."""
    return typing.get_type_hints(cls)
