"""Validated loading of frozen configuration dataclasses from TOML.

Every configuration object of the project is a frozen dataclass deriving from :class:`Schema`
whose fields carry their constraints in ``dataclasses.field(metadata=...)`` (:func:`spec`). The
rules run when the object is constructed, however it is made (a TOML file, code, or
``dataclasses.replace``), followed by the class's cross-field ``_check`` hook. :func:`from_dict` is
the single place where untrusted mappings (TOML tables) become such objects: unknown keys, wrong
types and out-of-range values raise :class:`ConfigError` naming the file, the dotted field path and
what was allowed.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Mapping, TypeVar

T = TypeVar("T")

__all__ = ["ConfigError", "FieldError", "ArgumentError", "Schema", "spec", "from_dict", "load_toml", "load_over", "merge", "overlay", "to_dict"]


class ConfigError(ValueError):
    """Invalid configuration: the message names the file, the field and what was expected."""


class FieldError(ConfigError):
    """A broken rule of one field (``field``: its path inside the object, e.g. ``gaps[1]``);
    raised at construction, and by a ``_check`` hook for a cross-field problem. ``owner`` is the
    class name, filled in by :class:`Schema`."""

    def __init__(self, field: str, message: str, owner: str | None = None):
        super().__init__(message)
        self.field = field
        self.message = message
        self.owner = owner

    def __str__(self) -> str:
        where = f"{self.owner}: " if self.owner else ""
        return f"{where}field '{self.field}': {self.message}"


class ArgumentError(ValueError):
    """A function argument out of what it accepts; ``argument`` names it (the message starts
    with it too)."""

    def __init__(self, argument: str, message: str):
        super().__init__(f"{argument}: {message}")
        self.argument = argument


class Schema:
    """Base of every configuration dataclass: at construction each field's :func:`spec` rules
    are checked, then the optional cross-field hook ``_check()`` (which raises
    :class:`FieldError`). A subclass that needs its own ``__post_init__`` calls this one first."""

    def __post_init__(self) -> None:
        try:
            for f in dataclasses.fields(self):  # type: ignore[arg-type]
                if f.metadata:
                    _check_rules(getattr(self, f.name), f.metadata, f.name)
            check = getattr(self, "_check", None)
            if check is not None:
                check()
        except FieldError as exc:
            if exc.owner is None:
                exc.owner = type(self).__name__
            raise


def spec(default: Any = dataclasses.MISSING, *, doc: str = "", factory: Any = None, **rules: Any) -> Any:
    """A dataclass field with validation rules.

    Rules: ``min``/``max`` (inclusive), ``gt``/``lt`` (exclusive), ``choices`` (allowed values),
    ``items`` (the allowed values of each item of a tuple), ``length`` (exact tuple length),
    ``min_length``. ``doc`` (what the field is) and ``unit`` are no rules: the command line
    builds its flags' help from them (:mod:`nlos.cli.args`).
    """
    meta = {"doc": doc, **rules}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes a :class:`ConfigError` naming the file."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: a directory, expected a TOML file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}): expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with the fields of ``over`` put in, tables merged recursively."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(base[k], v) if isinstance(v, Mapping) and isinstance(base.get(k), Mapping) else v
    return out


def _dataclass_of(tp: Any) -> Any:
    """The configuration class a field of type ``tp`` holds (``X`` or ``X | None``), else None."""
    if dataclasses.is_dataclass(tp):
        return tp
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        classes = [a for a in typing.get_args(tp) if dataclasses.is_dataclass(a)]
        return classes[0] if len(classes) == 1 else None
    return None


def overlay(cls: type, base: Mapping[str, Any], over: Mapping[str, Any], source: str, path: str = "") -> dict[str, Any]:
    """:func:`merge` for a table of ``cls``: where a class has presets (a ``preset(name)``
    classmethod, as :class:`sim.radar.RadarConfig`), a table of it that sets ``preset = "NAME"``
    starts from that preset instead of ``base``, and its other fields go over the preset."""
    if "preset" in over and hasattr(cls, "preset"):
        over = dict(over)
        name = over.pop("preset")
        where = _where(source, _join(path, "preset"))
        if not isinstance(name, str):
            raise ConfigError(f"{where}: expected a string, got {name!r}")
        try:
            base = to_dict(cls.preset(name))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    hints = typing.get_type_hints(cls) if dataclasses.is_dataclass(cls) else {}
    out = dict(base)
    for k, v in over.items():
        sub = _dataclass_of(hints.get(k))
        below = base.get(k) if isinstance(base.get(k), Mapping) else None
        if isinstance(v, Mapping) and sub is not None:
            out[k] = overlay(sub, below or {}, v, source, _join(path, k))
        else:
            out[k] = merge(below, v) if isinstance(v, Mapping) and below is not None else v
    return out


def load_over(cls: type[T], base: T, path: str | Path | None) -> T:
    """``base`` (an instance of ``cls``) with the fields a TOML file sets (:func:`overlay`);
    ``base`` without a file."""
    if path is None:
        return base
    return from_dict(cls, overlay(cls, to_dict(base), load_toml(path), str(path)), source=str(path))


def from_dict(cls: type[T], data: Any, *, source: str, prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, validating every field.

    Args:
        cls: a (frozen) dataclass type.
        data: the mapping, usually a TOML table.
        source: the file name used in error messages.
        prefix: dotted path of this table inside the file.
    """
    return _convert(cls, data, source, prefix)


def to_dict(obj: Any) -> Any:
    """Plain TOML/JSON-friendly representation of a configuration dataclass."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def _where(source: str, path: str) -> str:
    return f"{source}: field '{path}'" if path else f"{source}:"


def _join(prefix: str, name: str | int) -> str:
    if isinstance(name, int):
        return f"{prefix}[{name}]"
    return f"{prefix}.{name}" if prefix else name


def _type_name(tp: Any) -> str:
    if dataclasses.is_dataclass(tp):
        return "a table"
    origin = typing.get_origin(tp)
    if origin in (tuple, list):
        return "an array"
    if origin is dict:
        return "a table"
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    return str(tp)


def _convert(tp: Any, value: Any, source: str, path: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        errors = []
        for arg in non_none:
            try:
                return _convert(arg, value, source, path)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0]
    if dataclasses.is_dataclass(tp):
        return _convert_dataclass(tp, value, source, path)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{_where(source, path)}: expected an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, source, _join(path, i)) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(
                f"{_where(source, path)}: expected an array of {len(args)} values, got {len(value)}"
            )
        return tuple(_convert(a, v, source, _join(path, i)) for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        key_tp, val_tp = typing.get_args(tp)
        if not isinstance(value, Mapping):
            raise ConfigError(f"{_where(source, path)}: expected a table, got {value!r}")
        return {str(k): _convert(val_tp, v, source, _join(path, str(k))) for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{_where(source, path)}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{_where(source, path)}: expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{_where(source, path)}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{_where(source, path)}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{_where(source, path)}: expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported configuration type {tp!r} at {path}")


def _check_rules(value: Any, meta: Mapping[str, Any], path: str) -> None:
    """Raise :class:`FieldError` where ``value`` breaks a rule of ``meta`` (``path``: the field's)."""
    if "choices" in meta and value not in meta["choices"]:
        allowed = ", ".join(repr(c) for c in meta["choices"])
        raise FieldError(path, f"expected one of {allowed}, got {value!r}")
    if isinstance(value, tuple):
        for i, item in enumerate(value if "items" in meta else ()):
            if item not in meta["items"]:
                allowed = ", ".join(repr(c) for c in meta["items"])
                raise FieldError(_join(path, i), f"expected one of {allowed}, got {item!r}")
        if "length" in meta and len(value) != meta["length"]:
            raise FieldError(path, f"expected {meta['length']} values, got {len(value)}")
        if "min_length" in meta and len(value) < meta["min_length"]:
            raise FieldError(path, f"expected at least {meta['min_length']} values, got {len(value)}")
    bounded = any(k in meta for k in ("min", "max", "gt", "lt"))
    for v, p in _numbers(value, path):
        if bounded and v != v:
            raise FieldError(p, f"expected a number{_range_hint(meta)}, got nan")
        if "min" in meta and v < meta["min"]:
            raise FieldError(p, f"expected a value >= {meta['min']}, got {v!r}{_range_hint(meta)}")
        if "max" in meta and v > meta["max"]:
            raise FieldError(p, f"expected a value <= {meta['max']}, got {v!r}{_range_hint(meta)}")
        if "gt" in meta and v <= meta["gt"]:
            raise FieldError(p, f"expected a value > {meta['gt']}, got {v!r}{_range_hint(meta)}")
        if "lt" in meta and v >= meta["lt"]:
            raise FieldError(p, f"expected a value < {meta['lt']}, got {v!r}{_range_hint(meta)}")


def _numbers(value: Any, path: str):
    """Every number in a value, nested tuples included, with its indexed path."""
    if isinstance(value, tuple):
        for i, v in enumerate(value):
            yield from _numbers(v, _join(path, i))
    elif isinstance(value, int | float) and not isinstance(value, bool):
        yield value, path


def _range_hint(meta: Mapping[str, Any]) -> str:
    if not any(k in meta for k in ("min", "max", "gt", "lt")):
        return ""
    lo = f"[{meta['min']}" if "min" in meta else (f"({meta['gt']}" if "gt" in meta else "(-inf")
    hi = f"{meta['max']}]" if "max" in meta else (f"{meta['lt']})" if "lt" in meta else "inf)")
    return f" (allowed range {lo}, {hi})"


def _convert_dataclass(cls: Any, value: Any, source: str, path: str) -> Any:
    if not issubclass(cls, Schema):
        raise TypeError(f"{cls.__name__} is not a sim.schema.Schema dataclass: its rules would not run")
    if isinstance(value, cls):
        return value
    if not isinstance(value, Mapping):
        raise ConfigError(f"{_where(source, path)}: expected a table, got {value!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in value if k not in fields]
    if unknown:
        allowed = ", ".join(sorted(fields))
        raise ConfigError(
            f"{source}: unknown field '{_join(path, unknown[0])}'; allowed fields: {allowed}"
        )
    kwargs = {}
    for name, f in fields.items():
        fpath = _join(path, name)
        if name not in value:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{source}: missing required field '{fpath}' ({_type_name(hints[name])})")
            continue
        kwargs[name] = _convert(hints[name], value[name], source, fpath)
    try:
        return cls(**kwargs)
    except FieldError as exc:
        raise ConfigError(f"{_where(source, _join(path, exc.field))}: {exc.message}") from None
