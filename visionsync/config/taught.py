"""What a compiled twin was taught, option by option: a schema of a config's fields and values.

A schema maps every field of a config dataclass to what the twin knows of it:

* :data:`ANY` — every value the config validates (a number, a gain, a name);
* a tuple — the values it was taught (an option's choices, e.g. ``("hold", "extrapolate")``);
* a mapping — the schema of a nested dataclass (or of each entry of a tuple of dataclasses);
* a callable ``(value, where) -> str | None`` — its own verdict: None where the twin runs the
  value, else why not (e.g. a latency that is not zero, an entry whose kind brings its schema).

:func:`untaught` walks a config against a schema and gives the first field or value the twin was
not taught: a field the schema does not name (a field added to a dataclass since), a value outside
a tuple, a verdict. So a new option or field runs where it is implemented until the twin is taught
it, never as something else (the C loop, :mod:`visionsync.experiment.compiled`, and the kinds'
``compiled`` schemas, :mod:`visionsync.config.kinds`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, Union

__all__ = ["ANY", "Schema", "untaught", "zero", "none", "fields_of"]

#: Every value the config validates.
ANY = "any"
#: What a schema holds for one field (see the module).
Schema = Union[str, tuple[Any, ...], Mapping[str, Any], Callable[[Any, str], Union[str, None]]]  # noqa: UP007


def zero(why: str) -> Callable[[Any, str], str | None]:
    """A verdict: the twin runs the field at 0 only (``why``: what runs elsewhere otherwise)."""

    def check(value: Any, where: str) -> str | None:
        return None if value == 0 else f"{where} = {value!r} ({why})"

    return check


def none(why: str) -> Callable[[Any, str], str | None]:
    """A verdict: the twin runs the field left out only (``why``: what it would bring)."""

    def check(value: Any, where: str) -> str | None:
        return None if value is None else f"{where} given ({why})"

    return check


def fields_of(cls: type, schema: Schema = ANY) -> dict[str, Schema]:
    """Every field of the dataclass ``cls`` with one ``schema`` (e.g. the fields a kind never reads)."""
    return {f.name: schema for f in dataclasses.fields(cls)}


def untaught(value: Any, schema: Schema, where: str, twin: str = "the twin") -> str | None:
    """The first field or value of ``value`` (a config, or one of its fields) outside ``schema``,
    as a phrase naming it by its dotted path and what ``twin`` was taught; None: all taught."""
    if schema == ANY:
        return None
    if callable(schema):
        return schema(value, where)
    if isinstance(schema, tuple):
        if value in schema:
            return None
        return f"{where} = {value!r} ({twin} was taught {', '.join(map(repr, schema))})"
    if value is None:
        return None
    if isinstance(value, tuple):
        for i, item in enumerate(value):
            why = untaught(item, schema, f"{where}[{getattr(item, 'name', i)}]", twin)
            if why:
                return why
        return None
    assert isinstance(schema, Mapping) and dataclasses.is_dataclass(value), (where, schema)
    for f in dataclasses.fields(value):
        name = f.metadata.get("toml", f.name)
        at = f"{where}.{name}" if where else name
        if f.name not in schema:
            return f"{at}: a field {twin} was not taught"
        why = untaught(getattr(value, f.name), schema[f.name], at, twin)
        if why:
            return why
    return None
