"""What a built-in study is: a spec builder and a report (figures, findings, paragraph)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from visionsync.sweep.run import SweepResult
from visionsync.sweep.spec import SweepSpec

__all__ = ["Study", "StudyReport"]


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
