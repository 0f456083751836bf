"""The ``[[sensors]]`` entries' dataclasses: each arm's joint sensor (``ideal``, ``encoder``) and the
cameras (a scene camera as the vision pipeline renders it, :class:`CameraConfig`, and one in the
loop, :class:`LoopCameraConfig`), and what every entry has (:class:`SensorEntry`).

An entry is read as the dataclass of its ``kind`` (the registry of kinds,
:mod:`visionsync.config.kinds`): these three are the built-in kinds' (which the camera sensor,
``vision-check`` and the sweeps read too); a kind may bring its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Union

from visionsync.config.kinds import SensorEntry, sensor_kinds, sensor_kinds_line
from visionsync.config.reader import Vector, meta, register_tagged
from visionsync.errors import ConfigError
from visionsync.inputs import (
    CAMERA_BLUR_PX,
    CAMERA_MULTISAMPLE,
    MAX_BLUR_PX,
    MAX_IMAGE_SIDE,
    MAX_MULTISAMPLE,
    MAX_SUBFRAMES,
)

__all__ = ["SensorEntry", "IdealSensorConfig", "EncoderConfig", "CAMERA_MODEL_SOURCES", "CameraConfig",
           "LoopCameraConfig", "SensorConfig", "JointSensorConfig", "subframe_offsets", "sensor_kind_names",
           "Scheduled", "Framed"]


def sensor_kind_names() -> tuple[str, ...]:
    """The kinds a ``[[sensors]]`` entry may have, in order (the registry's)."""
    return tuple(sensor_kinds())


def _entry_classes() -> dict[str, type]:
    return {name: k.config for name, k in sensor_kinds().items()}


def _what_each_measures() -> str:
    return f"what each measures: {sensor_kinds_line()}"


def __getattr__(name: str) -> Any:
    if name == "SENSOR_KINDS":  # the registry's, once its plugins are found
        return sensor_kind_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class Scheduled:
    """What every ``[[sensors]]`` entry has: its name on the run's schedule."""

    name: str

    @property
    def key(self) -> str:
        """Its name on the run's schedule (and in the messages about its timing)."""
        return f"sensors[{self.name}]"


class Framed(Scheduled):
    """An entry that samples at a ``rate`` [Hz]: a camera, a motion-capture system."""

    rate: float

    @property
    def period(self) -> float:
        """Frame period [s]."""
        return 1.0 / self.rate


@dataclass(frozen=True)
class IdealSensorConfig(Scheduled):
    """``[[sensors]]`` kind ``ideal``: the true joint state of each arm (the reference).

    It samples every ``period`` s (0: the control period) from ``phase``; its measurements reach
    the estimator ``latency`` s later.
    """

    kind: Literal["ideal"] = "ideal"
    name: str = "ideal"
    period: float = field(default=0.0, metadata=meta("sampling period [s]; 0: control period", nonneg=True))
    phase: float = field(default=0.0, metadata=meta("time of the first sample [s]", nonneg=True))
    latency: float = field(default=0.0, metadata=meta("capture to arrival [s]", nonneg=True))


@dataclass(frozen=True)
class EncoderConfig(Scheduled):
    """``[[sensors]]`` kind ``encoder``: each arm's joint angles quantized to ``counts_per_rev``
    counts, the rates a filtered difference (first-order low-pass of ``velocity_cutoff_hz``).
    Positions in the task frame come from the hand-measured base poses (``arms[].base_error``).

    Timing as :class:`IdealSensorConfig`'s.
    """

    kind: Literal["encoder"] = "encoder"
    name: str = "encoder"
    period: float = field(default=0.0, metadata=meta("sampling period [s]; 0: control period", nonneg=True))
    phase: float = field(default=0.0, metadata=meta("time of the first sample [s]", nonneg=True))
    latency: float = field(default=0.0, metadata=meta("capture to arrival [s]", nonneg=True))
    counts_per_rev: int = field(default=1 << 19, metadata=meta("encoder counts", positive=True))
    velocity_cutoff_hz: float = field(default=200.0, metadata=meta("rate filter [Hz]", positive=True))



# ------------------------------------------------------------------ cameras
#: Where a camera model may come from (besides the path of a calibration file).
CAMERA_MODEL_SOURCES = ("auto", "truth", "pinhole", "calibration")




@dataclass(frozen=True)
class CameraConfig:
    """One scene camera as the vision pipeline renders and models it.

    The lens distortion travels with the camera: every frame of the camera is rendered through
    it (``DistortingRenderer``), and the ground-truth model carries the same coefficients.

    Attributes:
        name: camera name in the scene.
        width: image width [px].
        height: image height [px].
        shadows: render shadows (slow on a CPU).
        distortion: OpenCV lens distortion (k1, k2, p1, p2, k3) of the rendered frames, shape (5,),
            dimensionless; zeros for MuJoCo's ideal pinhole.
        model: where the pipeline's camera model comes from: ``"truth"`` (MuJoCo's camera with
            ``distortion``), ``"pinhole"`` (the same without the lens: an uncalibrated camera that
            ignores its distortion), ``"calibration"`` (``calibration/<scene>_<camera>.yaml``, which
            must exist), ``"auto"`` (that file when present, else truth) or the path of a
            calibration file.
        multisample: samples per pixel of the offscreen buffer (MuJoCo's ``offsamples``; 0: none).
            A machine-vision sensor has optics, not multisampling: 4 samples cost 2-4x the render
            and left the detector's error as it was (docs/camera_loop.md, "Rendering").
        blur: 1-sigma of the lens's Gaussian point-spread function [px] (0: none), applied to
            the frame as rendered (after the lens distortion, before pixel noise).
    """

    name: str = field(default="overhead", metadata=meta("camera name in the scene", required=True))
    width: int = field(default=640, metadata=meta("image width [px]", positive=True,
                                                   maximum=MAX_IMAGE_SIDE))
    height: int = field(default=480, metadata=meta("image height [px]", positive=True,
                                                    maximum=MAX_IMAGE_SIDE))
    shadows: bool = False
    distortion: Vector = (0.0, 0.0, 0.0, 0.0, 0.0)
    model: str = "auto"
    multisample: int = field(default=CAMERA_MULTISAMPLE, metadata=meta("offscreen samples per pixel",
                                                                         nonneg=True))
    blur: float = field(default=CAMERA_BLUR_PX, metadata=meta("lens PSF 1-σ [px]", nonneg=True))

    @property
    def where(self) -> str:
        """How the messages name it."""
        return f"cameras[{self.name}]"

    def __post_init__(self) -> None:
        where = self.where
        if not self.name:
            raise ConfigError("cameras: a camera needs a name")
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"{where}: width and height must be > 0, got {self.width}x{self.height}")
        if len(self.distortion) != 5:
            raise ConfigError(
                f"{where}.distortion must have 5 entries k1, k2, p1, p2, k3; got {len(self.distortion)}"
            )
        if not all(math.isfinite(v) for v in self.distortion):
            raise ConfigError(f"{where}.distortion must be finite, got {list(self.distortion)}")
        if not self.model:
            raise ConfigError(
                f"{where}.model must be one of {', '.join(CAMERA_MODEL_SOURCES)} or a calibration "
                "file path; got an empty string"
            )
        if self.multisample > MAX_MULTISAMPLE:
            raise ConfigError(f"{where}.multisample must be 0..{MAX_MULTISAMPLE} samples per pixel, "
                              f"got {self.multisample}")
        if not self.blur <= MAX_BLUR_PX:
            raise ConfigError(f"{where}.blur must be a PSF 1-σ of 0..{MAX_BLUR_PX:g} px, got {self.blur!r}")

    @property
    def distorted(self) -> bool:
        """Whether the frames are rendered through a non-ideal lens."""
        return any(v != 0.0 for v in self.distortion)


@dataclass(frozen=True)
class LoopCameraConfig(CameraConfig, Framed):
    """A camera in the control loop (``[[cameras]]`` of an experiment): a scene camera rendered
    at its own rate, its measurements late by its processing latency.

    Attributes (besides :class:`CameraConfig`'s):
        rate: frame rate [Hz]; 1/rate must be a whole number of physics steps.
        phase: time of the first frame [s].
        latency: capture to arrival at the controllers [s] (processing + transport), fixed part.
        jitter: median of an extra log-normal latency [s] (0: none).
        frame_loss: probability that a frame is lost on the way.
        pixel_noise: Gaussian noise added to every pixel, σ in grey levels (0–255 scale).
        exposure: exposure time [s]; > 0 averages ``subframes`` renders over it (motion blur).
        subframes: renders averaged over an exposure (>= 2 when ``exposure`` > 0).
        sensing: ``"rendered"`` (offscreen render, pixel noise, ArUco pipeline) or ``"fast"``
            (no rendering: marker corners projected through the camera model with a detector
            noise and bias fitted on rendered frames, dropout, occlusion by the occluder plate;
            :class:`~visionsync.sensors.fast_camera.FastCameraSensor`). Exposure blur is not
            modelled in ``"fast"``.
    """

    model: str = "truth"
    rate: float = field(default=60.0, metadata=meta("frame rate [Hz]", positive=True))
    phase: float = field(default=0.0, metadata=meta("first frame [s]", nonneg=True))
    latency: float = field(default=1.0 / 60.0, metadata=meta("capture to arrival [s]", nonneg=True))
    jitter: float = field(default=0.0, metadata=meta("median extra latency [s]", nonneg=True))
    frame_loss: float = field(default=0.0, metadata=meta("frame loss probability", probability=True))
    pixel_noise: float = field(default=0.0, metadata=meta("σ [grey levels]", nonneg=True))
    exposure: float = field(default=0.0, metadata=meta("exposure [s]", nonneg=True))
    subframes: int = field(default=4, metadata=meta("renders per exposure", positive=True,
                                                     maximum=MAX_SUBFRAMES))
    sensing: Literal["rendered", "fast"] = "rendered"
    kind: Literal["camera"] = "camera"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.exposure > 0 and self.subframes < 2:
            raise ConfigError(
                f"{self.key}.subframes must be >= 2 with an exposure, got {self.subframes}"
            )
        if self.exposure >= 1.0 / self.rate:
            raise ConfigError(
                f"{self.key}.exposure = {self.exposure:g} s must be shorter than the frame "
                f"period {1.0 / self.rate:g} s"
            )


    @property
    def where(self) -> str:
        """How the messages name it."""
        return self.key

    def subframe_key(self, k: int) -> str:
        """The schedule's name of the ``k``-th sub-frame tick of an exposure."""
        return f"{self.key}#{k}"


#: One ``[[sensors]]`` entry, its class chosen by its ``kind`` (the registry of kinds).
SensorConfig = SensorEntry
#: The built-in joint sensors' entries.
JointSensorConfig = Union[IdealSensorConfig, EncoderConfig]  # noqa: UP007 - evaluated at runtime on 3.10

register_tagged(SensorEntry, _entry_classes, _what_each_measures)


def subframe_offsets(cam: LoopCameraConfig) -> list[float]:
    """How long before each frame's capture its earlier sub-frames are rendered [s] (exposure
    split evenly; the last sub-frame is the frame's own tick)."""
    if cam.exposure <= 0:
        return []
    n = cam.subframes
    return [cam.exposure * (n - 1 - k) / (n - 1) for k in range(n - 1)]

