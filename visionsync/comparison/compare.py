"""``visionsync compare``: one task under every feedback mode, with and without synchronization.

The same experiment (task, gains, seed) runs under each feedback mode of
:data:`~visionsync.config.FeedbackConfig` — ``ideal`` (the true state, the reference),
``encoder``, ``vision``, ``vision_only``, ``fused`` — once with the base config's cross coupling
(``sync``) and once with coupling ``none`` (``nosync``), so the table shows what synchronization
buys under each feedback (issue 8). Each camera mode runs once per estimator of ``estimators``
(default: the dynamics-model filter and, beside it, the kinematic point filter), one column each,
named ``MODE:ESTIMATOR`` (:class:`~visionsync.comparison.rows.Column`). The runs differ only in
what :func:`column_config` changes:

* the mode's ``[[sensors]]`` (``ideal`` or ``encoder`` alone, an encoder and the base's cameras,
  the cameras alone) and ``estimator.base_bias`` (``fused``), :func:`~visionsync.config.replace_config`;
* ``estimator.kind``: ``passthrough`` for joint feedback, the column's estimator (``dynamics`` or
  ``kalman``) for the camera modes (``vision_only`` with ``fallback = "hold"``: it has no encoders
  to fall back on; ``vision`` with ``velocity = "filter"`` under ``dynamics``, whose rates are its
  own);
* ``arms[].base_error``: kept for ``encoder`` and the camera modes (the hand-measured base pose
  the encoder and fused modes believe), zeroed for ``ideal``;
* ``controller.coupling.kind`` = ``none`` for ``nosync``.

A mode the base cannot run is skipped with its reason (:func:`skipped_modes`,
:func:`camera_loop_missing`): the camera modes need ``[[cameras]]`` and a wired camera loop. A run
that diverges is a row with its status and message; the comparison goes on.

What the runs show is written by :func:`write_compare` from their rows
(:mod:`~visionsync.comparison.rows`): the headline (:mod:`~visionsync.comparison.headline`),
the mode lines (:mod:`~visionsync.comparison.modes`), the tables
(:mod:`~visionsync.comparison.report`), the page (:mod:`~visionsync.comparison.report_html`), the
figures (:mod:`visionsync.comparison.figures`) and the videos
(:mod:`~visionsync.comparison.video`).
"""

from __future__ import annotations

import dataclasses as dc
import logging
import math
import os
import platform
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from visionsync.atomic import OutputTarget, atomic_dir, write_json, write_text
from visionsync.comparison.pool import (
    Done,
    Runner,
    RunOutcome,
    loop_summary,
    quiet_repeats,
    run_configs,
    run_with_video,
)
from visionsync.comparison.rows import MODES, POINT_MODES, PRESETS, Column, encoder_of
from visionsync.comparison.seeds import check_seeds, fold_facts, mean_metrics, seed_list
from visionsync.comparison.video import VideoPlan
from visionsync.config import (
    EncoderConfig,
    ExperimentConfig,
    IdealSensorConfig,
    LoopCameraConfig,
    SensorConfig,
    dumps_config,
    to_dict,
)
from visionsync.config.kinds import entries_measuring, estimator_kind
from visionsync.config.kinds import estimator_kinds as registered_estimators
from visionsync.environment import versions
from visionsync.errors import ConfigError, VisionSyncError
from visionsync.experiment.metrics import (
    WINDOW_NAMES,
    compute_metrics,
    integral_metrics,
    steady_start,
    velocity_estimate_error,
    window_metrics,
)
from visionsync.experiment.setup import build_experiment

__all__ = [
    "MODES",
    "RUNS",
    "ESTIMATORS",
    "columns",
    "check_column",
    "columns_from_toml",
    "COLUMN_KEYS",
    "column_config",
    "estimator_kinds",
    "check_estimators",
    "COMPARE_FILES",
    "RunOutcome",
    "CompareResult",
    "mode_config",
    "compare_plan",
    "compare_configs",
    "skipped_modes",
    "camera_loop_missing",
    "compare_metrics",
    "compare_document",
    "counterfactual_document",
    "run_configs",
    "run_compare",
    "check_transient",
    "transient_source",
    "with_pixel_noise",
    "seeded",
    "any_sync_finished",
    "Done",
]

log = logging.getLogger(__name__)


#: Runs of each mode: with the base's cross coupling, and without coupling.
RUNS = ("sync", "nosync")
#: The camera modes' estimators, in column order (``--estimators``): the dynamics-model filter, and
#: beside it the kinematic point filter.
ESTIMATORS = ("dynamics", "kalman")
#: What a compare folder holds (``--force`` replaces one that holds nothing else).
COMPARE_FILES = ("compare.json", "compare.md", "report.html", "figures", "configs", "videos", "video.mp4")
#: Where a run's metrics in ``compare.json`` come from, when the name differs (``summary.json``'s
#: names: the carried object of the case study is the pot).
_RENAMED = {"max_abs_pot_error_m": "max_abs_object_error_m", "rms_pot_error_m": "rms_object_error_m"}
#: Metrics of ``compare.json`` besides the per-arm ones, in table order (absent where they do not
#: apply: the internal force exists on coupled scenes only).
_GLOBAL = (
    "max_abs_sync_error_m", "rms_sync_error_m", "max_abs_pot_error_m", "rms_pot_error_m",
    "max_abs_internal_force_N", "grasp_held", "max_abs_grasp_distance_change_m",
    "chatter_tv_Nm_per_s", "chatter_hf_share_pct", "s_zero_crossings_per_s",
    "rms_velocity_estimate_error_m_per_s", "frames_lost",
)
#: Per-arm metrics (``{P}`` the arm, ``{u}`` m or deg by the controller's space).
_PER_ARM = (
    "rms_tracking_error_{P}_{u}", "max_abs_tracking_error_{P}_{u}", "chatter_tv_{P}_Nm_per_s",
    "chatter_hf_share_{P}_pct", "s_zero_crossings_{P}_per_s", "rms_velocity_estimate_error_{P}_m_per_s",
)
#: Metrics over the two windows (``{w}``: transient, steady; :func:`~visionsync.experiment.
#: metrics.window_metrics`), besides the per-arm ones below.
_GLOBAL_WINDOWED = (
    "max_abs_sync_error_{w}_m", "rms_sync_error_{w}_m", "max_abs_pot_error_{w}_m", "rms_pot_error_{w}_m",
    "max_abs_internal_force_{w}_N",
)
_PER_ARM_WINDOWED = (
    "rms_tracking_error_{P}_{w}_{u}", "max_abs_tracking_error_{P}_{w}_{u}", "peak_torque_{P}_{w}_Nm",
    "rms_torque_{P}_{w}_Nm",
)


# ------------------------------------------------------------------ configs
def check_column(col: Column, valid: Sequence[str] | None = None) -> Column:
    """A user's column (``MODE@SENSORS:ESTIMATOR``, or a ``[[columns]]`` entry of
    :func:`columns_from_toml`): a preset that reads points, named sensors, a known estimator.

    Raises:
        ConfigError: naming what a column must be, the valid presets and estimators listed.
    """
    valid = estimator_kinds() if valid is None else valid
    if not col.reads_points or not col.points or col.estimator not in valid:
        raise ConfigError(f"column {col.name!r} must be MODE@SENSOR[+SENSOR...]:ESTIMATOR with MODE one of "
                          f"{', '.join(POINT_MODES)}, SENSOR a sensor of points of the config's "
                          f"[[sensors]] and ESTIMATOR one of {', '.join(valid)} (e.g. vision@mocap:dynamics)")
    return col


#: The keys of a ``[[columns]]`` entry: the preset, the sensors of points it reads, the estimator.
COLUMN_KEYS = ("mode", "sensors", "estimator")


def columns_from_toml(text: str, source: str = "columns") -> tuple[str, ...]:
    """The user's columns of a TOML document's ``[[columns]]`` entries, as names (:class:`Column`)::

        [[columns]]
        mode = "fused"                 # a preset that reads points (vision, vision_only, fused)
        sensors = ["side", "top"]      # the config's sensors of points it reads, in order
        estimator = "dynamics"         # an estimator kind that takes points

    Raises:
        ConfigError: not TOML, a key besides ``columns`` or :data:`COLUMN_KEYS` (the valid ones
            listed) or one missing, a value of the wrong type, a sensor named twice or not a name,
            an entry that repeats another, or a column :func:`check_column` refuses.
    """
    import tomllib

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not TOML: {exc}") from None
    extra = sorted(set(doc) - {"columns"})
    entries = doc.get("columns")
    if extra or not isinstance(entries, list) or not entries:
        what = f"unknown key {extra[0]!r}" if extra else "no [[columns]] entry"
        raise ConfigError(f"{source}: {what}; it holds [[columns]] entries, each with the keys "
                          f"{', '.join(COLUMN_KEYS)}")
    names: list[str] = []
    for i, entry in enumerate(entries):
        name = _column_entry(entry, f"{source}: columns[{i}]").name
        if name in names:
            raise ConfigError(f"{source}: columns[{i}] repeats columns[{names.index(name)}] ({name})")
        names.append(name)
    return tuple(names)


def _column_entry(entry: Any, where: str) -> Column:
    """One ``[[columns]]`` entry as a column, each fault named."""
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a table with the keys {', '.join(COLUMN_KEYS)}")
    unknown = sorted(set(entry) - set(COLUMN_KEYS))
    missing = [k for k in COLUMN_KEYS if k not in entry]
    if unknown or missing:
        what = f"unknown key {unknown[0]!r}" if unknown else f"no key {missing[0]!r}"
        raise ConfigError(f"{where}: {what}; valid: {', '.join(COLUMN_KEYS)}")
    mode, sensors, est = (entry[k] for k in COLUMN_KEYS)
    for key, value in (("mode", mode), ("estimator", est)):
        if not isinstance(value, str):
            raise ConfigError(f"{where}.{key} must be a string, got {value!r}")
    if not isinstance(sensors, list) or not sensors:
        raise ConfigError(f"{where}.sensors must be a list of at least one of the config's sensors of "
                          f"points, got {sensors!r}")
    for n in sensors:
        if not isinstance(n, str) or not n or n != n.strip() or any(c in n for c in "+:,"):
            raise ConfigError(f"{where}.sensors: {n!r} is no sensor name (a name, without spaces at its "
                              "ends and without '+', ':' or ',')")
        if sensors.count(n) > 1:
            raise ConfigError(f"{where}.sensors names {n!r} twice")
    try:
        return check_column(Column(mode, est, tuple(sensors)))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def estimator_kinds() -> tuple[str, ...]:
    """The camera modes' estimator kinds: ``estimator.kind``'s values less ``passthrough`` (which
    passes joint feedback through and filters no camera point)."""
    return tuple(n for n, k in registered_estimators().items() if "points" in k.accepts)


def check_estimators(estimators: Iterable[str]) -> tuple[str, ...]:
    """``estimators`` checked: known camera estimators, none twice, at least one, and the user's
    columns among them (those with a ``:``, :func:`check_column`).

    Raises:
        ConfigError: with the valid ones listed.
    """
    out = tuple(estimators)
    valid = estimator_kinds()
    for spec in (e for e in out if ":" in e):  # a user's column of its own
        check_column(Column.parse(spec), valid)
    bad = [e for e in out if e not in valid and ":" not in e]
    if bad:
        raise ConfigError(f"unknown estimator {bad[0]!r}; valid: {', '.join(valid)}")
    if not out or len(set(out)) != len(out):
        got = ", ".join(out) or "none"
        raise ConfigError(f"estimators must be distinct names from {', '.join(valid)}, at least one; "
                          f"got {got}")
    return out


def mode_config(base: ExperimentConfig, mode: str, run: str, estimator: str = "kalman",
                points: Sequence[str] | None = None) -> ExperimentConfig:
    """``base`` under feedback ``mode``, with (``run = "sync"``) or without synchronization, a
    camera mode under ``estimator`` and, where ``points`` names them, the base's sensors of points
    of those names in the cameras' place (e.g. ``("mocap",)``; None: the base's cameras):
    :func:`column_config` of that column.

    Raises:
        ConfigError: an unknown mode (the valid ones listed), or what :func:`column_config` raises.
    """
    if not Column(mode).preset.points:
        return column_config(base, Column(mode), run)
    return column_config(base, Column(mode, estimator, tuple(points or ())), run)


def column_config(base: ExperimentConfig, col: Column, run: str) -> ExperimentConfig:
    """``base`` as column ``col`` runs it, with (``run = "sync"``) or without synchronization: the
    preset's joint sensor and the column's sensors of points (the base's cameras where it names
    none), its estimator (the pass-through for joint feedback), bias and bases.

    Raises:
        ConfigError: an unknown run (the valid ones listed), a name of ``col.points`` that is no
            sensor of points of the base, or a config the column cannot have (a camera mode
            without ``[[cameras]]``).
    """
    if run not in RUNS:
        raise ConfigError(f"unknown run {run!r}; valid: {', '.join(RUNS)}")
    preset = col.preset
    if preset.points:
        if col.estimator is None:
            raise ConfigError(f"column {col.name!r} reads points: it needs an estimator ({col.mode}:KIND)")
        kind = check_estimators([col.estimator])[0]
        estimator_cfg = dc.replace(base.estimator, kind=kind)
        if preset.joint is None:  # no encoders to fall back on
            estimator_cfg = dc.replace(estimator_cfg, fallback="hold")
        if not estimator_kind(kind).encoder_velocity:  # a filter that gives its own rates
            estimator_cfg = dc.replace(estimator_cfg, velocity="filter")
    else:
        estimator_cfg = dc.replace(base.estimator, kind="passthrough")
    arms = base.arms
    if preset.exact_bases:
        arms = tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in base.arms)
    controller = base.controller
    if run == "nosync":
        controller = dc.replace(controller, coupling=dc.replace(controller.coupling, kind="none"))
    seen: tuple[SensorConfig, ...] = base.cameras
    if col.points and preset.points:
        seen = tuple(_sensors_of_points(base, col))
    if preset.points and not seen:
        raise ConfigError(f"feedback {col.mode!r} needs at least one [[cameras]] table")
    joint = () if preset.joint is None else (_joint_sensor(base, preset.joint),)
    sensors = (*joint, *seen) if preset.points else joint
    name = f"{base.name}_{col.name.replace(':', '_').replace('@', '_').replace('+', '_')}_{run}"
    return dc.replace(base, name=name, sensors=sensors,
                      estimator=dc.replace(estimator_cfg, base_bias=preset.bias), controller=controller,
                      arms=arms)


def _sensors_of_points(base: ExperimentConfig, col: Column) -> list[SensorConfig]:
    """The base's sensors of points a user's column names, in its order.

    Raises:
        ConfigError: a name that is no sensor of points of the base (those it has listed).
    """
    have = {s.name: s for s in entries_measuring(base.sensors, "points")}
    missing = [n for n in col.points if n not in have]
    if missing:
        raise ConfigError(f"column {col.name.partition(':')[0]}: {missing[0]!r} is no sensor of points of "
                          f"[[sensors]] (those of the config: {', '.join(have) or 'none'})")
    return [have[n] for n in col.points]


def _joint_sensor(base: ExperimentConfig, kind: str) -> SensorConfig:
    """A joint sensor of ``kind`` on the timing of the base's joint sensor (its encoder's counts and
    rate filter where it has one; the defaults elsewhere)."""
    j = base.joint_sensor or IdealSensorConfig()
    if kind == "ideal":
        return IdealSensorConfig(period=j.period, phase=j.phase, latency=j.latency)
    enc = encoder_of(base)
    return EncoderConfig(counts_per_rev=enc.counts_per_rev, velocity_cutoff_hz=enc.velocity_cutoff_hz,
                         period=j.period, phase=j.phase, latency=j.latency)


def _check_base(base: ExperimentConfig) -> None:
    """A comparison of synchronization needs two arms and the cross coupling to switch off."""
    missing = []
    if len(base.arms) != 2:
        names = ", ".join(a.name for a in base.arms)
        missing.append(f"two arms (it has {len(base.arms)}: {names})")
    if base.controller.coupling.kind != "cross":
        missing.append(f"controller.coupling kind 'cross' (it has {base.controller.coupling.kind!r})")
    if missing:
        raise ConfigError(f"compare runs each mode with and without synchronization: config "
                          f"{base.name!r} needs {' and '.join(missing)}")


def columns(estimators: Iterable[str] = ESTIMATORS) -> list[Column]:
    """The comparison's columns in table order: each joint mode, each camera mode per estimator
    kind of ``estimators``, then the user's own columns it holds (``MODE@SENSORS:ESTIMATOR``)."""
    ests = check_estimators(estimators)
    kinds = tuple(e for e in ests if ":" not in e)
    preset = [Column(m, e) if p.points else Column(m) for m, p in PRESETS.items()
              for e in (kinds if p.points else ("",))]
    return preset + [Column.parse(e) for e in ests if ":" in e]


def skipped_modes(base: ExperimentConfig, estimators: Iterable[str] = ESTIMATORS) -> dict[str, str]:
    """Columns the config cannot run, with the reason (from the config alone)."""
    if base.cameras:
        return {}
    return {c.name: "the config's [[sensors]] has no camera; the camera modes need one (see the preset "
                    "pot_carry_vision)" for c in columns(estimators) if c.preset.points and not c.points}


def compare_plan(base: ExperimentConfig, estimators: Iterable[str] = ESTIMATORS
                 ) -> tuple[dict[tuple[str, str], ExperimentConfig], dict[str, str]]:
    """The configs of the comparison by (column, run), and the columns skipped with their reasons
    (from the configs alone: :func:`skipped_modes`, or a camera mode whose config does not
    validate, e.g. a camera rate off the physics grid).

    Raises:
        ConfigError: ``base`` is not a two-arm config with cross coupling, a user's column names a
            sensor the base has not, or a joint-feedback mode's config does not validate.
    """
    _check_base(base)
    for col in columns(estimators):  # a user's column names sensors of the base: bad input if not
        _sensors_of_points(base, col)
    skipped = skipped_modes(base, estimators)
    configs: dict[tuple[str, str], ExperimentConfig] = {}
    for col in columns(estimators):
        if col.name in skipped:
            continue
        try:
            pair = {(col.name, r): column_config(base, col, r) for r in RUNS}
        except ConfigError as exc:
            if not col.preset.points:
                raise
            skipped[col.name] = f"feedback {col.mode!r} cannot run this config: {exc}"
            continue
        configs.update(pair)
    return configs, skipped


def compare_configs(base: ExperimentConfig, estimators: Iterable[str] = ESTIMATORS
                    ) -> dict[tuple[str, str], ExperimentConfig]:
    """The configs of the comparison by (column, run); skipped columns left out
    (:func:`compare_plan`)."""
    return compare_plan(base, estimators)[0]


def camera_loop_missing(cfg: ExperimentConfig) -> str | None:
    """Why a camera-mode config cannot run yet (None: it can).

    Builds the experiment (every check of :func:`~visionsync.experiment.setup.build_experiment`)
    and looks for a camera on its schedule: until the camera loop is wired, a camera mode builds
    with joint sensors only, and its run would silently measure with encoders.
    """
    try:
        exp = build_experiment(cfg)
    except NotImplementedError as exc:
        return f"the camera loop is not wired yet: {exc}"
    except ImportError as exc:  # a part of the loop this checkout does not have yet
        if not (exc.name or "").startswith("visionsync"):
            raise
        return f"the camera loop is not wired yet: {exc}"
    try:
        keys = {c.key for c in entries_measuring(cfg.sensors, "points")}
        if not any(s.key in keys for s in exp.sensors):
            return ("the camera loop is not wired yet: the experiment builds none of its sensors of points "
                    "(the run would measure with encoders)")
        return None
    finally:
        close = getattr(exp, "close", None)
        if callable(close):
            close()


def _plan(base: ExperimentConfig, estimators: Iterable[str] = ESTIMATORS
          ) -> tuple[dict[tuple[str, str], ExperimentConfig], dict[str, str]]:
    """Configs that will run and the columns skipped; every run's experiment checked first.

    The joint-feedback modes must build (their errors are the user's input: raised); a camera
    column that cannot build, or builds without its cameras, is skipped with the reason.
    """
    configs, skipped = compare_plan(base, estimators)
    with quiet_repeats():
        _check_builds(configs, skipped, estimators)
    for col, why in skipped.items():
        log.warning("compare: %s skipped: %s", col, why)
    return configs, skipped


def _check_builds(configs: dict[tuple[str, str], ExperimentConfig], skipped: dict[str, str],
                  estimators: Iterable[str]) -> None:
    """Build each column's sync experiment; a camera column that cannot, skipped (in place)."""
    for col in columns(estimators):
        if col.name in skipped:
            continue
        cfg = configs[(col.name, "sync")]
        if not col.preset.points:
            build_experiment(cfg)
            continue
        try:
            why = camera_loop_missing(cfg)
        except VisionSyncError as exc:
            why = f"feedback {col.mode!r} cannot run this config: {exc}"
        if why is not None:
            skipped[col.name] = why
            for r in RUNS:
                del configs[(col.name, r)]


# ------------------------------------------------------------------ metrics and the document
def _arms(cfg: ExperimentConfig) -> list[str]:
    return [a.name for a in cfg.arms]


def metric_names(cfg: ExperimentConfig) -> list[str]:
    """Names a run's entry of ``compare.json`` may hold, in table order."""
    unit = "deg" if cfg.controller.space == "joint" else "m"
    iu = "rad" if cfg.controller.space == "joint" else "m"
    arms = _arms(cfg)
    per_arm = [n.format(P=P, u=unit) for n in _PER_ARM for P in arms]
    windowed = [n.format(P=P, w=w, u=unit) for n in _PER_ARM_WINDOWED for P in arms for w in WINDOW_NAMES]
    integral = [f"{k}_beta_eps_int_{P}_{iu}" for k in ("max", "final") for P in arms]
    integral += [f"final_beta_eps_int_{P}_{axis}_{iu}" for P in arms for axis in "xy"]
    pair = [n.format(w=w) for n in _GLOBAL_WINDOWED for w in WINDOW_NAMES]
    return per_arm + list(_GLOBAL) + pair + ["final_beta_eps_int_m"] + windowed + integral


def _source(name: str) -> str:
    """The name of ``metrics.py`` a ``compare.json`` metric comes from (the pot is the object)."""
    return _RENAMED.get(name, name.replace("_pot_error_", "_object_error_"))


def compare_metrics(outcome: RunOutcome, transient_s: float | None = None) -> dict[str, float]:
    """The metrics of one run for ``compare.json`` (SI units in the names; see
    :mod:`visionsync.experiment.metrics`), with the windowed ones where ``transient_s`` (the start
    of the steady part [s]) is given. Empty when the run recorded nothing."""
    res = outcome.result
    if res is None:
        return {}
    names = _arms(res.config)
    spaces = {n: res.config.controller.space for n in names}
    m = compute_metrics(res.arrays, names, spaces, res.info, outcome.status)
    if transient_s is not None and res.arrays["t"].size:
        m.update(window_metrics(res.arrays, names, spaces, transient_s))
    beta = {n: res.config.controller.coupling.beta for n in names}
    integral = integral_metrics(res.arrays, names, beta, spaces)
    m.update(integral)
    finals = [v for k, v in integral.items() if k.startswith("final_") and not k.endswith(("_x_m", "_y_m"))]
    if finals:  # the worse arm's, for the key table
        m["final_beta_eps_int_m"] = max(finals)
    out = {}
    for name in metric_names(res.config):
        src = _source(name)
        if src in m:
            out[name] = m[src]
    return out


def run_facts(outcome: RunOutcome) -> dict[str, Any]:
    """What ``compare.json`` keeps of a run besides its metrics: status, message, wall time, the
    stop's record (:class:`~visionsync.experiment.stops.Stop` as a mapping, where it stopped),
    the time it reached (``t_end`` [s]), its lost camera points (:class:`~visionsync.estimation.
    arm.LostPoint` as mappings, with the arm) and the error of each arm's believed base pose
    against the true one (``base_error``: [x mm, y mm, heading deg], task frame)."""
    facts: dict[str, Any] = {"status": outcome.status, "message": outcome.message,
                             "wall_s": round(outcome.wall_s, 3)}
    if outcome.stop is not None:
        facts["stop"] = outcome.stop.to_dict()
    res = outcome.result
    if res is None:
        return facts
    t = res.arrays["t"]
    facts["t_end"] = float(t[-1]) if t.size else 0.0
    facts["lost_points"] = list(res.info.get("lost_points", []))
    errors = {}
    for P, arm in res.info.get("arms", {}).items():
        true, believed = arm.get("base_in_task"), arm.get("believed_base_in_task")
        if true is not None and believed is not None:
            errors[P] = [round(1e3 * (believed[0] - true[0]), 6), round(1e3 * (believed[1] - true[1]), 6),
                         round(math.degrees(believed[2] - true[2]), 6)]
    facts["base_error"] = errors
    return facts


def _by_seed(outcomes: Mapping[tuple[Any, ...], RunOutcome], seed: int
             ) -> dict[tuple[str, str], list[tuple[int, RunOutcome]]]:
    """Outcomes keyed (column, run[, seed]) as (column, run) → [(seed, outcome)] in seed order."""
    out: dict[tuple[str, str], list[tuple[int, RunOutcome]]] = {}
    for key, o in outcomes.items():
        s = key[2] if len(key) > 2 else seed
        out.setdefault((key[0], key[1]), []).append((s, o))
    return {k: sorted(v, key=lambda x: x[0]) for k, v in out.items()}


def _entry(runs: Sequence[tuple[int, RunOutcome]], transient_s: float | None
           ) -> tuple[dict[str, float], list[dict[str, float]], dict[str, Any]]:
    """(mean metrics, each seed's metrics, folded facts) of one run over its seeds."""
    per_seed = [compare_metrics(o, transient_s) for _, o in runs]
    facts = fold_facts([run_facts(o) for _, o in runs], [s for s, _ in runs])
    return mean_metrics(per_seed), per_seed, facts


def compare_document(base: ExperimentConfig, outcomes: Mapping[tuple[Any, ...], RunOutcome],
                     skipped: dict[str, str], provenance: dict[str, Any] | None = None,
                     transient_s: float | None = None) -> dict[str, Any]:
    """The ``compare.json`` mapping::

        {"modes": {COLUMN: {"sync": {METRIC: mean over the seeds}, "nosync": {...}}},
         "per_seed": {COLUMN: {"sync": [{METRIC: value} per seed], ...}},
         "seeds": [the seeds, in order],
         "windows": {"transient_s": the start of the steady part [s]},
         "config": the base config (TOML keys),
         "skipped": {COLUMN: reason},
         "status": {COLUMN: {"sync": run_facts(...) over the seeds (seeds.fold_facts)}},
         "versions": what the results came from (:func:`visionsync.environment.versions`),
         "provenance": {"command", "date", "wall_s", "estimators", ...} (as given)}

    ``outcomes`` are keyed (COLUMN, RUN) or (COLUMN, RUN, SEED); ``COLUMN`` is a feedback mode, or
    ``MODE:ESTIMATOR`` for a camera mode (:class:`~visionsync.comparison.rows.Column`).
    """
    modes: dict[str, dict[str, dict[str, float]]] = {}
    per_seed: dict[str, dict[str, list[dict[str, float]]]] = {}
    status: dict[str, dict[str, dict[str, Any]]] = {}
    grouped = _by_seed(outcomes, base.seed)
    order = list(dict.fromkeys([c for c, _ in grouped]))
    for mode in order:
        for run in RUNS:
            if (mode, run) not in grouped:
                continue
            mean, each, facts = _entry(grouped[(mode, run)], transient_s)
            modes.setdefault(mode, {})[run] = mean
            per_seed.setdefault(mode, {})[run] = each
            status.setdefault(mode, {})[run] = facts
    seeds = sorted({s for runs in grouped.values() for s, _ in runs}) or [base.seed]
    return {"modes": modes, "per_seed": per_seed, "seeds": seeds,
            "windows": {"transient_s": transient_s}, "config": to_dict(base), "skipped": dict(skipped),
            "status": status, "versions": versions(), "provenance": dict(provenance or {})}


def counterfactual_document(outcomes: Mapping[tuple[Any, ...], RunOutcome], seed: int,
                            transient_s: float | None) -> dict[str, Any]:
    """``compare.json``'s ``counterfactuals``: {COLUMN: {VARIANT: {RUN: {"status", "metrics",
    "per_seed"}}}} of the runs keyed (COLUMN, RUN, VARIANT, SEED)."""
    out: dict[str, Any] = {}
    groups: dict[tuple[str, str, str], list[tuple[int, RunOutcome]]] = {}
    for (col, run, variant, s), o in outcomes.items():
        groups.setdefault((col, run, variant), []).append((s, o))
    for (col, run, variant), runs in groups.items():
        mean, each, facts = _entry(sorted(runs, key=lambda x: x[0]), transient_s)
        out.setdefault(col, {}).setdefault(variant, {})[run] = {"status": facts, "metrics": mean,
                                                               "per_seed": each}
    return out


def figure_series(outcome: RunOutcome) -> dict[str, NDArray[np.float64]]:
    """The arrays the comparison figures draw: the run's, plus ``P/x_dot_error`` (ẋ̂ − ẋ [m/s]),
    ``P/x_est_error`` (x̂ − x in the arm's believed base frame [m], where the estimator gave x̂),
    ``P/theta_true`` (the arm's own Θ, shape (p,)) and ``P/beta_eps_int`` (β ∫ε, (N, 2))."""
    res = outcome.result
    if res is None or res.arrays["t"].size < 2:
        return {}
    arrays = dict(res.arrays)
    beta = np.asarray(res.config.controller.coupling.beta, dtype=float)
    b = np.diag(beta) if beta.size == 2 else beta.reshape(2, 2)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run's last samples
        for P in _arms(res.config):
            arm = res.info["arms"][P]
            params = arm["params"]
            arrays[f"{P}/x_dot_error"] = velocity_estimate_error(arrays, P, float(params["l1"]),
                                                                 float(params["l2"]))
            arrays[f"{P}/theta_true"] = np.asarray(arm["theta_true"], dtype=float)
            x_est = arrays.get(f"{P}/x_est")
            if x_est is not None and np.isfinite(x_est).any():
                arrays[f"{P}/x_est_error"] = x_est - _in_believed_frame(arrays[f"{P}/x_task"], arm)
            if f"{P}/eps_int" in arrays and res.config.controller.coupling.kind == "cross":
                arrays[f"{P}/beta_eps_int"] = arrays[f"{P}/eps_int"] @ b.T
    return arrays


def _in_believed_frame(x_task: NDArray[np.float64], arm: dict[str, Any]) -> NDArray[np.float64]:
    """Task-frame points in the base frame an arm believes (where its estimator works)."""
    x0, y0, h = arm.get("believed_base_in_task", arm["base_in_task"])
    c, s = math.cos(h), math.sin(h)
    d = x_task - np.array([x0, y0])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=-1)


def all_ok(doc: dict[str, Any]) -> bool:
    """Whether every run of a ``compare.json`` finished (on every seed)."""
    return all(s["status"] == "ok" for runs in doc["status"].values() for s in runs.values())


def any_sync_finished(doc: dict[str, Any]) -> bool:
    """Whether a synchronized run of real feedback finished (on every seed): else nothing is ranked."""
    return any(runs.get("sync", {}).get("status") == "ok" for col, runs in doc["status"].items()
               if not Column.parse(col).preset.reference)


@dataclass
class CompareResult:
    """What :func:`run_compare` wrote.

    Attributes:
        path: the compare folder.
        document: the ``compare.json`` mapping.
        table: what the terminal shows: the headline, the key metrics (100 columns), the modes.
        videos: the videos' paths in the folder (``videos/COLUMN_RUN.mp4``), the default first.
        all_metrics: the table of every metric (``--all-metrics``).
    """

    path: Path
    document: dict[str, Any]
    table: str
    videos: list[Path] = field(default_factory=list)
    all_metrics: str = ""

    @property
    def video(self) -> Path | None:
        """The first video, or None."""
        return self.videos[0] if self.videos else None


def check_transient(base: ExperimentConfig, transient_s: float | None) -> float:
    """The start of the steady part [s]: ``transient_s`` as declared, or by default
    :func:`~visionsync.experiment.metrics.steady_start` of the gains (5 / λ_min(Λ)), or half the
    run where that is not shorter than the run (:func:`transient_source` says which).

    Raises:
        ConfigError: a declared ``transient_s`` that does not fall inside the run (0 < t < duration).
    """
    if transient_s is None:
        t = steady_start(base.controller.lam)
        return t if 0.0 < t < base.duration else 0.5 * base.duration
    t = float(transient_s)
    if not (math.isfinite(t) and 0.0 < t < base.duration):
        raise ConfigError(f"the steady part must start inside the run (0 < t < duration = "
                          f"{base.duration:g} s): --transient {t:g} s does not")
    return t


def transient_source(base: ExperimentConfig, transient_s: float | None) -> str:
    """Where the start of the steady part came from, in words (the page's key)."""
    if transient_s is not None:
        return "declared (--transient)"
    t = steady_start(base.controller.lam)
    if 0.0 < t < base.duration:
        return "5 / λ_min(Λ), five time constants of the tracking loop"
    return f"half the run: 5 / λ_min(Λ) = {t:.3g} s is not shorter than the {base.duration:g} s run"


def with_pixel_noise(base: ExperimentConfig, sigma: float | None) -> ExperimentConfig:
    """``base`` with every loop camera's ``pixel_noise`` set to ``sigma`` [grey levels] (None: as it is)."""
    if sigma is None:
        return base
    if not (math.isfinite(sigma) and sigma >= 0):
        raise ConfigError(f"--pixel-noise {sigma:g}: expected a number >= 0 (grey levels)")
    return dc.replace(base, sensors=base.replace_entries(LoopCameraConfig, pixel_noise=float(sigma)))


def seeded(configs: Mapping[tuple[str, str], ExperimentConfig], seeds: Sequence[int]
           ) -> dict[tuple[str, str, int], ExperimentConfig]:
    """Every config of the comparison once per seed, keyed (column, run, seed)."""
    return {(c, r, s): dc.replace(cfg, seed=s) for s in seeds for (c, r), cfg in configs.items()}


def run_compare(
    base: ExperimentConfig,
    out: Path | OutputTarget,
    workers: int = 2,
    video: bool | str | Sequence[str] = False,
    video_camera: str | None = None,
    estimators: Iterable[str] = ESTIMATORS,
    command: Sequence[str] | None = None,
    seeds: int = 1,
    transient_s: float | None = None,
    on_done: Callable[[Done], None] | None = None,
) -> CompareResult:
    """Run the comparison of ``base`` and write it into the new folder ``out``.

    ``out`` is checked before any run starts, every run's experiment is built (checked) before
    the pool starts, and the folder is assembled under a temporary name and renamed into place
    when complete: ``compare.json``, ``compare.md``, ``report.html``, ``figures/*.png``,
    ``configs/<column>_<run>.toml`` (each run's resolved config, which ``visionsync run``
    accepts; ``:`` of a column written ``-``) and the videos, ``videos/<column>_<run>.mp4`` with
    a poster frame ``.png`` each. ``estimators``: the camera modes' estimators, one column each.
    Every run runs once per seed (``seeds`` of them from ``base.seed``); a joint-feedback run that
    stopped with a base error runs again with it removed (:mod:`~visionsync.comparison.
    causes`), to find its cause.

    Args:
        video: False: none; True: the best camera mode's sync run
            (:func:`~visionsync.comparison.rows.best_row`); ``"default"``: the same where a
            camera mode runs and a GL backend renders, else none (the page says why and how to make
            one); a list of ``MODE[:sync|nosync]`` (:func:`~visionsync.comparison.video.
            video_requests`). Filmed on the first seed.
        command: the command line, for the report's provenance.
        seeds: how many seeds (1 .. :data:`~visionsync.comparison.seeds.MAX_SEEDS`).
        transient_s: the start of the steady part [s] (None: 5 / λ_min(Λ), :func:`check_transient`).
        on_done: called as each run finishes (:class:`~visionsync.comparison.pool.Done`).

    Raises:
        ConfigError, SceneError, TrajectoryError: a config the comparison cannot run, an unknown
            estimator or video, seeds out of range, a steady part outside the run (before any run).
        OutputError: ``out`` cannot be written (before any run).
        RenderError: ``video`` and no GL backend or no such camera (before any run).
    """
    from visionsync.comparison.video import check_video_camera

    estimators = check_estimators(estimators)
    seed_values = seed_list(base.seed, check_seeds(seeds))
    transient = check_transient(base, transient_s)
    window_source = transient_source(base, transient_s)
    target = out if isinstance(out, OutputTarget) else OutputTarget(Path(out), "dir",
                                                                    owns=frozenset(COMPARE_FILES))
    target.check()
    configs, skipped = _plan(base, estimators)
    plan, why_no_video = _video_plan(video, base, configs, skipped, estimators)
    if plan is not None:
        video_camera = check_video_camera(base, video_camera)
    started = datetime.now(timezone.utc)
    t0 = time.perf_counter()
    with atomic_dir(target) as tmp:
        runners: dict[Any, Runner] = {
            (*key, base.seed): partial(run_with_video, path=tmp / "videos" / f"{video_stem(key)}.mp4",
                                       camera=video_camera, label=f"{key[0]} {key[1]}")
            for key in (plan.live(configs) if plan is not None else [])}
        outcomes = run_configs(seeded(configs, seed_values), workers=workers, runners=runners,
                               on_done=on_done)
        extra = _counterfactuals(base, configs, skipped, outcomes, seed_values, transient, workers, on_done)
        runs_s = time.perf_counter() - t0
        provenance = _provenance(command, started, runs_s, estimators, workers, outcomes | extra)
        provenance["no_video"] = why_no_video
        provenance["transient_from"] = window_source
        doc, table, every = write_compare(tmp, base, configs, skipped, outcomes, provenance, plan,
                                          video_camera, transient, extra)
    log.info("compare: %s; the report in %.1f s more, written to %s", loop_summary(outcomes | extra),
             time.perf_counter() - t0 - runs_s, target.path)
    videos = [target.path / "videos" / v["file"] for v in doc.get("videos", []) if v.get("file")]
    return CompareResult(target.path, doc, table, videos, every)


def _video_plan(video: bool | str | Sequence[str], base: ExperimentConfig,
                configs: dict[tuple[str, str], ExperimentConfig], skipped: dict[str, str],
                estimators: Sequence[str]) -> tuple[VideoPlan | None, str | None]:
    """The videos to make, and why there is none where the default asked for one. ``"default"``:
    the best camera mode's sync run where a camera mode runs and a GL backend renders, else none
    with the reason (asked for by name, the same is an error)."""
    from visionsync.comparison.video import check_video_camera, video_requests
    from visionsync.errors import RenderError

    if video != "default":
        return video_requests(video, configs, skipped, estimators), None
    if not any(Column.parse(c).preset.points for c, _ in configs):
        return None, "no camera mode runs"
    try:
        check_video_camera(base, None)
    except (RenderError, ConfigError) as exc:
        log.warning("compare: no video: %s", exc)
        return None, str(exc)
    return video_requests(True, configs, skipped, estimators), None


def _counterfactuals(base: ExperimentConfig, configs: dict[tuple[str, str], ExperimentConfig],
                     skipped: dict[str, str], outcomes: dict[Any, RunOutcome], seeds: Sequence[int],
                     transient: float, workers: int, on_done: Callable[[Done], None] | None
                     ) -> dict[Any, RunOutcome]:
    """The runs added to attribute the stops of ``outcomes`` (:func:`~visionsync.comparison.
    causes.counterfactual_plan`), every seed, keyed (column, run, variant, seed)."""
    from visionsync.comparison.causes import counterfactual_plan, variant_config
    from visionsync.comparison.rows import document_rows

    rows = document_rows(compare_document(base, outcomes, skipped, transient_s=transient), configs)
    wanted = {(c, r, v, s): variant_config(dc.replace(configs[(c, r)], seed=s), v)
              for c, r, v in counterfactual_plan(rows) for s in seeds}
    return run_configs(wanted, workers=workers, on_done=on_done) if wanted else {}


def host_cpu() -> str:
    """The host's processor model and core count (``/proc/cpuinfo`` where there is one)."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.partition(":")[2].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count() or '?'} logical cores"


def _provenance(command: Sequence[str] | None, started: datetime, runs_s: float, estimators: Sequence[str],
                workers: int, outcomes: Mapping[Any, RunOutcome]) -> dict[str, Any]:
    """``compare.json``'s ``provenance``: the command, when and how long, the host (its CPU, the
    5-minute load average at the end of the runs, the GL renderer), the loops the runs took."""
    gl = sorted({o.gl_renderer for o in outcomes.values() if o.gl_renderer})
    return {"command": list(command) if command is not None else None,
            "date": started.isoformat(timespec="seconds"), "runs_wall_s": round(runs_s, 3),
            "estimators": list(estimators), "workers": workers, "host_cpu": host_cpu(),
            "load_average": round(os.getloadavg()[1], 2),
            "gl_renderer": ", ".join(gl) if gl else None, "loops": loop_summary(outcomes)}


def write_compare(folder: Path, base: ExperimentConfig, configs: dict[tuple[str, str], ExperimentConfig],
                  skipped: dict[str, str], outcomes: Mapping[Any, RunOutcome],
                  provenance: dict[str, Any],
                  plan: VideoPlan | None = None, video_camera: str | None = None,
                  transient_s: float | None = None, extra: Mapping[Any, RunOutcome] | None = None
                  ) -> tuple[dict[str, Any], str, str]:
    """Write a comparison's files into ``folder`` from its runs (:func:`run_compare`'s second half):
    ``compare.json`` (with the headline), ``compare.md``, ``report.html``, ``configs/``, ``figures/``
    and, with a :class:`~visionsync.comparison.video.VideoPlan`, ``videos/``. Returns the
    ``compare.json`` mapping, the terminal's text and the table of every metric."""
    from visionsync.comparison.causes import variant_config
    from visionsync.comparison.headline import display_names, headline
    from visionsync.comparison.rank import claims
    from visionsync.comparison.report import all_metrics, markdown_report, text_report, text_table
    from visionsync.comparison.report_html import html_report
    from visionsync.comparison.rows import counterfactual_rows, document_rows
    from visionsync.comparison.video import write_videos

    doc = compare_document(base, outcomes, skipped, provenance, transient_s)
    doc["counterfactuals"] = counterfactual_document(extra or {}, base.seed, transient_s)
    rows, cf = document_rows(doc, configs), counterfactual_rows(doc, configs)
    doc["headline"] = headline(rows, skipped, cf, transient_s)
    doc["claims"] = [c.__dict__ for c in claims(rows, display_names(rows))]
    for (col, run), cfg in configs.items():
        write_text(folder / "configs" / f"{video_stem((col, run))}.toml", dumps_config(cfg))
    for r in cf:
        write_text(folder / "configs" / f"{video_stem(r.key)}_{r.variant}.toml",
                   dumps_config(variant_config(configs[r.key], r.variant)))
    first = {k[:2]: o for k, o in outcomes.items() if len(k) < 3 or k[2] == base.seed}
    if plan is not None:
        doc["videos"] = write_videos(folder / "videos", plan, first, rows, video_camera)
    figures, legend = _figures(folder / "figures", first, rows, base, transient_s)
    write_json(folder / "compare.json", doc)
    write_text(folder / "compare.md", markdown_report(doc, rows, base, cf))
    write_text(folder / "report.html", html_report(doc, rows, base, figures, folder, cf, legend))
    return (doc, text_report(doc, rows, base, cf),
            text_table(all_metrics(base, rows), rows, short=False))


def _figures(folder: Path, outcomes: Mapping[tuple[str, str], RunOutcome], rows: Sequence[Any],
             base: ExperimentConfig, transient_s: float | None
             ) -> tuple[dict[str, tuple[bytes, str, str, str]], list[tuple[str, str, str, float, float]]]:
    """The figures of the comparison (the first seed's runs), saved into ``folder``: by stem,
    (PNG, title, caption, alt text); and their one legend (:func:`~visionsync.plots.
    compare_figures.legend_entries`)."""
    from visionsync.comparison.alt import alt_text
    from visionsync.comparison.figures import FIGURES, compare_figures, legend_entries, save_figure_png
    from visionsync.comparison.headline import display_names
    from visionsync.comparison.report import ordered

    series = {k: figure_series(o) for k, o in outcomes.items()}
    stopped = {r.key: r.stopped_at for r in rows if not r.finished and r.stopped_at is not None}
    drawn = {k: s for k, s in series.items() if s}
    names = display_names(rows)
    out = {}
    for stem, fig in compare_figures(drawn, _arms(base), stopped, names, transient_s).items():
        title, caption = FIGURES[stem]
        out[stem] = (save_figure_png(fig, folder / f"{stem}.png"), title, caption,
                     alt_text(stem, rows, names, transient_s))
    keys = [r.key for r in ordered(rows) if r.key in drawn]
    return out, legend_entries(keys, names, stopped)


def video_stem(key: tuple[str, str]) -> str:
    """A run's file stem in the compare folder: ``COLUMN_RUN``, ``:`` of a column written ``-``."""
    return f"{key[0].replace(':', '-')}_{key[1]}"
