"""Experiment configuration: frozen dataclasses loaded from TOML and validated at once.

Loading rejects unknown keys (naming the valid ones), wrong types, non-positive gains and rates
that do not divide, each with a one-line :class:`~visionsync.errors.ConfigError` that names the
offending key by its dotted path. Checks that need the scene (named elements, reachability of the
trajectories) run when the experiment is set up, still before any simulation step.

By concern: the generic reader (:mod:`~visionsync.config.reader`), the parts (timing, controller,
link, arms: :mod:`~visionsync.config.parts`), the ``[[sensors]]`` entries
(:mod:`~visionsync.config.sensors`), the ``[estimator]`` (:mod:`~visionsync.config.estimator`),
the whole experiment (:mod:`~visionsync.config.experiment`), the reader of old files
(:mod:`~visionsync.config.legacy`) and ``vision-check``'s own (:mod:`~visionsync.config.vision`).
"""

from visionsync.config.estimator import BASE_SURVEYS, DEFAULT_GATE, ROBUST_BY_KIND, EstimatorConfig
from visionsync.config.experiment import (
    ExperimentConfig,
    anchor_paths,
    dumps_config,
    load_config,
    loads_config,
    schedule,
    unused_parts,
)
from visionsync.config.legacy import (
    CAMERA_FEEDBACK,
    FEEDBACK_KINDS,
    LEGACY_SECTIONS,
    FeedbackConfig,
    config_feedback,
    feedback_of,
    legacy_sections,
    replace_config,
    sensors_from_feedback,
    upgrade_legacy,
)
from visionsync.config.parts import (
    AdaptationConfig,
    ArmConfig,
    ControllerConfig,
    CouplingConfig,
    LinkConfig,
    ObjectConfig,
    OccluderConfig,
    RobustConfig,
    TimingConfig,
    TrajectoryConfig,
)
from visionsync.config.reader import from_dict, parse_toml, read_toml, to_dict
from visionsync.config.sensors import (
    CAMERA_MODEL_SOURCES,
    SENSOR_KINDS,
    CameraConfig,
    EncoderConfig,
    IdealSensorConfig,
    JointSensorConfig,
    LoopCameraConfig,
    SensorConfig,
    subframe_offsets,
)
from visionsync.config.vision import VisionConfig, load_vision_config, loads_vision_config

__all__ = [
    "TimingConfig",
    "AdaptationConfig",
    "RobustConfig",
    "CouplingConfig",
    "ControllerConfig",
    "FeedbackConfig",
    "IdealSensorConfig",
    "EncoderConfig",
    "SensorConfig",
    "JointSensorConfig",
    "SENSOR_KINDS",
    "feedback_of",
    "config_feedback",
    "sensors_from_feedback",
    "replace_config",
    "upgrade_legacy",
    "legacy_sections",
    "LEGACY_SECTIONS",
    "EstimatorConfig",
    "DEFAULT_GATE",
    "BASE_SURVEYS",
    "ROBUST_BY_KIND",
    "LoopCameraConfig",
    "OccluderConfig",
    "FEEDBACK_KINDS",
    "CAMERA_FEEDBACK",
    "subframe_offsets",
    "TrajectoryConfig",
    "ObjectConfig",
    "ArmConfig",
    "LinkConfig",
    "ExperimentConfig",
    "load_config",
    "loads_config",
    "from_dict",
    "to_dict",
    "parse_toml",
    "read_toml",
    "dumps_config",
    "anchor_paths",
    "unused_parts",
    "schedule",
    "CAMERA_MODEL_SOURCES",
    "CameraConfig",
    "VisionConfig",
    "load_vision_config",
    "loads_vision_config",
]
