"""Dotted config keys: ``link.delay``, ``cameras.0.rate``, ``controller.coupling.k_eps``.

A sweep names what it varies by the dotted path of the key in the experiment's TOML (the names
``visionsync presets show`` prints: ``controller.lambda``, not the field ``lam``); an array of
tables is indexed by position (``arms.1.q0_offset_deg``, ``cameras.0.latency``). A path is checked
against the config's dataclasses, not only against the base config, so a key the base leaves at
its default (or a section it omits, such as ``occluder``) can still be swept; an unknown key is
refused with its near matches and the valid keys at the level where it went wrong.

A number given for a vector key (``k_eps = 20`` for ``k_eps = [10, 10]``) sets every entry; the
value of a vector key whose entries are all equal is *shown* as that number in the results table.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import types
from typing import Any, Union, get_args, get_origin, get_type_hints

from visionsync.config import ExperimentConfig
from visionsync.errors import ConfigError

__all__ = ["key_paths", "check_key", "key_type", "get_key", "set_key", "display_value"]


@functools.cache
def _fields(cls: type) -> dict[str, tuple[dataclasses.Field[Any], Any]]:
    hints = get_type_hints(cls)
    return {f.metadata.get("toml", f.name): (f, hints[f.name]) for f in dataclasses.fields(cls)}


def _strip_optional(tp: Any) -> Any:
    if get_origin(tp) in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _table_array(tp: Any) -> type | None:
    """The dataclass of an array of tables (``tuple[ArmConfig, ...]``), else None."""
    if get_origin(tp) is tuple:
        args = get_args(tp)
        if args and _is_dataclass_type(args[0]):
            return args[0]
    return None


def _is_vector(tp: Any) -> bool:
    tp = _strip_optional(tp)
    if get_origin(tp) in (Union, types.UnionType):  # Gain: a vector or a matrix
        return any(_is_vector(a) for a in get_args(tp))
    return get_origin(tp) is tuple and _table_array(tp) is None


def key_paths(base: dict[str, Any], cls: type = ExperimentConfig, prefix: str = "") -> list[str]:
    """Every leaf key of ``cls`` as a dotted path (arrays of tables indexed as in ``base``)."""
    out = []
    for name, (_, tp) in _fields(cls).items():
        path = f"{prefix}{name}"
        tp = _strip_optional(tp)
        if _is_dataclass_type(tp):
            out += key_paths(base.get(name) or {}, tp, f"{path}.")
        elif (inner := _table_array(tp)) is not None:
            items = base.get(name) or []
            for i in range(max(1, len(items))):
                out += key_paths(items[i] if i < len(items) else {}, inner, f"{path}.{i}.")
        else:
            out.append(path)
    return out


def _unknown(key: str, where: str, valid: list[str], base: dict[str, Any]) -> ConfigError:
    near = difflib.get_close_matches(key, key_paths(base), n=3, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
    level = f" in [{where}]" if where else ""
    return ConfigError(f"unknown config key {key!r}{hint} (valid keys{level}: {', '.join(sorted(valid))})")


def _walk(base: dict[str, Any], key: str) -> tuple[list[str | int], Any]:
    """The path of ``key`` (names and indices) and the type of its leaf; ConfigError if unknown."""
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ConfigError(f"config key {key!r} is not a dotted path (e.g. 'link.delay')")
    cls: Any = ExperimentConfig
    node: Any = base
    path: list[str | int] = []
    i = 0
    while i < len(parts):
        fields = _fields(cls)
        name = parts[i]
        where = ".".join(str(p) for p in path)
        if name not in fields:
            raise _unknown(key, where, list(fields), base)
        path.append(name)
        tp = _strip_optional(fields[name][1])
        node = node.get(name) if isinstance(node, dict) else None
        i += 1
        if _is_dataclass_type(tp):
            if i == len(parts):
                raise ConfigError(
                    f"config key {key!r} is a table; sweep one of its keys ({', '.join(sorted(_fields(tp)))})"
                )
            cls = tp
            continue
        inner = _table_array(tp)
        if inner is not None:
            count = len(node) if isinstance(node, list) else 0
            if i == len(parts):  # the whole array: a list of tables, each checked when read back
                return path, tp
            if not parts[i].isdigit():
                raise ConfigError(
                    f"config key {key!r}: {'.'.join(map(str, path))} is an array of tables; "
                    f"index it, e.g. '{'.'.join(map(str, path))}.0.{next(iter(_fields(inner)))}'"
                )
            index = int(parts[i])
            if index >= count:
                raise ConfigError(
                    f"config key {key!r}: the base config has {count} entr"
                    f"{'y' if count == 1 else 'ies'} in {'.'.join(map(str, path))}"
                    + (f" (index 0..{count - 1})" if count else "")
                )
            path.append(index)
            node = node[index]
            cls = inner
            i += 1
            if i == len(parts):
                raise ConfigError(
                    f"config key {key!r} is a table; sweep one of its keys "
                    f"({', '.join(sorted(_fields(inner)))})"
                )
            continue
        if i != len(parts):
            raise ConfigError(f"config key {key!r}: {'.'.join(map(str, path))} is a value, not a table")
        return path, tp
    raise AssertionError("unreachable")  # pragma: no cover


def check_key(base: dict[str, Any], key: str) -> None:
    """ConfigError unless ``key`` names a value of the experiment config (near matches listed)."""
    if key == "seed":
        raise ConfigError("'seed' is not swept as a key: give the sweep's seeds = [...] instead")
    _walk(base, key)


def key_type(data: dict[str, Any], key: str) -> Any:
    """The annotated type of the value at ``key`` (``float``, ``int``, a vector's tuple type, ...)."""
    return _strip_optional(_walk(data, key)[1])


def get_key(data: dict[str, Any], key: str) -> Any:
    """The value at ``key`` in a config mapping (None where the key is left at its default)."""
    path, _ = _walk(data, key)
    node: Any = data
    for p in path:
        if isinstance(p, int):
            node = node[p]
        elif isinstance(node, dict) and p in node:
            node = node[p]
        else:
            return None
    return node


def set_key(data: dict[str, Any], key: str, value: Any) -> None:
    """Set ``key`` in the config mapping ``data`` (in place); a number for a vector fills it.

    Missing sections on the way (``occluder``) are created; the value's type is checked when the
    whole mapping is read back by :func:`visionsync.config.from_dict`.
    """
    path, tp = _walk(data, key)
    node: Any = data
    for p in path[:-1]:
        if isinstance(p, int):
            node = node[p]
        else:
            if not isinstance(node.get(p), dict) and not isinstance(node.get(p), list):
                node[p] = {}
            node = node[p]
    last = path[-1]
    if _is_vector(tp) and isinstance(value, (int, float)) and not isinstance(value, bool):
        old = node.get(last) if isinstance(node, dict) else None
        n = len(old) if isinstance(old, list) and old and not isinstance(old[0], list) else 2
        if isinstance(old, list) and old and isinstance(old[0], list):  # a matrix: its diagonal
            value = [[float(value) if r == c else 0.0 for c in range(len(old))] for r in range(len(old))]
        else:
            value = [value] * n
    node[last] = value


def display_value(value: Any) -> Any:
    """A config value as the results table shows it: a vector of equal numbers as that number, an
    array of named tables (``cameras``) as their names joined by ``+``."""
    if isinstance(value, list) and value and all(isinstance(v, dict) and "name" in v for v in value):
        return "+".join(str(v["name"]) for v in value)  # an array of tables set whole: its names
    if isinstance(value, list):
        flat = value
        if value and all(isinstance(v, list) for v in value):  # a matrix: diagonal if diagonal
            n = len(value)
            if all(value[r][c] == 0 for r in range(n) for c in range(len(value[r])) if r != c):
                flat = [value[r][r] for r in range(n)]
        if (
            flat
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in flat)
            and all(v == flat[0] for v in flat)
        ):
            return flat[0]
        return _compact(value)
    return value


def _compact(value: Any) -> str:
    import json

    return json.dumps(value, separators=(",", ":"))
