"""What ``visionsync vision-check`` renders and scores (its own config file)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from visionsync.config.experiment import anchor_paths
from visionsync.config.reader import check_fields, meta, parse_toml, read_toml
from visionsync.config.sensors import CameraConfig
from visionsync.errors import ConfigError
from visionsync.inputs import MAX_POSES

__all__ = ["VisionConfig", "loads_vision_config", "load_vision_config"]


@dataclass(frozen=True)
class VisionConfig:
    """What ``visionsync vision-check`` renders and scores.

    Attributes:
        scene: scene name or MJCF path.
        cameras: the cameras used; empty: every camera of the scene with :class:`CameraConfig`'s
            defaults (640 x 480, no distortion, model ``"auto"``).
        poses: number of arm poses (half on the pot task, half random in view).
        seed: seed of the pose sampler.
        blobs: also run the colour-blob detector (a second render per camera).
    """

    scene: str = "pot_carry"
    cameras: tuple[CameraConfig, ...] = ()
    poses: int = field(default=60, metadata=meta("arm poses", positive=True, maximum=MAX_POSES))
    seed: int = field(default=0, metadata=meta("seed of the pose sampler, >= 0", nonneg=True))
    blobs: bool = True

    def __post_init__(self) -> None:
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ConfigError(f"cameras: names must be unique, got {names}")
        if self.poses < 1:
            raise ConfigError(f"poses must be > 0, got {self.poses}")
        check_fields(self)


def loads_vision_config(text: str, source: str = "<string>") -> VisionConfig:
    """Parse and validate a ``vision-check`` config from TOML text."""
    return parse_toml(VisionConfig, text, source)


def load_vision_config(path: str | Path) -> VisionConfig:
    """Read and validate a ``vision-check`` config file (TOML)."""
    return read_toml(VisionConfig, path, anchor_paths)

