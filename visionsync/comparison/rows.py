"""The comparison as rows: one :class:`RunRow` per run, keyed by (mode, estimator, run).

Everything a person reads of a comparison — the headline, the mode lines, the tables, the choice
of the video — is computed from these rows, never from the mode names: a row knows its feedback
mode, its estimator (None for joint feedback), whether it ran with synchronization, how it ended
(on every seed, and why: its :class:`~visionsync.experiment.stops.Stop`), its metrics (SI, as in
``compare.json``: the mean over the seeds, each seed's value kept) and its resolved config.
:func:`document_rows` builds them from a ``compare.json`` mapping; a test builds them directly.

The order of :func:`best_row`: among the synchronized runs of real feedback (``ideal`` is the
reference, the true state, not a contender), a finished run with the grasp held beats one
without, which beats a run that stopped; then the least :data:`CRITERION` (the steady RMS
synchronization error); stopped runs by how long they lasted. Whether the first is a winner, or
tied within the seeds' spread, is :mod:`~visionsync.comparison.rank`'s.
"""

from __future__ import annotations

import dataclasses as dc
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from visionsync.config import EncoderConfig, ExperimentConfig, replace_config
from visionsync.errors import ConfigError
from visionsync.experiment.stops import Stop

__all__ = ["RunRow", "document_rows", "counterfactual_rows", "best_row", "partner", "columns_of",
           "finished_pairs", "REFERENCE", "CRITERION", "BASE_EXACT", "variant_config", "Preset", "PRESETS",
           "MODES", "POINT_MODES", "encoder_of", "Column"]

@dataclass(frozen=True)
class Preset:
    """A feedback mode as data: what a column of it reads of the base and estimates.

    Attributes:
        joint: the kind of its joint sensor (``"ideal"``, ``"encoder"``; None: none), on the base's
            joint sensor's timing.
        points: whether it reads the base's sensors of points (its cameras, or those a user's
            column names) under the column's estimator; else the pass-through.
        bias: ``estimator.base_bias`` (the hand-measured base's bias a state of the filter).
        exact_bases: whether the arms' ``base_error`` is removed.
        reference: whether it is the reference (the true state), not a contender and not a bound.
        sensors: what its sensors are, in words: a template of ``{points}`` (the sensors of points
            as :mod:`~visionsync.comparison.modes` names them), ``{encoders}`` (``12-bit
            encoders``) and ``{cutoff}`` (the encoders' rate filter [Hz]).
        colour: its colour in every figure (matplotlib's tab10).
    """

    joint: str | None
    points: bool = False
    bias: bool = False
    exact_bases: bool = False
    reference: bool = False
    sensors: str = ""
    colour: str = "k"


#: The five feedback modes, presets of a column, in the order of the table's columns.
PRESETS: dict[str, Preset] = {
    "ideal": Preset("ideal", exact_bases=True, reference=True, sensors="none (the true joint state)",
                    colour="tab:gray"),
    "encoder": Preset("encoder", sensors="{encoders}, rates by a filtered difference ({cutoff:g} Hz)",
                      colour="tab:blue"),
    "vision": Preset("encoder", points=True,
                     sensors="{points} for the end effectors, {encoders} for the joint angles",
                     colour="tab:orange"),
    "vision_only": Preset(None, points=True, sensors="{points} alone (elbow and end-effector markers)",
                          colour="tab:green"),
    "fused": Preset("encoder", points=True, bias=True, sensors="{encoders} every tick and {points}, fused",
                    colour="tab:purple"),
}
#: Feedback modes, in the order of the table's columns.
MODES = tuple(PRESETS)
#: The modes whose columns read sensors of points, one column per estimator.
POINT_MODES = tuple(m for m, p in PRESETS.items() if p.points)
#: The feedback mode that is the reference (the true state), not a contender.
REFERENCE = next(m for m, p in PRESETS.items() if p.reference)


@dataclass(frozen=True)
class Column:
    """One column of a comparison as data: a preset of :data:`PRESETS` (its joint sensor, its
    bases, its bias), the sensors of points it reads and the estimator that takes them.

    Its :attr:`name`, the key of ``compare.json``: ``MODE`` (joint feedback), ``MODE:ESTIMATOR``
    (a camera mode on the base's cameras) or a user's ``MODE@SENSOR[+SENSOR...]:ESTIMATOR`` (the
    config's sensors of points of those names in the cameras' place, e.g. ``vision@mocap:dynamics``).

    Attributes:
        mode: the preset's name.
        estimator: the estimator kind of a preset that reads points (None: joint feedback, passed
            through).
        points: the sensors of points a user's column names, in its order (empty: the base's cameras).
    """

    mode: str
    estimator: str | None = None
    points: tuple[str, ...] = ()

    @classmethod
    def parse(cls, name: str) -> Column:
        """The column of a name (:attr:`name`); its parts as written (:func:`~visionsync.comparison.
        compare.check_column` checks them)."""
        head, _, est = name.partition(":")
        mode, _, points = head.partition("@")
        return cls(mode, est or None, tuple(n for n in points.split("+") if n))

    @property
    def name(self) -> str:
        """``MODE``, ``MODE:ESTIMATOR`` or ``MODE@SENSORS:ESTIMATOR``."""
        if self.estimator is None:
            return self.mode
        where = f"@{'+'.join(self.points)}" if self.points else ""
        return f"{self.mode}{where}:{self.estimator}"

    @property
    def preset(self) -> Preset:
        """Its preset.

        Raises:
            ConfigError: an unknown mode, the valid ones listed.
        """
        preset = PRESETS.get(self.mode)
        if preset is None:
            raise ConfigError(f"unknown feedback mode {self.mode!r}; valid: {', '.join(PRESETS)}")
        return preset

    @property
    def reads_points(self) -> bool:
        """Whether it is a known preset that reads sensors of points (a camera mode)."""
        return self.mode in PRESETS and self.preset.points

    @property
    def feed(self) -> tuple[str, tuple[str, ...]]:
        """What it measures with, whatever its estimator: (preset, sensors of points). Two columns
        of one feed differ in their estimator alone."""
        return self.mode, self.points


#: The runs of a column, in order (:data:`visionsync.comparison.compare.RUNS`).
RUNS = ("sync", "nosync")
#: What the comparison ranks by: the RMS synchronization error over the steady part.
CRITERION = "rms_sync_error_steady_m"
#: The variant of a run that the comparison adds to find a stop's cause: its base error removed.
BASE_EXACT = "base_exact"


@dataclass(frozen=True)
class RunRow:
    """One run of a comparison (over its seeds).

    Attributes:
        mode: the feedback mode (``ideal``, ``encoder``, ``vision``, ``vision_only``, ``fused``).
        estimator: the camera mode's estimator kind (None: joint feedback, passed through).
        run: ``"sync"`` (the config's cross coupling) or ``"nosync"`` (coupling ``none``).
        status: ``"ok"`` (every seed finished), ``"diverged"``, ``"stopped"`` (a lost point with
            fallback ``stop``) or ``"error"``: the first seed's that did not finish.
        message: the recorded cause and time of that seed's stop ("" when every seed finished).
        metrics: the run's metrics, SI units in the names (``compare.json``), mean over the seeds.
        config: the run's resolved config (its first seed's).
        t_end: the last recorded time [s] (the least over the seeds; None: nothing recorded).
        wall_s: wall time of the run [s], every seed together.
        lost_points: the camera points it lost (mappings: arm, point, t_lost, t_regained, fallback).
        base_error: each arm's believed base pose against the true one, [x mm, y mm, heading deg].
        stop: why the first seed that stopped stopped (None: every seed finished).
        samples: each seed's metrics, in seed order (empty: one seed, ``metrics`` itself).
        seed_status: each seed's status, in seed order (empty: one seed, ``status``).
        variant: "" for a run of the comparison's columns; :data:`BASE_EXACT` for the run the
            comparison adds to find a stop's cause.
        points: a user's column's sensors of points in the cameras' place (``mocap`` of
            ``vision@mocap:dynamics``, names joined by +); "": the base's cameras.
    """

    mode: str
    estimator: str | None
    run: str
    status: str
    message: str
    metrics: Mapping[str, float]
    config: ExperimentConfig
    t_end: float | None = None
    wall_s: float = 0.0
    lost_points: tuple[Mapping[str, Any], ...] = ()
    base_error: Mapping[str, Sequence[float]] = field(default_factory=dict)
    stop: Stop | None = None
    samples: tuple[Mapping[str, float], ...] = ()
    seed_status: tuple[str, ...] = ()
    variant: str = ""
    points: str = ""

    @property
    def spec(self) -> Column:
        """Its column as data."""
        return Column(self.mode, self.estimator, tuple(n for n in self.points.split("+") if n))

    @property
    def column(self) -> str:
        """``MODE``, ``MODE:ESTIMATOR`` or a user's ``MODE@SENSORS:ESTIMATOR`` (:attr:`Column.name`)."""
        return self.spec.name

    @property
    def key(self) -> tuple[str, str]:
        """(column, run), the key of ``compare.json``."""
        return self.column, self.run

    @property
    def is_reference(self) -> bool:
        """Whether the run is the reference column's (the true state, :data:`REFERENCE`): not a
        contender and not a bound."""
        return self.spec.preset.reference

    @property
    def finished(self) -> bool:
        """Whether the run reached the end of the task on every seed."""
        return self.status == "ok"

    @property
    def camera(self) -> bool:
        """Whether a camera is in the run's loop."""
        return self.spec.preset.points

    @property
    def seeds(self) -> int:
        """How many seeds the row holds."""
        return max(1, len(self.samples))

    @property
    def finished_seeds(self) -> int:
        """How many of its seeds finished."""
        return sum(s == "ok" for s in self.seed_status) if self.seed_status else int(self.finished)

    @property
    def stopped_at(self) -> float | None:
        """When a run that did not finish stopped [s] (its stop's record, else its last sample)."""
        if self.finished:
            return None
        return self.stop.t if self.stop is not None else self.t_end

    def metric(self, name: str) -> float | None:
        """A metric's finite value (the mean over the seeds), or None (absent, or a diverged
        run's overflow)."""
        return _finite(self.metrics.get(name))

    def values(self, name: str) -> list[float]:
        """The metric on each seed, in seed order (finite values only; one value for one seed)."""
        if not self.samples:
            v = self.metric(name)
            return [] if v is None else [v]
        return [v for v in (_finite(s.get(name)) for s in self.samples) if v is not None]

    def spread(self, name: str) -> float:
        """The range of the metric over the seeds (max − min; 0 for one seed) [its unit]."""
        v = self.values(name)
        return max(v) - min(v) if len(v) > 1 else 0.0


def _finite(v: object) -> float | None:
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def _row(column: str, run: str, facts: Mapping[str, Any], metrics: Mapping[str, float],
         samples: Sequence[Mapping[str, float]], config: ExperimentConfig, variant: str = "") -> RunRow:
    col = Column.parse(column)
    seeds = facts.get("seeds") or []
    stop = facts.get("stop")
    return RunRow(
        mode=col.mode, estimator=col.estimator, run=run, status=facts["status"],
        message=facts.get("message", ""), metrics=metrics, config=config, t_end=facts.get("t_end"),
        wall_s=float(facts.get("wall_s", 0.0)), lost_points=tuple(facts.get("lost_points", ())),
        base_error=facts.get("base_error", {}), stop=Stop.from_dict(stop) if stop else None,
        samples=tuple(samples) if len(samples) > 1 else (),
        seed_status=tuple(s["status"] for s in seeds) if len(seeds) > 1 else (), variant=variant,
        points="+".join(col.points),
    )


def document_rows(doc: Mapping[str, Any], configs: Mapping[tuple[str, str], ExperimentConfig]
                  ) -> list[RunRow]:
    """The rows of a ``compare.json`` mapping, in its column order, sync before nosync.

    Args:
        doc: the mapping (:func:`~visionsync.comparison.compare.compare_document`).
        configs: each run's resolved config by (column, run), as it ran.
    """
    rows = []
    per_seed = doc.get("per_seed") or {}
    for column, runs in doc["status"].items():
        for run in RUNS:
            facts = runs.get(run)
            if facts is None:
                continue
            rows.append(_row(column, run, facts, doc["modes"].get(column, {}).get(run, {}),
                             per_seed.get(column, {}).get(run, ()), configs[(column, run)]))
    return rows


def counterfactual_rows(doc: Mapping[str, Any], configs: Mapping[tuple[str, str], ExperimentConfig]
                        ) -> list[RunRow]:
    """The runs the comparison added to find a stop's cause (``compare.json``'s
    ``counterfactuals``: by column, variant and run), each with its config changed as the variant
    says (:data:`BASE_EXACT`: every arm's base error removed)."""
    out = []
    for column, variants in (doc.get("counterfactuals") or {}).items():
        for variant, runs in variants.items():
            for run in RUNS:
                entry = runs.get(run)
                if entry is None:
                    continue
                cfg = variant_config(configs[(column, run)], variant)
                out.append(_row(column, run, entry["status"], entry["metrics"], entry.get("per_seed", ()),
                                cfg, variant))
    return out


def variant_config(cfg: ExperimentConfig, variant: str) -> ExperimentConfig:
    """``cfg`` as the counterfactual ``variant`` runs it (:data:`~visionsync.comparison.
    rows.BASE_EXACT`: every arm's base error removed, the name suffixed)."""
    if variant != BASE_EXACT:
        raise ValueError(f"unknown counterfactual {variant!r}; valid: {BASE_EXACT}")
    arms = tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in cfg.arms)
    return replace_config(cfg, name=f"{cfg.name}_{BASE_EXACT}", arms=arms)


def columns_of(rows: Iterable[RunRow]) -> list[str]:
    """The columns of ``rows`` in their order."""
    return list(dict.fromkeys(r.column for r in rows))


def partner(rows: Sequence[RunRow], row: RunRow) -> RunRow | None:
    """The other run of ``row``'s column (sync ↔ nosync, the same variant), or None."""
    other = "nosync" if row.run == "sync" else "sync"
    return next((r for r in rows if r.column == row.column and r.run == other and r.variant == row.variant),
                None)


def finished_pairs(rows: Sequence[RunRow]) -> list[tuple[RunRow, RunRow]]:
    """(sync, nosync) of every column whose two runs finished, in column order."""
    out = []
    for r in rows:
        if r.run == "sync" and r.finished and not r.variant:
            p = partner(rows, r)
            if p is not None and p.finished:
                out.append((r, p))
    return out


def criterion(row: RunRow) -> float | None:
    """What the comparison ranks by (:data:`CRITERION`), the mean over the seeds."""
    return row.metric(CRITERION)


def _rank(row: RunRow) -> tuple[int, float]:
    if row.finished:
        held = row.metric("grasp_held")
        value = criterion(row)
        return (0 if held is None or held >= 0.5 else 1), (value if value is not None else math.inf)
    return 2, -(row.stopped_at or 0.0)


def encoder_of(cfg: ExperimentConfig) -> EncoderConfig:
    """The config's encoder entry (the default encoder's where it has none: its counts, its filter)."""
    return next(iter(cfg.entries(EncoderConfig)), EncoderConfig())


def best_row(rows: Iterable[RunRow], camera: bool = False, finished: bool = True) -> RunRow | None:
    """The synchronized run of real feedback first in the order of the module, or None.

    Args:
        rows: the comparison's rows.
        camera: only camera modes (the default video).
        finished: only runs that finished; False: the best of the others when none did.
    """
    sync = [r for r in rows if r.run == "sync" and not r.is_reference and not r.variant
            and (r.camera and bool(r.config.cameras) or not camera)]
    if finished:
        sync = [r for r in sync if r.finished]
    return min(sync, key=_rank) if sync else None
