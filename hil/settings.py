"""YAML configuration loaded into frozen dataclasses and validated once, at load time.

Every block of brakehil (plant, ECU, harness) describes its settings as frozen
dataclasses. This module turns a YAML file into such a dataclass and rejects,
with a message naming the file, the key and the reason:

- an unknown key, a missing key (fields without a default), a value of the wrong type;
- a value outside the range the field declares in its metadata:
  ``field(metadata=meta("-", gt=0.0, le=1.0))`` (:func:`dbc.fieldmeta.meta`) with the
  keys ``gt``, ``ge``, ``lt``, ``le`` (numbers) and ``unit`` (named in the message).

Integers are accepted where a float is expected (YAML writes ``1962`` for a
float mass); nothing else is coerced.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import yaml

from ecu.errors import InputFileError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


class ConfigError(InputFileError):
    """A configuration file is malformed; the message names file, key and reason."""


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0])}"
        return f"a list of {len(args)} items"
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(tp))
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string",
            type(None): "null"}.get(tp, getattr(tp, "__name__", str(tp)))


def _convert(tp: Any, value: Any, key: str, path: Path) -> Any:
    """Convert parsed YAML ``value`` to the annotated type ``tp`` or raise ConfigError at ``key``."""

    def wrong() -> ConfigError:
        return ConfigError(path, key, f"wrong type: expected {_describe(tp)}, got {value!r}")

    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise wrong()
        return _build(tp, value, path, key + ".")
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            try:
                return _convert(arg, value, key, path)
            except ConfigError:
                continue
        raise wrong()
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise wrong()
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise wrong()
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif len(value) != len(args):
            raise ConfigError(path, key, f"expected {len(args)} items, got {len(value)}")
        items = enumerate(zip(args, value, strict=True))
        return tuple(_convert(a, v, f"{key}[{i}]", path) for i, (a, v) in items)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise wrong()
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong()
        return value
    if tp is type(None):
        if value is not None:
            raise wrong()
        return None
    if tp in (bool, str):
        if not isinstance(value, tp):
            raise wrong()
        return value
    raise ConfigError(path, key, f"unsupported field type {tp!r}")  # a bug in the settings class


def _build(cls: type[T], data: dict[str, Any], path: Path, prefix: str = "") -> T:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(str(k) for k in data if k not in fields)
    if unknown:
        raise ConfigError(path, ", ".join(prefix + k for k in unknown), "unknown key")
    kwargs = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(path, key, "missing key")
            continue
        kwargs[name] = _convert(hints[name], data[name], key, path)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:  # __post_init__ cross-field checks
        raise ConfigError(path, prefix.rstrip(".") or cls.__name__, str(exc)) from None


def _check_ranges(obj: Any, path: Path, prefix: str = "") -> None:
    for f in dataclasses.fields(obj):
        key = f"{prefix}{f.name}"
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            _check_ranges(value, path, key + ".")
            continue
        values = value if isinstance(value, tuple) else (value,)
        for i, v in enumerate(values):
            if dataclasses.is_dataclass(v):  # a list of mappings: each item's own fields
                _check_ranges(v, path, f"{key}[{i}].")
                continue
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
    obj = _build(cls, data, path)
    _check_ranges(obj, path)
    return obj


class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A mapping that gives one key twice (YAML's last-one-wins would hide a setting)."""


class StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that rejects a duplicate key in any mapping, naming the key and its line
    (a key merged in with ``<<: *anchor`` may still be overridden by the mapping's own key)."""

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<: *anchor": merged keys may be overridden by the mapping's own
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                if key in seen:
                    raise DuplicateKeyError(
                        None, None, f"duplicate key {key!r} (line {line}; first given on line {seen[key]})",
                        key_node.start_mark,
                    )
                seen[key] = line
        return super().construct_mapping(node, deep=deep)  # type: ignore[arg-type]


def parse_yaml(text: str, path: Path) -> Any:
    """Parse YAML ``text`` with :class:`StrictLoader`; a malformed, too deeply nested or duplicate-key
    document is a :class:`ConfigError` naming ``path`` and the line."""
    try:
        return yaml.load(text, Loader=StrictLoader)
    except DuplicateKeyError as exc:
        raise ConfigError(path, "", str(exc.problem)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ConfigError(path, "", f"malformed YAML: {where}{getattr(exc, 'problem', exc)}") from None
    except RecursionError:
        raise ConfigError(path, "", "YAML nested too deeply to be a configuration") from None


def load(cls: type[T], path: str | Path) -> T:
    """Load the YAML file ``path`` into the frozen dataclass ``cls``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(path, "", f"not UTF-8 text (byte {exc.start} is not valid UTF-8)") from None
    return from_mapping(cls, parse_yaml(text, path), path)


def to_mapping(obj: Any) -> dict[str, Any]:
    """Plain, JSON-compatible mapping of a settings dataclass (tuples as lists)."""
    mapping: dict[str, Any] = json.loads(json.dumps(dataclasses.asdict(obj)))
    return mapping


def config_hash(*objs: Any) -> str:
    """Stable SHA-256 (hex, 16 chars) of one or more settings dataclasses."""
    blob = json.dumps([to_mapping(o) for o in objs], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
