"""What ``visionsync calibrate`` calibrates, and how (shared by the driver and the stage)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from visionsync.calibration.charuco import CharucoSpec
from visionsync.calibration.files import Format
from visionsync.errors import ConfigError

__all__ = ["CalibrateConfig"]


@dataclass(frozen=True)
class CalibrateConfig:
    """What to calibrate and how.

    Attributes:
        scene: scene name or MJCF path.
        camera: camera name in the scene.
        views: number of board views to render.
        width, height: image size [px].
        dist: lens distortion (k1, k2, p1, p2, k3) applied to every frame.
        seed: seed of the view planner.
        max_tilt_deg: largest board tilt [deg] (0: fronto-parallel views, a degenerate set).
        board: board layout.
        min_views: fewest usable views accepted.
        out: calibration file to write; ``None``: ``calibration/<scene>_<camera>.yaml``.
        fmt: file layout(s): ``"opencv"``, ``"ros"`` or ``"both"``.
        figure: write the coverage figure next to the file.
        write: write the file at all.
        check_poses: workspace poses over which marker world positions are compared through the
            true and the calibrated model (0: skip).
    """

    scene: str
    camera: str
    views: int = 30
    width: int = 640
    height: int = 480
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    seed: int = 0
    max_tilt_deg: float = 30.0
    board: CharucoSpec = field(default_factory=CharucoSpec)
    min_views: int = 8
    out: Path | None = None
    fmt: Format = "both"
    figure: bool = True
    write: bool = True
    check_poses: int = 20

    def __post_init__(self) -> None:
        if self.views < 1:
            raise ConfigError(f"views must be positive; got {self.views}")
        if len(self.dist) != 5:
            raise ConfigError(f"dist needs 5 coefficients k1,k2,p1,p2,k3; got {len(self.dist)}")
        if self.fmt not in ("opencv", "ros", "both"):
            raise ConfigError(f"unknown calibration format {self.fmt!r}; valid: opencv, ros, both")
