"""Strict YAML → typed dataclass loading, with dotted command-line overrides.

Every config in the program is a frozen dataclass from :mod:`configs.schema`. YAML files are read into
plain data once, here, and converted field by field: an unknown key, a wrong type or an out-of-range
value raises :class:`ConfigError` naming the dotted key and the file. CLIs turn that into one line on
stderr and exit code 2 (see :func:`exit_on_config_error`).
"""

from __future__ import annotations

import dataclasses
import sys
import types
import typing
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A config problem: ``key`` is the dotted path, ``source`` the file (or ``<override>``)."""

    def __init__(self, key: str, message: str, source: str = "<config>") -> None:
        self.key, self.message, self.source = key, message, source
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, key: str, source: str) -> Any:
    """Convert plain YAML data ``value`` to type ``tp``; raise ConfigError on mismatch."""
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(key, f"expected a mapping for {tp.__name__}, got {type(value).__name__}", source)
        return from_dict(tp, value, source=source, prefix=key)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(key, f"must be one of {list(choices)}, got {value!r}", source)
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, key, source)
            except ConfigError as err:
                errors.append(err.message)
        raise ConfigError(key, "; ".join(errors) or f"invalid value {value!r}", source)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"expected a list, got {type(value).__name__}", source)
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(key, f"expected {len(args)} items, got {len(value)}", source)
            items = [_convert(v, a, f"{key}[{i}]", source) for i, (v, a) in enumerate(zip(value, args, strict=True))]
        else:
            inner = args[0] if args else Any
            items = [_convert(v, inner, f"{key}[{i}]", source) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true/false, got {value!r}", source)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"expected an integer, got {value!r}", source)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"expected a number, got {value!r}", source)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {value!r}", source)
        return value
    raise ConfigError(key, f"unsupported field type {_type_name(tp)}", source)


def from_dict(cls: type[T], data: dict[str, Any], source: str = "<config>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, strictly. Missing keys take their defaults."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else str(name)
        if name not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(key, f"unknown key (known keys here: {known})", source)
        kwargs[name] = _convert(value, hints[name], key, source)
    try:
        return cls(**kwargs)
    except ConfigError as err:
        if err.source == "<config>":
            full = f"{prefix}.{err.key}" if prefix and err.key else (err.key or prefix)
            raise ConfigError(full, err.message, source) from None
        raise


def to_dict(obj: Any) -> Any:
    """Plain-data view of a config dataclass (for writing the resolved ``config.yaml``)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj


def _parse_scalar(text: str) -> Any:
    return yaml.safe_load(text) if text != "" else ""


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``a.b.c=value`` overrides (values parsed as YAML scalars) to nested plain data."""
    out = _deep_copy(data)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(item, "override must look like dotted.key=value", "<override>")
        dotted, raw = item.split("=", 1)
        parts = dotted.strip().split(".")
        if not all(parts):
            raise ConfigError(dotted, "empty key segment in override", "<override>")
        node = out
        for part in parts[:-1]:
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(dotted, f"{part} is not a section", "<override>")
            node = nxt
        try:
            node[parts[-1]] = _parse_scalar(raw)
        except yaml.YAMLError as err:
            raise ConfigError(dotted, f"cannot parse value {raw!r}: {err}", "<override>") from None
    return out


def _deep_copy(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _deep_copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep_copy(v) for v in data]
    return data


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; a missing or malformed file is a ConfigError."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("", "config file not found", str(p))
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as err:
        raise ConfigError("", f"not a UTF-8 text file (byte {err.start})", str(p)) from None
    except OSError as err:
        raise ConfigError("", f"cannot be read ({err.strerror or err})", str(p)) from None
    except yaml.YAMLError as err:
        line = getattr(getattr(err, "problem_mark", None), "line", None)
        where = f" (line {line + 1})" if line is not None else ""
        raise ConfigError("", f"not valid YAML{where}", str(p)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("", "top level must be a mapping", str(p))
    return data


def load(cls: type[T], path: str | Path | None = None, overrides: list[str] | None = None) -> T:
    """Load ``cls`` from an optional YAML file plus dotted overrides (strict)."""
    data = read_yaml(path) if path is not None else {}
    source = str(path) if path is not None else "<defaults>"
    if overrides:
        data = apply_overrides(data, overrides)
        source = f"{source} (with overrides)"
    return from_dict(cls, data, source=source)


def dump(obj: Any, path: str | Path) -> None:
    """Write the resolved config as YAML."""
    Path(path).write_text(yaml.safe_dump(to_dict(obj), sort_keys=False))


@contextmanager
def exit_on_config_error() -> Iterator[None]:
    """For CLIs: a ConfigError becomes one line on stderr and exit code 2."""
    try:
        yield
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def help_text(cls: type, field_name: str) -> str:
    """The help string of a config field (``field(metadata={'help': ...})``)."""
    for f in dataclasses.fields(cls):
        if f.name == field_name:
            return str(f.metadata.get("help", ""))
    raise KeyError(field_name)


def check(cond: bool, key: str, message: str) -> None:
    """Validation helper for ``__post_init__``: raise ConfigError(key, message) unless ``cond``."""
    if not cond:
        raise ConfigError(key, message)


Factory = Callable[[], Any]
