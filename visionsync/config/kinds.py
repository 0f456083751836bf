"""The registry of kinds: every ``[[sensors]]`` kind and every ``[estimator]`` kind, each one object.

A kind declares itself in one place (dm_control's observables, mink's tasks): its config dataclass
and the checks it makes across sections at load (:meth:`SensorKind.validate`), what it measures
(``"joint"``: each arm's joint angles; ``"points"``: marker points in the world) or accepts, the
phrase that describes an entry (:meth:`SensorKind.describe`), and how it is built at set-up
(``build``, which only :mod:`visionsync.experiment.setup` calls). The loop never asks "which mode
is this?": it asks the kinds.

The kinds live in :mod:`visionsync.kinds`, a folder of plugins above the loop's parts: this
registry finds them by importing each module of that folder on first use (every module registers
its kinds with :func:`register_sensor_kind` or :func:`register_estimator_kind`), so a new kind is a
new file there. This is the one import of the config layer that points up, and it is by name only
(``tests/test_layers.py`` holds it to that folder).
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal, Protocol, TypeVar

from visionsync.errors import ConfigError

__all__ = ["Measures", "SensorEntry", "SensorKind", "EstimatorKind", "register_sensor_kind",
           "register_estimator_kind",
           "sensor_kinds", "estimator_kinds", "sensor_kind", "estimator_kind", "kind_of", "measured",
           "entries_measuring", "sensor_kinds_line", "estimator_kinds_line", "KINDS_PACKAGE"]

#: What a sensor measures, and what an estimator accepts: each arm's joint angles, or marker
#: points in the world (``{arm}/ee``, ``{arm}/elbow``).
Measures = Literal["joint", "points"]
#: The folder of plugins the kinds are found in.
KINDS_PACKAGE = "visionsync.kinds"
#: An experiment's config (:class:`~visionsync.config.experiment.ExperimentConfig`, which imports
#: this registry: named here by its role).
ExperimentConfig = Any


class SensorEntry(Protocol):
    """What every ``[[sensors]]`` entry has: its kind and name, when it samples (``period`` s from
    ``phase``; 0: the control period) and how late its measurements arrive (``latency`` s), and its
    name on the run's schedule (``key``, ``sensors[NAME]``)."""

    @property
    def kind(self) -> str: ...

    @property
    def name(self) -> str: ...

    @property
    def period(self) -> float: ...

    @property
    def phase(self) -> float: ...

    @property
    def latency(self) -> float: ...

    @property
    def key(self) -> str: ...


class SensorKind(Protocol):
    """A ``[[sensors]]`` kind (see the module).

    Attributes:
        name: the entries' ``kind``.
        order: its place in the lists of kinds (messages, the schedule's order of kinds).
        config: the dataclass of its entries.
        measures: ``"joint"`` or ``"points"``.
        compiled: what the C loop was taught of its entries, field by field
            (:mod:`visionsync.config.taught`); None: the C loop does not run the kind.
    """

    @property
    def name(self) -> str: ...

    @property
    def compiled(self) -> Mapping[str, Any] | None: ...

    @property
    def order(self) -> int: ...

    @property
    def config(self) -> type: ...

    @property
    def measures(self) -> str: ...

    def ticks(self, entry: SensorEntry, control_dt: float) -> Mapping[str, tuple[float, float]]:
        """The entry on the run's schedule: key -> (period, phase) [s]."""
        ...

    def delays(self, entry: SensorEntry) -> list[tuple[str, float]]:
        """What delays the entry's first measurement, by name [s] (its phase, latency, jitter)."""
        ...

    def check_sampling(self, entry: SensorEntry, duration: float) -> None:
        """The entry samples more than once in a run of ``duration`` [s] (else a ConfigError)."""

    def validate(self, entries: Sequence[SensorEntry], cfg: ExperimentConfig) -> None:
        """The checks of its entries against the rest of the config (a one-line ConfigError)."""

    def describe(self, entry: SensorEntry, cfg: ExperimentConfig) -> str:
        """What the entry gives the controllers, as a phrase (``"a camera of 60 Hz, ..."``)."""
        ...

    def build(self, entries: Sequence[SensorEntry], ctx: Any) -> Any:
        """Its sensors on the run's schedule (:class:`~visionsync.kinds.base.SensorGroup`)."""
        ...


class EstimatorKind(Protocol):
    """An ``[estimator]`` kind (``estimator.kind``; see the module).

    Attributes:
        name: the value of ``estimator.kind``.
        accepts: the measurements it can take.
        needs: those it cannot do without (a subset of ``accepts``).
        bias: whether it can estimate the bias of the hand-measured bases (``estimator.base_bias``).
        order: its place in the lists of kinds (messages, compare's columns).
        robust: the values of ``estimator.robust`` it acts on, what ``"auto"`` resolves to first
            (``("none",)``: it has no innovation to act on).
        compiled: what the C loop was taught of ``[estimator]`` with this kind, field by field
            (:mod:`visionsync.config.taught`); None: the C loop does not run the kind.
    """

    @property
    def name(self) -> str: ...

    @property
    def compiled(self) -> Mapping[str, Any] | None: ...

    @property
    def accepts(self) -> frozenset[str]: ...

    @property
    def needs(self) -> frozenset[str]: ...

    @property
    def bias(self) -> bool: ...

    @property
    def order(self) -> int: ...

    @property
    def robust(self) -> tuple[str, ...]: ...

    @property
    def encoder_velocity(self) -> bool:
        """Whether ``estimator.velocity = "encoder"`` applies: the camera's point carried to the
        control time by the encoders from each frame's capture time, x' = J(q) q'."""
        ...

    def validate(self, cfg: ExperimentConfig) -> None:
        """Its checks against the rest of the config (a one-line ConfigError)."""

    def describe(self, cfg: ExperimentConfig) -> str:
        """What it makes of the measurements, as a phrase."""
        ...

    def measures_bases(self, cfg: ExperimentConfig) -> bool:
        """Whether the arms believe the bases the sensors measure (else the hand-measured ones)."""
        ...

    def correlated_errors(self, cfg: ExperimentConfig) -> bool:
        """Whether it knows the common part of a still marker's errors (seeded with more frames)."""
        ...

    def prepare(self, cfg: ExperimentConfig, scene: Any) -> None:
        """What it needs of the scene, checked before any sensor is built."""

    def build(self, ctx: Any, arm: Any, sources: Any) -> Any:
        """One arm's :class:`~visionsync.estimation.base.Estimator`."""
        ...


_SENSORS: dict[str, SensorKind] = {}
_ESTIMATORS: dict[str, EstimatorKind] = {}
_found = False


def register_sensor_kind(kind: SensorKind) -> SensorKind:
    """Add a sensor kind (a plugin module of :data:`KINDS_PACKAGE` calls this when imported)."""
    if kind.name in _SENSORS and _SENSORS[kind.name] is not kind:
        raise ValueError(f"sensor kind {kind.name!r} registered twice")
    _SENSORS[kind.name] = kind
    return kind


def register_estimator_kind(kind: EstimatorKind) -> EstimatorKind:
    """Add an estimator kind (a plugin module of :data:`KINDS_PACKAGE` calls this when imported)."""
    if kind.name in _ESTIMATORS and _ESTIMATORS[kind.name] is not kind:
        raise ValueError(f"estimator kind {kind.name!r} registered twice")
    _ESTIMATORS[kind.name] = kind
    return kind


def _discover() -> None:
    """Import every module of :data:`KINDS_PACKAGE` once (each registers its kinds)."""
    global _found
    if _found:
        return
    _found = True
    package = importlib.import_module(KINDS_PACKAGE)
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            importlib.import_module(f"{KINDS_PACKAGE}.{info.name}")


def sensor_kinds() -> Mapping[str, SensorKind]:
    """Every sensor kind, by name, in their declared order."""
    _discover()
    return {k.name: k for k in sorted(_SENSORS.values(), key=lambda k: (k.order, k.name))}


def estimator_kinds() -> Mapping[str, EstimatorKind]:
    """Every estimator kind, by name, in their declared order."""
    _discover()
    return {k.name: k for k in sorted(_ESTIMATORS.values(), key=lambda k: (k.order, k.name))}


def sensor_kinds_line() -> str:
    """The valid sensor kinds and what each measures, for a message."""
    return ", ".join(f"{k.name} ({k.measures})" for k in sensor_kinds().values())


def encoder_carriers() -> str:
    """The estimator kinds that take ``estimator.velocity = "encoder"``, for a message
    (``'kalman' or 'alpha_beta'``)."""
    return " or ".join(repr(n) for n, k in estimator_kinds().items() if k.encoder_velocity)


def estimator_kinds_line() -> str:
    """The valid estimator kinds and what each accepts, for a message, in their order."""
    kinds = estimator_kinds()
    return ", ".join(f"{n} ({' + '.join(sorted(k.accepts, reverse=True))})" for n, k in kinds.items())


_K = TypeVar("_K")


def _known(kinds: Mapping[str, _K], name: str, what: str, line: Callable[[], str]) -> _K:
    """``kinds[name]``; ConfigError naming the valid kinds (``line()``) where it is not one."""
    if name not in kinds:
        raise ConfigError(f"unknown {what} {name!r}; valid kinds and what each {line()}")
    return kinds[name]


def sensor_kind(name: str) -> SensorKind:
    """The sensor kind ``name``.

    Raises:
        ConfigError: an unknown kind, with the valid ones and what each measures.
    """
    return _known(sensor_kinds(), name, "sensor kind", lambda: f"measures: {sensor_kinds_line()}")


def estimator_kind(name: str) -> EstimatorKind:
    """The estimator kind ``name``.

    Raises:
        ConfigError: an unknown kind, with the valid ones and what each accepts.
    """
    return _known(estimator_kinds(), name, "estimator kind", lambda: f"accepts: {estimator_kinds_line()}")


def kind_of(entry: SensorEntry) -> SensorKind:
    """The kind of a ``[[sensors]]`` entry."""
    return sensor_kind(entry.kind)


def measured(sensors: Sequence[SensorEntry]) -> frozenset[str]:
    """What a sensor list measures (``"joint"``, ``"points"``)."""
    return frozenset(kind_of(s).measures for s in sensors)


def entries_measuring(sensors: Sequence[SensorEntry], what: str) -> tuple[SensorEntry, ...]:
    """The entries of ``sensors`` that measure ``what``, in their order."""
    return tuple(s for s in sensors if kind_of(s).measures == what)
