"""The reader of old config files: the ``[feedback]`` section and ``[[cameras]]`` (and
``estimator.sigma``), translated into ``[[sensors]]`` and ``estimator.base_bias`` with one
deprecation line per file, and the feedback mode a sensor list makes, for the callers that still
name one (sweeps' old dotted keys, ``--set feedback.kind=...``)."""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from visionsync.config.kinds import measured
from visionsync.config.reader import convert, from_dict, meta, to_dict
from visionsync.config.sensors import EncoderConfig, IdealSensorConfig, LoopCameraConfig, SensorConfig
from visionsync.errors import ConfigError

__all__ = ["FEEDBACK_KINDS", "CAMERA_FEEDBACK", "FeedbackConfig", "feedback_of", "config_feedback",
           "replace_config", "sensors_from_feedback",
           "LEGACY_SECTIONS", "upgrade_legacy", "legacy_sections", "sensor_entries"]

log = logging.getLogger("visionsync.config")


#: Feedback modes: what each controller measures of its arm (a sensor list and ``base_bias``).
FEEDBACK_KINDS = ("ideal", "encoder", "vision", "vision_only", "fused")
#: Modes whose ``[[sensors]]`` hold cameras.
CAMERA_FEEDBACK = ("vision", "vision_only", "fused")


@dataclass(frozen=True)
class FeedbackConfig:
    """What each controller measures of its own arm: the feedback mode, as the loop reads the
    ``[[sensors]]`` list (:func:`config_feedback`), and the table of the old ``[feedback]``
    section, which still loads (translated into ``[[sensors]]``, :func:`sensors_from_feedback`).

    * ``ideal`` — the true joint state (the reference);
    * ``encoder`` — quantized joint angles with a filtered difference for the rates; positions
      in the task frame come from the hand-measured base poses (``arms[].base_error``);
    * ``vision`` — the cameras give the end effectors' world positions (tracking and
      synchronization errors), the encoders the joint angles the model needs;
    * ``vision_only`` — the joint angles too come from the elbow and end-effector markers;
    * ``fused`` — encoder kinematics every tick (fast, biased by the hand-measured base pose)
      and the cameras (slow, late, unbiased) in one filter that also estimates the bias.

    In ``[[sensors]]``: ``ideal`` and ``encoder`` are that joint sensor alone, ``vision`` and
    ``fused`` an encoder and the cameras (``fused`` with ``estimator.base_bias``: the same sensors,
    another estimate), ``vision_only`` the cameras alone.

    The joint sensor of each arm (encoders, or the ideal one) samples every ``period`` s (0: the
    control period) from ``phase``; its measurements reach the estimator ``latency`` s later.
    """

    kind: Literal["ideal", "encoder", "vision", "vision_only", "fused"] = "ideal"
    counts_per_rev: int = field(default=1 << 19, metadata=meta("encoder counts", positive=True))
    velocity_cutoff_hz: float = field(default=200.0, metadata=meta("rate filter [Hz]", positive=True))
    period: float = field(default=0.0, metadata=meta("sampling period [s]; 0: control period", nonneg=True))
    phase: float = field(default=0.0, metadata=meta("time of the first sample [s]", nonneg=True))
    latency: float = field(default=0.0, metadata=meta("capture to arrival [s]", nonneg=True))



# ------------------------------------------------------------------ the sensor list
def feedback_of(sensors: tuple[SensorConfig, ...], base_bias: bool = False) -> FeedbackConfig:
    """The feedback mode a (valid) sensor list makes, with its joint sensor's options.

    ``ideal`` or ``encoder`` alone: that joint feedback; cameras (or any sensor of points) alone:
    ``vision_only``; an encoder and cameras: ``vision``, or ``fused`` with ``estimator.base_bias``.
    """
    joint = next((s for s in sensors if isinstance(s, (IdealSensorConfig, EncoderConfig))), None)
    points = "points" in measured(sensors)
    if joint is None:
        return FeedbackConfig(kind="vision_only")
    if isinstance(joint, IdealSensorConfig):
        return FeedbackConfig(kind="ideal", period=joint.period, phase=joint.phase, latency=joint.latency)
    kind: Literal["encoder", "vision", "fused"] = (
        ("fused" if base_bias else "vision") if points else "encoder")
    return FeedbackConfig(kind=kind, counts_per_rev=joint.counts_per_rev,
                          velocity_cutoff_hz=joint.velocity_cutoff_hz, period=joint.period,
                          phase=joint.phase, latency=joint.latency)


def sensors_from_feedback(fb: FeedbackConfig, cameras: tuple[LoopCameraConfig, ...] = ()
                          ) -> tuple[tuple[SensorConfig, ...], bool]:
    """The ``[[sensors]]`` list and ``estimator.base_bias`` of a feedback mode and its cameras (the
    translation of the old ``[feedback]`` and ``[[cameras]]`` sections; :func:`feedback_of`'s
    inverse). A joint mode drops the cameras: it never measured them.

    Raises:
        ConfigError: a camera mode without cameras.
    """
    joint: list[SensorConfig] = []
    if fb.kind == "ideal":
        joint = [IdealSensorConfig(period=fb.period, phase=fb.phase, latency=fb.latency)]
    elif fb.kind != "vision_only":
        joint = [EncoderConfig(counts_per_rev=fb.counts_per_rev, velocity_cutoff_hz=fb.velocity_cutoff_hz,
                               period=fb.period, phase=fb.phase, latency=fb.latency)]
    if fb.kind not in CAMERA_FEEDBACK:
        return tuple(joint), False
    if not cameras:
        raise ConfigError(f"feedback {fb.kind!r} needs at least one [[cameras]] table")
    return (*joint, *cameras), fb.kind == "fused"



def config_feedback(cfg: Any) -> FeedbackConfig:
    """The feedback mode an experiment config's sensor list and ``estimator.base_bias`` make
    (:func:`feedback_of`), as old files and old dotted keys name it."""
    return feedback_of(cfg.sensors, cfg.estimator.base_bias)


def replace_config(cfg: Any, *, feedback: FeedbackConfig | None = None,
                   cameras: tuple[LoopCameraConfig, ...] | None = None, **changes: Any) -> Any:
    """``dataclasses.replace`` of an experiment config that also takes the old form's feedback mode
    and cameras: ``feedback`` (a :class:`FeedbackConfig`) and ``cameras`` become the
    ``[[sensors]]`` list and ``estimator.base_bias`` (:func:`sensors_from_feedback`); the rest is
    replaced as it is."""
    if feedback is not None or cameras is not None:
        fb = config_feedback(cfg) if feedback is None else feedback
        sensors, bias = sensors_from_feedback(fb, cfg.cameras if cameras is None else tuple(cameras))
        estimator = changes.pop("estimator", cfg.estimator)
        changes.update(sensors=sensors, estimator=dataclasses.replace(estimator, base_bias=bias))
    return dataclasses.replace(cfg, **changes)


#: The old sensor sections, translated when a config is read.
LEGACY_SECTIONS = ("feedback", "cameras")


@functools.cache
def _warn_legacy(source: str, sections: tuple[str, ...], dropped: str) -> None:
    log.warning("%s: %s %s the old form, read as [[sensors]] (the feedback mode's joint sensor and its "
                "cameras; 'fused' is estimator.base_bias = true)%s; `visionsync presets show` prints the new "
                "form", source, " and ".join(f"[[{k}]]" if k == "cameras" else f"[{k}]" for k in sections),
                "is" if len(sections) == 1 else "are", dropped)


@functools.cache
def _warn_sigma(source: str, sigma: float, R: Any) -> None:
    log.warning("%s: estimator.sigma = %g is the old form, read as estimator.R = %r (the camera's "
                "measurement noise: 'auto', 'measured', 'pipeline' or a 1-σ [m])", source, sigma, R)


def _upgrade_sigma(data: dict[str, Any], source: str | None) -> dict[str, Any]:
    """``estimator.sigma`` (old): a number > 0 is ``estimator.R``, 0 (each measurement's own expected
    error) is ``R = "pipeline"``, what it meant."""
    est = data.get("estimator")
    if not isinstance(est, dict) or "sigma" not in est:
        return data
    sigma = est["sigma"]
    if "R" in est:
        raise ConfigError("estimator.sigma (old) and estimator.R (new) in one config; keep estimator.R")
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not (
            math.isfinite(sigma) and sigma >= 0):
        raise ConfigError(f"estimator.sigma must be a number >= 0 [m] (0: each measurement's own), "
                          f"got {sigma!r}")
    R: Any = float(sigma) if sigma > 0 else "pipeline"
    if source is not None:
        _warn_sigma(source, float(sigma), R)
    return {**data, "estimator": {**{k: v for k, v in est.items() if k != "sigma"}, "R": R}}


def upgrade_legacy(data: dict[str, Any], source: str | None = None) -> dict[str, Any]:
    """A config mapping with its old ``[feedback]`` and ``[[cameras]]`` sections translated into
    ``[[sensors]]`` and ``estimator.base_bias`` (the same run bit for bit); the mapping itself when
    it has neither. ``source`` names the file in the one deprecation line logged per file (None:
    nothing logged, the mapping comes from code, e.g. a sweep's dotted keys).

    Raises:
        ConfigError: old and new sensor sections together; an old section that does not validate.
    """
    data = _upgrade_sigma(data, source)
    old = [k for k in LEGACY_SECTIONS if k in data]
    if not old:
        return data
    estimator = data.get("estimator")
    if "sensors" in data:
        raise ConfigError(
            f"{' and '.join(f'[[{k}]]' if k == 'cameras' else f'[{k}]' for k in old)} (old) and [[sensors]] "
            "(new) in one config: the old "
            "sections are read as [[sensors]]; keep the [[sensors]] list only")
    cams = data.get("cameras", [])
    cameras = convert(tuple[LoopCameraConfig, ...], cams, "cameras")
    fb = from_dict(FeedbackConfig, data.get("feedback", {}), "feedback")
    sensors, bias = sensors_from_feedback(fb, cameras)
    given = estimator.get("base_bias") if isinstance(estimator, dict) else None
    if given is not None and given is not bias:
        raise ConfigError(
            f"estimator.base_bias = {str(given).lower()} (new) contradicts [feedback] kind {fb.kind!r} "
            "(old): 'fused' is base_bias = true, the other modes false; keep the [[sensors]] form only")
    if source is not None:
        unread = [c.name for c in cameras if fb.kind not in CAMERA_FEEDBACK]
        dropped = (f"; [[cameras]] {', '.join(map(repr, unread))} left out: feedback {fb.kind!r} never "
                   "measured them" if unread else "")
        _warn_legacy(source, tuple(old), dropped)
    out = {k: v for k, v in data.items() if k not in LEGACY_SECTIONS}
    out["sensors"] = [to_dict(s) for s in sensors]
    if bias:
        out["estimator"] = {**(estimator if isinstance(estimator, dict) else {}), "base_bias": True}
    return out


def legacy_sections(data: dict[str, Any]) -> dict[str, Any]:
    """The old ``feedback`` and ``cameras`` sections of a config mapping in the new form (what
    sweeps and ``--set`` still name as ``feedback.kind``, ``cameras.0.rate``):
    :func:`upgrade_legacy`'s inverse on the sensor part."""
    sensors = data.get("sensors")
    entries = tuple(sensor_entries(sensors if sensors is not None else [to_dict(IdealSensorConfig())]))
    est = data.get("estimator") or {}
    fb = feedback_of(entries, bool(est.get("base_bias", False)))
    cameras = [to_dict(c) for c in entries if isinstance(c, LoopCameraConfig)]
    return {"feedback": to_dict(fb),
            "cameras": [{k: v for k, v in c.items() if k != "kind"} for c in cameras]}


def sensor_entries(items: Any) -> list[SensorConfig]:
    return list(convert(tuple[SensorConfig, ...], items, "sensors"))


