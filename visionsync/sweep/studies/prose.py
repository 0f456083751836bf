"""A study's paragraph as data: sentences are templates (``str.format`` fields named after the
measured values), a :class:`Choice` picks one of several by a value, and :func:`prose` fills them
from a dict of the values a short function measured from the findings."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

__all__ = ["Choice", "Sentence", "pick", "prose", "each", "numbers", "plural"]


class Choice(NamedTuple):
    """One of several templates: ``cases[values[key]]`` (no text where ``cases`` has no such case)."""

    key: str
    cases: Mapping[Any, str]


#: A template, or a choice of templates.
Sentence = str | Choice


def pick(sentence: Sentence, values: Mapping[str, Any]) -> str:
    """``sentence`` filled from ``values`` ("" for a choice without a template for its value)."""
    template = sentence if isinstance(sentence, str) else sentence.cases.get(values[sentence.key], "")
    return template.format_map(values)


def prose(sentences: Sequence[Sentence], values: Mapping[str, Any], sep: str = " ") -> str:
    """The ``sentences`` filled from ``values``, joined by ``sep`` (an empty one left out)."""
    return sep.join(t for t in (pick(s, values) for s in sentences) if t)


def each(sentence: Sentence, items: Iterable[Mapping[str, Any]], sep: str = ", ") -> str:
    """``sentence`` filled from each of ``items``, joined by ``sep`` (an empty one left out)."""
    return sep.join(t for t in (pick(sentence, v) for v in items) if t)


def numbers(xs: Iterable[float], spec: str = "g", sep: str = ", ") -> str:
    """``xs`` each in format ``spec``, joined by ``sep``: ``"0.1, 0.2, 0.5"``."""
    return sep.join(format(x, spec) for x in xs)


def plural(n: int, word: str) -> str:
    """``"1 seed"``, ``"2 seeds"``."""
    return f"{n} {word}{'s' if n != 1 else ''}"
