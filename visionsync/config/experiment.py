"""A whole experiment's config (:class:`ExperimentConfig`), its validation across sections, its
schedule, and the TOML text it is read from and written as.

Checks that need the scene (named elements, reachability of the trajectories) run when the
experiment is set up, still before any simulation step.
"""

from __future__ import annotations

import dataclasses
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
import tomli_w

from visionsync.config.estimator import EstimatorConfig, validate_outliers
from visionsync.config.kinds import (
    entries_measuring,
    estimator_kind,
    estimator_kinds,
    estimator_kinds_line,
    kind_of,
    measured,
    sensor_kinds,
    sensor_kinds_line,
)
from visionsync.config.legacy import upgrade_legacy
from visionsync.config.parts import (
    ArmConfig,
    ControllerConfig,
    LinkConfig,
    ObjectConfig,
    OccluderConfig,
    TimingConfig,
)
from visionsync.config.reader import (
    Gain,
    check_fields,
    meta,
    parse_toml,
    read_toml,
    register_upgrade,
    to_dict,
)
from visionsync.config.sensors import (
    CAMERA_MODEL_SOURCES,
    EncoderConfig,
    IdealSensorConfig,
    LoopCameraConfig,
    SensorConfig,
)
from visionsync.errors import ConfigError
from visionsync.gains import lyapunov_gain_check, mat2
from visionsync.schedule import Schedule

__all__ = ["ExperimentConfig", "schedule", "unused_parts", "loads_config", "load_config",
           "dumps_config", "anchor_paths"]

log = logging.getLogger("visionsync.config")

E = TypeVar("E")


@dataclass(frozen=True)
class ExperimentConfig:
    """A whole experiment (one run of ``visionsync run``)."""

    name: str = "experiment"
    description: str = ""
    scene: str = field(default="single_arm", metadata=meta("scene name or MJCF path", required=True))
    duration: float = field(default=10.0, metadata=meta("[s]", positive=True))
    #: Seed of the run: every stochastic part (pixel noise, jitter, losses of the link and of the
    #: camera frames) draws its own stream from it (:func:`visionsync.delay.component_rng`).
    seed: int = field(default=0, metadata=meta("seed of the run, >= 0 (as --seed)", nonneg=True))
    timing: TimingConfig = TimingConfig()
    controller: ControllerConfig = ControllerConfig()
    #: What the controllers measure: at most one joint sensor (``encoder`` or ``ideal``) and any
    #: number of cameras; what they make of it is the ``[estimator]``'s.
    sensors: tuple[SensorConfig, ...] = field(default=(IdealSensorConfig(),), metadata=meta("[[sensors]]"))
    estimator: EstimatorConfig = EstimatorConfig()
    occluder: OccluderConfig | None = None
    link: LinkConfig = LinkConfig()
    object: ObjectConfig | None = None
    arms: tuple[ArmConfig, ...] = field(default=(ArmConfig(),), metadata=meta("[[arms]]", required=True))

    def __post_init__(self) -> None:
        _validate_experiment(self)

    @property
    def joint_sensor(self) -> IdealSensorConfig | EncoderConfig | None:
        """The joint sensor of the list (each arm's encoders, or the ideal one), None without."""
        joint = entries_measuring(self.sensors, "joint")
        return cast("IdealSensorConfig | EncoderConfig", joint[0]) if joint else None

    @property
    def cameras(self) -> tuple[LoopCameraConfig, ...]:
        """The camera entries of the list, in its order."""
        return self.entries(LoopCameraConfig)

    def entries(self, config: type[E]) -> tuple[E, ...]:
        """The entries of the list whose dataclass is ``config`` (one kind's), in its order."""
        return tuple(s for s in self.sensors if type(s) is config)

    def replace_entries(self, config: type, **changes: Any) -> tuple[SensorConfig, ...]:
        """The sensor list with ``changes`` made to the entries whose dataclass is ``config``
        (``dataclasses.replace``), the others as they are, in its order."""
        return tuple(dataclasses.replace(cast(Any, s), **changes) if type(s) is config else s
                     for s in self.sensors)

    @property
    def has_cameras(self) -> bool:
        """Whether a camera closes the loop."""
        return bool(self.cameras)

    @property
    def measures(self) -> frozenset[str]:
        """What the sensor list measures (``"joint"``, ``"points"``: :mod:`visionsync.config.kinds`)."""
        return measured(self.sensors)



# ------------------------------------------------------------------ semantic validation
def _validate_experiment(cfg: ExperimentConfig) -> None:
    c = cfg.controller
    check_fields(cfg)
    if not cfg.arms:
        raise ConfigError("arms: at least one arm is needed")
    names = [a.name for a in cfg.arms]
    if len(set(names)) != len(names):
        raise ConfigError(f"arms: names must be unique, got {names}")
    mat2(c.lam, "controller.lambda")
    mat2(c.k_d, "controller.k_d")
    n_params = 3 if c.model == "planar3" else 5
    ad = c.adaptation
    if len(ad.theta_hat0) != n_params:
        raise ConfigError(
            f"controller.adaptation.theta_hat0 must have {n_params} entries for model "
            f"{c.model!r}, got {len(ad.theta_hat0)}"
        )
    if ad.law == "gradient":
        check_spd(ad.gamma, n_params, "controller.adaptation.gamma")
    for key in ("theta_min", "theta_max"):
        v = getattr(ad, key)
        if v and len(v) != n_params:
            raise ConfigError(f"controller.adaptation.{key} must be empty or have {n_params} entries")
    r = c.robust
    if len(r.k) != 2 or any(k < 0 for k in r.k):
        raise ConfigError(f"controller.robust.k must be 2 numbers >= 0, got {list(r.k)}")
    if len(r.phi) != 2 or any(not p > 0 for p in r.phi):
        raise ConfigError(f"controller.robust.phi must be 2 numbers > 0, got {list(r.phi)}")
    cp = c.coupling
    if cp.kind == "cross":
        if len(cfg.arms) != 2:
            raise ConfigError(f"controller.coupling 'cross' needs exactly 2 arms, got {len(cfg.arms)}")
        why = lyapunov_gain_check(
            mat2(c.lam, "controller.lambda"),
            mat2(cp.k_eps, "controller.coupling.k_eps", allow_zero=True),
            mat2(cp.beta, "controller.coupling.beta", allow_zero=True),
        )
        if why:
            raise ConfigError(f"controller.coupling: {why}")
    if cp.antiwindup == "leak" and not cp.leak > 0:
        raise ConfigError(f"controller.coupling.leak must be > 0 with antiwindup = 'leak', got {cp.leak:g}")
    if cp.antiwindup == "clamp" and not cp.eps_int_max > 0:
        raise ConfigError("controller.coupling.eps_int_max must be > 0 with antiwindup = 'clamp', got "
                          f"{cp.eps_int_max:g}")
    for arm in cfg.arms:
        _validate_arm(arm, cfg)
    # Each stream against the run first: a rate, latency or jitter far beyond the run is named as
    # that, not as what it would take of a part that depends on it (the dynamics filter's window).
    _validate_streams(cfg)
    _validate_sensors(cfg)
    _validate_estimator(cfg)
    schedule(cfg)


def _validate_streams(cfg: ExperimentConfig) -> None:
    """Every stream delivers something before the run ends: its first item (sent at its phase, 0
    for the link) arrives after its fixed delay and the median of its jitter (what each kind
    declares, :meth:`~visionsync.config.kinds.SensorKind.delays`). A stream that would deliver
    nothing is refused, naming each part of the sum that is not zero."""
    link = cfg.link
    streams: list[tuple[str, list[tuple[str, float]]]] = []
    for s in cfg.sensors:
        kind = kind_of(s)
        kind.check_sampling(s, cfg.duration)
        streams.append((s.key, kind.delays(s)))
    streams.append(("link", [("delay", link.delay), ("jitter", link.jitter)]))
    for where, parts in streams:
        total = sum(v for _, v in parts)
        if total < cfg.duration:
            continue
        named = [(k, v) for k, v in parts if v > 0]
        if len(named) == 1:
            (k, v), = named
            raise ConfigError(f"{where}.{k} = {v:g} s is not shorter than the run ({cfg.duration:g} s)")
        raise ConfigError(
            f"{where}.{' + '.join(k for k, _ in named)} = {' + '.join(f'{v:g}' for _, v in named)} = "
            f"{total:g} s is not shorter than the run ({cfg.duration:g} s): it would deliver nothing"
        )


def unused_parts(cfg: ExperimentConfig) -> list[str]:
    """Parts of a valid config that the run will not use, each a sentence naming it and why: an
    ``[occluder]`` (it hides points from cameras) when no camera is in ``[[sensors]]``."""
    if cfg.has_cameras or cfg.occluder is None:
        return []
    return [f"[occluder] moves, but hides nothing any controller measures: [[sensors]] "
            f"{', '.join(repr(s.name) for s in cfg.sensors)} has no camera"]


def schedule(cfg: ExperimentConfig, sensors_of: Sequence[SensorConfig] | None = None) -> Schedule:
    """The run's :class:`~visionsync.schedule.Schedule` (every rate checked on the physics grid):
    each ``[[sensors]]`` entry's ticks as its kind declares them
    (:meth:`~visionsync.config.kinds.SensorKind.ticks`: its key ``sensors[NAME]``, and a camera's
    exposure's sub-frames ``sensors[NAME]#k``); ``sensors_of`` in place of ``cfg.sensors`` (e.g.
    a camera that only watches a run)."""
    t = cfg.timing
    sensors: dict[str, tuple[float, float]] = {}
    for s in (cfg.sensors if sensors_of is None else sensors_of):
        sensors.update(kind_of(s).ticks(s, t.control_dt))
    return Schedule.build(t.physics_dt, t.control_dt, sensors)


def _validate_sensors(cfg: ExperimentConfig) -> None:
    """The list itself: a sensor at least, unique names, one joint sensor at most, each kind's own
    checks of its entries, ``base_bias`` only where there is a bias to estimate."""
    if not cfg.sensors:
        raise ConfigError(f"sensors: at least one sensor is needed (kinds: {', '.join(sensor_kinds())})")
    names = [s.name for s in cfg.sensors]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"sensors: duplicate name {dup[0]!r}; every entry needs its own name, got "
                          f"{', '.join(names)}")
    joint = entries_measuring(cfg.sensors, "joint")
    if len(joint) > 1:
        raise ConfigError(f"sensors: one joint sensor (encoder or ideal) at most, got "
                          f"{', '.join(f'{s.name!r} ({s.kind})' for s in joint)}")
    for kind in sensor_kinds().values():
        kind.validate([s for s in cfg.sensors if s.kind == kind.name], cfg)
    if cfg.estimator.base_bias and not {"joint", "points"} <= cfg.measures:
        raise ConfigError("estimator.base_bias estimates the bias between the encoders' kinematics and the "
                          "cameras: [[sensors]] needs an encoder and a camera")


#: What an estimator that needs a measurement the sensors do not give is told, by measurement.
_NEEDS = {"points": "filters camera points; [[sensors]] has no camera nor any other sensor of points",
          "joint": "passes joint measurements through; [[sensors]] has no joint sensor"}


def _validate_estimator(cfg: ExperimentConfig) -> None:
    """The estimator takes what the sensors measure and needs nothing they do not; its own checks."""
    est = cfg.estimator
    validate_outliers(est)
    kind = estimator_kind(est.kind)
    have = cfg.measures
    listed = (f"estimators and what each accepts: {estimator_kinds_line()}; sensors and "
              f"what each measures: {sensor_kinds_line()}")
    missing = sorted(kind.needs - have)
    if missing:
        raise ConfigError(f"estimator.kind {est.kind!r} {_NEEDS[missing[0]]} (use 'passthrough', or add a "
                          f"[[sensors]] entry of kind 'camera'); {listed}")
    refused = sorted(have - kind.accepts)
    if refused:
        kinds = estimator_kinds()
        takers = [n for n, k in kinds.items() if have <= k.accepts]
        what = " and ".join(f"{', '.join(repr(s.name) for s in entries_measuring(cfg.sensors, m))} ({m})"
                            for m in refused)
        raise ConfigError(f"[[sensors]] {what} needs estimator.kind {' or '.join(map(repr, takers))}, got "
                          f"{est.kind!r}; {listed}")
    if est.base_bias and not kind.bias:
        valid = [n for n, k in estimator_kinds().items() if k.bias]
        raise ConfigError(f"estimator.base_bias needs estimator.kind {' or '.join(map(repr, valid))}, got "
                          f"{est.kind!r}")
    kind.validate(cfg)


def check_spd(value: Gain, n: int, name: str) -> None:

    a = np.asarray(value, dtype=float)
    if a.shape == (n,):
        a = np.diag(a)
    if a.shape != (n, n):
        raise ConfigError(f"{name} must have {n} entries (a diagonal) or be {n}x{n}, got shape {a.shape}")
    if not np.allclose(a, a.T):
        raise ConfigError(f"{name} must be symmetric")
    if not np.linalg.eigvalsh(a).min() > 0:
        raise ConfigError(f"{name} must be positive definite, got {a.tolist()}")


def _validate_arm(arm: ArmConfig, cfg: ExperimentConfig) -> None:
    where = f"arms[{arm.name}]"
    tr = arm.trajectory
    space = cfg.controller.space
    if len(arm.q0_offset_deg) != 2 or len(arm.q_dot0) != 2:
        raise ConfigError(f"{where}: q0_offset_deg and q_dot0 must have 2 entries")
    if tr.kind == "sinusoid":
        if len(tr.amplitude) != 2:
            raise ConfigError(f"{where}.trajectory: sinusoid needs amplitude = [a1, a2]")
        if tr.offset and len(tr.offset) != 2:
            raise ConfigError(f"{where}.trajectory: offset must have 2 entries")
    elif tr.kind == "cubic":
        if len(tr.start) != 2 or len(tr.end) != 2:
            raise ConfigError(f"{where}.trajectory: cubic needs start = [x, y] and end = [x, y]")
        if not tr.t_f > 0:
            raise ConfigError(f"{where}.trajectory.t_f must be > 0, got {tr.t_f}")
    else:  # grasp
        if space != "task":
            raise ConfigError(f"{where}.trajectory: 'grasp' needs controller.space = 'task'")
        if cfg.object is None:
            raise ConfigError(f"{where}.trajectory: 'grasp' needs an [object] table")
        if len(tr.grasp) != 2:
            raise ConfigError(
                f"{where}.trajectory: grasp needs grasp = [dx, dy] (offset from the object centre)"
            )



def _is_path(text: str) -> bool:
    return text.endswith(".xml") or text.endswith((".yaml", ".yml")) or "/" in text


def anchor_paths(data: Any, root: Path) -> Any:
    """``data`` (a config's TOML mapping) with its relative file paths made absolute under ``root``:
    ``scene`` when it is a path (ends in ``.xml`` or has a ``/``; a bare name is a shipped scene) and
    each camera's ``model`` when it is a calibration file's path (not auto, truth, pinhole,
    calibration)."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    scene = out.get("scene")
    if isinstance(scene, str) and _is_path(scene) and not Path(scene).is_absolute():
        out["scene"] = str(root / scene)
    for section in ("cameras", "sensors"):  # the old [[cameras]], the new [[sensors]]
        cams = out.get(section)
        if isinstance(cams, list):
            fixed = []
            for c in cams:
                m = c.get("model") if isinstance(c, dict) else None
                if (isinstance(m, str) and m and m not in CAMERA_MODEL_SOURCES and _is_path(m)
                        and not Path(m).is_absolute()):
                    c = {**c, "model": str(root / m)}
                fixed.append(c)
            out[section] = fixed
    return out


def loads_config(text: str, source: str = "<string>") -> ExperimentConfig:
    """Parse and validate an experiment config from TOML text."""
    return parse_toml(ExperimentConfig, text, source)


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate an experiment config file (TOML); its file paths read relative to its
    folder (:func:`anchor_paths`)."""
    return read_toml(ExperimentConfig, path, anchor_paths)



_ARRAY = re.compile(r"\[\n((?:\s+[^\[\]\n]+,\n)+)\s*\]")


def dumps_config(cfg: ExperimentConfig) -> str:
    """TOML text of a config; :func:`loads_config` reads it back to an equal config."""
    data = to_dict(cfg)
    data["sensors"] = [{"kind": e["kind"], **{k: v for k, v in e.items() if k != "kind"}}
                       for e in data["sensors"]]  # each entry's kind first
    text = tomli_w.dumps(data)
    # tomli_w writes one array entry per line; put short arrays of numbers on one line.
    while True:
        new = _ARRAY.sub(
            lambda m: "[" + ", ".join(v.strip().rstrip(",") for v in m.group(1).splitlines()) + "]", text
        )
        if new == text:
            return text
        text = new




register_upgrade(ExperimentConfig, upgrade_legacy)
