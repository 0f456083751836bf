"""What ``visionsync calibrate`` calibrates, and how (shared by the driver and the stage)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from visionsync.errors import ConfigError
from visionsync.inputs import CAMERA_BLUR_PX, CAMERA_MULTISAMPLE, MAX_BLUR_PX, MAX_MULTISAMPLE

if TYPE_CHECKING:  # OpenCV's modules: imported where a board is made, not by the command line
    from visionsync.calibration.charuco import CharucoSpec
    from visionsync.calibration.files import Format

__all__ = ["CalibrateConfig", "MAX_TILT_DEG", "MIN_VIEWS"]

#: Largest board tilt [deg]: beyond it the squares foreshorten by more than half and the
#: ChArUco corners are no longer found reliably.
MAX_TILT_DEG = 60.0
#: Fewest usable views accepted by default (8 views x 2 constraints >> the 9 unknowns).
MIN_VIEWS = 8


@dataclass(frozen=True)
class CalibrateConfig:
    """What to calibrate and how.

    Attributes:
        scene: scene name or MJCF path.
        camera: camera name in the scene.
        views: number of board views to render.
        width, height: image size [px].
        dist: lens distortion (k1, k2, p1, p2, k3) applied to every frame.
        multisample, blur: the camera's optics (:class:`~visionsync.config.CameraConfig`): offscreen
            samples per pixel and the lens's Gaussian PSF 1-sigma [px].
        seed: seed of the view planner.
        max_tilt_deg: largest board tilt [deg] (0: fronto-parallel views, a degenerate set).
        board: board layout.
        min_views: fewest usable views accepted.
        out: calibration file to write; ``None``: ``calibration/<scene>_<camera>.yaml``.
        fmt: file layout(s): ``"opencv"``, ``"ros"`` or ``"both"``.
        figure: write the coverage figure next to the file.
        write: write the file at all.
        force: replace existing files (without it, an existing calibration file is never
            overwritten: in a checkout the default path holds the shipped calibration).
        check_poses: workspace poses over which marker world positions are compared through the
            true and the calibrated model (0: skip).
    """

    scene: str
    camera: str
    views: int = 30
    width: int = 640
    height: int = 480
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    multisample: int = CAMERA_MULTISAMPLE
    blur: float = CAMERA_BLUR_PX
    seed: int = 0
    max_tilt_deg: float = 30.0
    board: CharucoSpec = field(default_factory=lambda: _default_board())
    min_views: int = MIN_VIEWS
    out: Path | None = None
    fmt: Format = "both"
    figure: bool = True
    write: bool = True
    check_poses: int = 20
    force: bool = False

    def __post_init__(self) -> None:
        if self.min_views < 1:
            raise ConfigError(f"min_views must be >= 1; got {self.min_views}")
        if self.views < self.min_views:
            raise ConfigError(f"views must be >= {self.min_views} (the fewest usable views a "
                              f"calibration accepts); got {self.views}")
        if self.width < 1 or self.height < 1:
            raise ConfigError(f"image size must be at least 1x1 px; got {self.width}x{self.height}")
        if not 0.0 <= self.max_tilt_deg <= MAX_TILT_DEG:
            raise ConfigError(f"max_tilt_deg must be in 0..{MAX_TILT_DEG:g} deg; got {self.max_tilt_deg}")
        if self.seed < 0:
            raise ConfigError(f"seed must be >= 0; got {self.seed}")
        if self.check_poses < 0:
            raise ConfigError(f"check_poses must be >= 0; got {self.check_poses}")
        if not all(math.isfinite(v) for v in self.dist):
            raise ConfigError(f"dist must be finite; got {list(self.dist)}")
        if not 0 <= self.multisample <= MAX_MULTISAMPLE:
            raise ConfigError(f"multisample must be 0..{MAX_MULTISAMPLE}; got {self.multisample}")
        if not 0.0 <= self.blur <= MAX_BLUR_PX:
            raise ConfigError(f"blur must be 0..{MAX_BLUR_PX:g} px; got {self.blur}")
        if len(self.dist) != 5:
            raise ConfigError(f"dist needs 5 coefficients k1,k2,p1,p2,k3; got {len(self.dist)}")
        if self.fmt not in ("opencv", "ros", "both"):
            raise ConfigError(f"unknown calibration format {self.fmt!r}; valid: opencv, ros, both")


def _default_board() -> CharucoSpec:
    from visionsync.calibration.charuco import CharucoSpec

    return CharucoSpec()
