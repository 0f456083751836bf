"""What a built-in study is: a spec builder and a report (figures, findings, paragraph)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from visionsync.config import to_dict
from visionsync.presets import load_preset
from visionsync.sweep.keys import display_value
from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec, parse_spec

__all__ = ["Study", "StudyReport", "study_spec", "BIAS", "SENSORS", "cameras_only", "matches"]

#: The camera modes on a base that reads an encoder and a camera (``pot_carry_vision``): ``vision``
#: and ``fused`` read the same sensors and differ in the estimation (``estimator.base_bias``
#: false / true); ``vision_only`` is a sensor list without the encoder (:func:`cameras_only`).
BIAS = "estimator.base_bias"
SENSORS = "sensors"


def cameras_only(base: str = "pot_carry_vision", **camera: Any) -> list[dict[str, Any]]:
    """The ``[[sensors]]`` list of preset ``base`` without its joint sensor (``vision_only``), every
    camera with the options ``camera`` (the whole list is the value of the key ``sensors``)."""
    cfg = load_preset(base)
    return [{**to_dict(c), **camera} for c in cfg.cameras]


def matches(params: Mapping[str, Any], keys: Mapping[str, Any]) -> bool:
    """Whether a row's params (as the results table shows them) hold every ``key: value``."""
    return all(params.get(k) == display_value(v) for k, v in keys.items())


class StudyReport(NamedTuple):
    """What a study concluded from its rows.

    Attributes:
        findings: the measured numbers (``findings.json``).
        paragraph: Markdown, the study's section in ``docs/studies.md`` (figures referenced by name).
        figures: the study's figure files.
    """

    findings: dict[str, Any]
    paragraph: str
    figures: list[Path]


@dataclass(frozen=True)
class Study:
    """A built-in study.

    Attributes:
        name: the name ``--study`` takes.
        title: the section title in ``docs/studies.md``.
        summary: one line for ``--list``.
        spec: ``spec(quick)`` -> the sweep.
        report: ``report(result, figures_folder)`` -> the figures, findings and paragraph.
    """

    name: str
    title: str
    summary: str
    spec: Callable[[bool], SweepSpec]
    report: Callable[[SweepResult, Path], StudyReport]


def study_spec(
    name: str,
    quick: bool,
    *,
    description: str,
    base: Any,
    seeds: int | Sequence[int],
    metrics: Sequence[str],
    fixed: Mapping[str, Any] | None = None,
    cases: Sequence[Mapping[str, Any]] = (),
    grid: Mapping[str, Sequence[Any]] | None = None,
) -> SweepSpec:
    """A study's sweep, validated as a spec file is: named ``name`` (``name_quick`` for the quick
    variant), its messages naming the study."""
    data: dict[str, Any] = {
        "name": name + ("_quick" if quick else ""),
        "description": description,
        "base": base,
        "seeds": seeds if isinstance(seeds, int) else list(seeds),
        "metrics": list(metrics),
    }
    if fixed:
        data["set"] = dict(fixed)
    if cases:
        data["cases"] = [dict(c) for c in cases]
    if grid:
        data["grid"] = {k: list(v) for k, v in grid.items()}
    return parse_spec(data, source=f"study {name}")
