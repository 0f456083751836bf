"""The one validating reader of every config dataclass: TOML mappings into frozen dataclasses.

Loading rejects unknown keys (naming the valid ones), wrong types and values out of the ranges a
field declares (``positive``, ``nonneg``, ``probability``, ``maximum`` in its metadata), each with
a one-line :class:`~visionsync.errors.ConfigError` that names the offending key by its dotted
path. An array of tables told apart by ``kind`` reads each entry as its kind's class (a union of
dataclasses, or a registry of kinds, :func:`register_tagged`); a class may translate its old
forms first (:func:`register_upgrade`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import types
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from visionsync.errors import ConfigError
from visionsync.inputs import read_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["meta", "from_dict", "to_dict", "convert", "parse_toml", "read_toml", "check_fields",
           "check_range", "type_hints", "toml_name", "register_upgrade", "register_tagged", "tagged_kinds",
           "Vector", "Gain"]

T = TypeVar("T")
Vector = tuple[float, ...]
Gain = Union[tuple[float, ...], tuple[tuple[float, ...], ...]]  # noqa: UP007 - evaluated at runtime on 3.10


def meta(doc: str, **kw: Any) -> dict[str, Any]:
    """A field's metadata: its ``doc`` and its declared range (``positive``, ``nonneg``, ...)."""
    return {"doc": doc, **kw}


#: Classes that translate their old forms before they are read (the top-level mapping only).
_UPGRADES: dict[type, Callable[[dict[str, Any], str | None], dict[str, Any]]] = {}
#: Base classes whose entries are told apart by ``kind`` through a registry (kind -> class), and
#: what a message about an unknown kind adds.
_TAGGED: dict[type, Callable[[], Mapping[str, type]]] = {}
_TAGGED_NOTE: dict[type, Callable[[], str]] = {}


def register_upgrade(cls: type, upgrade: Callable[[dict[str, Any], str | None], dict[str, Any]]) -> None:
    """``upgrade(data, source)`` translates a top-level mapping of ``cls`` before it is read."""
    _UPGRADES[cls] = upgrade


def register_tagged(base: type, kinds: Callable[[], Mapping[str, type]],
                    note: Callable[[], str] | None = None) -> None:
    """Entries typed ``base`` are read as ``kinds()[entry["kind"]]`` (a registry of kinds); an
    unknown kind's message ends with ``note()``."""
    _TAGGED[base] = kinds
    if note is not None:
        _TAGGED_NOTE[base] = note


def tagged_kinds(tp: Any) -> Mapping[str, type] | None:
    """kind -> class of an entry type told apart by ``kind`` (a registered base, or a union of
    dataclasses with a one-value ``kind`` Literal each); None for any other type."""
    if isinstance(tp, type) and tp in _TAGGED:
        return _TAGGED[tp]()
    return _tagged(tp)


def toml_name(f: dataclasses.Field[Any]) -> str:
    return f.metadata.get("toml", f.name)


@functools.cache
def type_hints(cls: type) -> dict[str, Any]:
    """``get_type_hints`` of a config class, evaluated once (a sweep builds thousands of configs)."""
    return get_type_hints(cls)


def from_dict(cls: type, data: Any, path: str = "", source: str | None = None) -> Any:
    """Build dataclass ``cls`` from a TOML mapping, rejecting unknown keys and wrong types (a
    class's old forms translated first, :func:`register_upgrade`; ``source``: the file named in
    its deprecation line)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'} must be a table, got {type(data).__name__}")
    if not path and cls in _UPGRADES:
        data = _UPGRADES[cls](data, source)
    hints = type_hints(cls)
    fields_by_key = {toml_name(f): f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields_by_key))
    if unknown:
        where = f" in [{path}]" if path else ""
        raise ConfigError(
            f"unknown key {unknown[0]!r}{where}; valid keys: {', '.join(sorted(fields_by_key))}"
        )
    missing = [k for k, f in fields_by_key.items() if f.metadata.get("required") and k not in data]
    if missing:
        where = f" in [{path}]" if path else ""
        empty = " (the config is empty)" if not data else ""
        raise ConfigError(f"missing required key{'s' if len(missing) > 1 else ''} "
                          f"{', '.join(repr(k) for k in missing)}{where}{empty}")
    kwargs = {}
    for key, value in data.items():
        f = fields_by_key[key]
        sub = f"{path}.{key}" if path else key
        kwargs[f.name] = convert(hints[f.name], value, sub)
        check_range(f, kwargs[f.name], sub)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path or 'config'}: {exc}") from exc


def check_fields(obj: Any) -> None:
    """The range checks of ``obj``'s own scalar fields, for a config built in code as for one read
    from TOML (the same bounds as the command line's: a seed >= 0)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            check_range(f, value, toml_name(f))


def check_range(f: dataclasses.Field[Any], value: Any, path: str) -> None:
    top = f.metadata.get("maximum")
    if top is not None and value > top:  # a count: bounded before anything is allocated for it
        raise ConfigError(f"{path} must be at most {top:,} ({f.metadata['doc']}), got {value:,}")
    if f.metadata.get("positive") and not value > 0:
        raise ConfigError(f"{path} must be > 0, got {value}")
    if f.metadata.get("nonneg") and not value >= 0:
        raise ConfigError(f"{path} must be >= 0, got {value}")
    if f.metadata.get("probability") and not 0 <= value <= 1:
        raise ConfigError(f"{path} must be a probability in [0, 1], got {value}")


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin is tuple:
        args = get_args(tp)
        return "array of arrays (a matrix)" if args and get_origin(args[0]) is tuple else "array of numbers"
    return getattr(tp, "__name__", str(tp))


def _fits(tp: Any, value: Any) -> bool:
    """Whether ``value`` has the shape and kinds of ``tp``, its ranges aside (NaN is a number)."""
    origin = get_origin(tp)
    if origin is tuple:
        inner = get_args(tp)[0]
        return isinstance(value, (list, tuple)) and all(_fits(inner, v) for v in value)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return isinstance(value, dict)
    return isinstance(tp, type) and isinstance(value, tp)


def convert(tp: Any, value: Any, path: str) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if value is None and type(None) in get_args(tp):
            return None
        fitting = [a for a in args if _fits(a, value)]
        if len(fitting) == 1:  # its shape says which was meant: its own error names the entry
            return convert(fitting[0], value, path)
        errors = []
        for a in args:
            try:
                return convert(a, value, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(
            errors[0]
            if len(errors) == 1
            else f"{path}: expected {' or '.join(_type_name(a) for a in args)}, got {value!r}"
        )
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(
                f"{path} must be one of {', '.join(repr(a) for a in get_args(tp))}; got {value!r}"
            )
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return from_dict(tp, value, path)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path} must be an array, got {value!r}")
        inner = get_args(tp)[0]
        kinds = tagged_kinds(inner)
        if kinds:
            note = _TAGGED_NOTE.get(inner) if isinstance(inner, type) else None
            return tuple(_tagged_entry(kinds, v, path, i, note) for i, v in enumerate(value))
        if isinstance(inner, type) and dataclasses.is_dataclass(inner):
            out = []
            for i, v in enumerate(value):
                name = v.get("name", i) if isinstance(v, dict) else i
                out.append(from_dict(inner, v, f"{path}[{name}]"))
            return tuple(out)
        return tuple(convert(inner, v, f"{path}[{i}]") for i, v in enumerate(value))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{path} must be a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path} must be an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path} must be a string, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path} must be true or false, got {value!r}")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # pragma: no cover


@functools.cache
def _tagged(tp: Any) -> dict[str, type] | None:
    """A union of dataclasses told apart by their ``kind`` (a one-value Literal each): kind -> class."""
    if get_origin(tp) not in (Union, types.UnionType):
        return None
    out = {}
    for a in get_args(tp):
        kind = type_hints(a).get("kind") if isinstance(a, type) and dataclasses.is_dataclass(a) else None
        if kind is None or get_origin(kind) is not Literal or len(get_args(kind)) != 1:
            return None
        out[get_args(kind)[0]] = a
    return out


def _tagged_entry(kinds: Mapping[str, type], value: Any, path: str, i: int,
                  note: Callable[[], str] | None = None) -> Any:
    name = value.get("name", i) if isinstance(value, dict) else i
    where = f"{path}[{name}]"
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table, got {type(value).__name__}")
    if "kind" not in value:
        raise ConfigError(f"{where}: missing required key 'kind' (one of {', '.join(map(repr, kinds))})")
    kind = value["kind"]
    if kind not in kinds:
        extra = f" ({note()})" if note is not None else ""
        raise ConfigError(f"{where}.kind must be one of {', '.join(map(repr, kinds))}; got {kind!r}{extra}")
    return from_dict(kinds[kind], value, where)


def parse_toml(cls: type[T], text: str, source: str = "<string>") -> T:
    """Parse TOML text into the validated dataclass ``cls``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc
    return from_dict(cls, data, source=source)


def read_toml(cls: type[T], path: str | Path,
              anchor: Callable[[Any, Path], Any] | None = None) -> T:
    """Read a TOML file into the validated dataclass ``cls``; ``anchor(data, folder)`` makes the
    file paths it holds relative to the file's folder (e.g.
    :func:`~visionsync.config.experiment.anchor_paths`): a config copied into a run folder runs
    from anywhere."""
    p = Path(path)
    text = read_text(p, "config file", ConfigError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    if anchor is not None:
        data = anchor(data, p.absolute().parent)
    return from_dict(cls, data, source=str(p))


def to_dict(obj: Any) -> Any:
    """A dataclass as a TOML-ready mapping (TOML key names, None fields dropped)."""
    if dataclasses.is_dataclass(obj):
        out = {}
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if v is None:
                continue
            out[toml_name(f)] = to_dict(v)
        return out
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj

