"""Dotted config keys: ``link.delay``, ``sensors.side.rate``, ``controller.coupling.k_eps``.

A sweep names what it varies by the dotted path of the key in the experiment's TOML (the names
``visionsync presets show`` prints: ``controller.lambda``, not the field ``lam``); an array of
tables is indexed by position or by an entry's name (``arms.1.q0_offset_deg``,
``arms.right.q0_offset_deg``, ``sensors.side.latency``; an entry of ``[[sensors]]`` takes the keys of
its kind). The old sensor sections' keys (``feedback.kind``, ``cameras.0.rate``) still work: they
are set on the old sections that the sensor list reads as (:func:`visionsync.config.legacy_sections`)
and translated back into ``[[sensors]]``, with one deprecation line per key. A path is checked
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
import logging
import types
from dataclasses import dataclass
from typing import Any, Union, get_args, get_origin, get_type_hints

from visionsync.config import (
    LEGACY_SECTIONS,
    ExperimentConfig,
    FeedbackConfig,
    LoopCameraConfig,
    legacy_sections,
    upgrade_legacy,
)
from visionsync.config.reader import tagged_kinds
from visionsync.errors import ConfigError

log = logging.getLogger(__name__)

__all__ = ["key_paths", "check_key", "key_type", "get_key", "set_key", "display_value"]


@dataclass(frozen=True)
class _Legacy:
    """The old sensor sections, as the old dotted keys name them."""

    feedback: FeedbackConfig = FeedbackConfig()
    cameras: tuple[LoopCameraConfig, ...] = ()


def _is_legacy(key: str) -> bool:
    return key.split(".", 1)[0] in LEGACY_SECTIONS


@functools.cache
def _warn_legacy(key: str) -> None:
    log.warning("config key %r is the old form: set on [feedback]/[[cameras]] and translated into "
                "[[sensors]]; the new keys are sensors.NAME.KEY (e.g. sensors.side.rate) and "
                "estimator.base_bias", key)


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


def _table_array(tp: Any) -> Any:
    """The entry type of an array of tables (``tuple[ArmConfig, ...]``: ArmConfig; the sensors'
    tagged union), else None."""
    if get_origin(tp) is tuple:
        args = get_args(tp)
        if args and (_is_dataclass_type(args[0]) or _kinds(args[0])):
            return args[0]
    return None


def _kinds(tp: Any) -> dict[str, type]:
    """kind -> class of an entry type told apart by ``kind`` (the registry of sensor kinds, or a
    union of dataclasses with a one-value ``kind`` each); empty for anything else."""
    return dict(tagged_kinds(tp) or {})


def _entry_class(inner: Any, item: Any) -> type:
    """The dataclass of one entry of an array of tables (by its ``kind`` for a tagged union)."""
    kinds = _kinds(inner)
    if not kinds:
        return inner
    kind = item.get("kind") if isinstance(item, dict) else None
    return kinds.get(str(kind), next(iter(kinds.values())))


def _index(items: list[Any], part: str) -> int | None:
    """The position ``part`` names: a number, or the ``name`` of an entry."""
    if part.isdigit():
        return int(part)
    return next((i for i, v in enumerate(items) if isinstance(v, dict) and v.get("name") == part), None)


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
                item = items[i] if i < len(items) else {}
                out += key_paths(item, _entry_class(inner, item), f"{path}.{i}.")
        else:
            out.append(path)
    return out


def _unknown(key: str, where: str, valid: list[str], base: dict[str, Any]) -> ConfigError:
    near = difflib.get_close_matches(key, key_paths(base), n=3, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
    level = f" in [{where}]" if where else ""
    return ConfigError(f"unknown config key {key!r}{hint} (valid keys{level}: {', '.join(sorted(valid))})")


def _walk(base: dict[str, Any], key: str, cls: Any = ExperimentConfig) -> tuple[list[str | int], Any]:
    """The path of ``key`` (names and indices) and the type of its leaf; ConfigError if unknown."""
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ConfigError(f"config key {key!r} is not a dotted path (e.g. 'link.delay')")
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
            items = node if isinstance(node, list) else []
            index = _index(items, parts[i])
            if index is None:
                names = [str(v["name"]) for v in items if isinstance(v, dict) and "name" in v]
                raise ConfigError(
                    f"config key {key!r}: {'.'.join(map(str, path))} is an array of tables; "
                    f"index it by position or name, e.g. "
                    f"'{'.'.join(map(str, path))}.0.{next(iter(_fields(_entry_class(inner, {}))))}'"
                    + (f" (names: {', '.join(names)})" if names else "")
                )
            if index >= count:
                raise ConfigError(
                    f"config key {key!r}: the base config has {count} entr"
                    f"{'y' if count == 1 else 'ies'} in {'.'.join(map(str, path))}"
                    + (f" (index 0..{count - 1})" if count else "")
                )
            path.append(index)
            node = node[index]
            cls = _entry_class(inner, node)
            i += 1
            if i == len(parts):
                raise ConfigError(
                    f"config key {key!r} is a table; sweep one of its keys "
                    f"({', '.join(sorted(_fields(cls)))})"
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
    _locate(base, key)


def _locate(data: dict[str, Any], key: str) -> tuple[dict[str, Any], list[str | int], Any]:
    """The mapping ``key`` is set in (``data``, or for an old sensor key the old sections that
    ``data``'s sensor list reads as), the key's path in it and the type of its leaf."""
    if _is_legacy(key):
        old = legacy_sections(data)
        return old, *_walk(old, key, _Legacy)
    return data, *_walk(data, key)


def key_type(data: dict[str, Any], key: str) -> Any:
    """The annotated type of the value at ``key`` (``float``, ``int``, a vector's tuple type, ...)."""
    return _strip_optional(_locate(data, key)[2])


def get_key(data: dict[str, Any], key: str) -> Any:
    """The value at ``key`` in a config mapping (None where the key is left at its default)."""
    data, path, _ = _locate(data, key)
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
    whole mapping is read back by :func:`visionsync.config.from_dict`. An old sensor key is set on
    the old sections and the result translated back into ``[[sensors]]``.
    """
    if _is_legacy(key):
        _warn_legacy(key)
        old, path, tp = _locate(data, key)
        _assign(old, path, tp, value)
        estimator = {k: v for k, v in (data.get("estimator") or {}).items() if k != "base_bias"}
        new = upgrade_legacy({**old, "estimator": estimator})
        data["sensors"], data["estimator"] = new["sensors"], new["estimator"]
        return
    path, tp = _walk(data, key)
    _assign(data, path, tp, value)


def _assign(data: dict[str, Any], path: list[str | int], tp: Any, value: Any) -> None:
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
