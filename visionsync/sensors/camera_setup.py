"""Cameras of ``vision-check``: each camera's configuration resolved into the models it is measured
with, and its renderer.

Each camera is configured by a :class:`~visionsync.config.CameraConfig`: its frames are rendered
through its lens distortion (``DistortingRenderer``), and the pipeline runs with the camera model
the config chooses (ground truth or calibration file); the other model measures the same frames,
so the report prices calibration error per point.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from visionsync.calibration.files import default_calibration_name, load_camera_model, pinhole_model
from visionsync.config import CameraConfig
from visionsync.errors import CalibrationError, ConfigError
from visionsync.geometry.camera import CameraModel
from visionsync.geometry.lens import LensDistortion
from visionsync.paths import calibration_file
from visionsync.rendering.distorting import DistortingRenderer
from visionsync.rendering.render import CameraRenderer, FrameRenderer, RenderSettings

__all__ = ["CameraSetup", "camera_setup", "camera_renderer", "parse_resolution", "LENS_MISMATCH_PX"]

log = logging.getLogger(__name__)

#: Lens models that move an image point by more than this [px] count as different lenses.
LENS_MISMATCH_PX = 1.0


@dataclass(frozen=True)
class CameraSetup:
    """One camera of the check: its configuration and the models its frames are measured with.

    Attributes:
        cfg: the camera's configuration.
        truth: ground-truth model (MuJoCo's camera with ``cfg.distortion``).
        models: label -> model the frames are measured with: ``"truth"`` always, ``"calibrated"``
            when a calibration file is chosen or (for ``truth``/``auto``) exists, ``"pinhole"``
            when chosen.
        chosen: label of the pipeline's own model (``"truth"``, ``"calibrated"`` or ``"pinhole"``).
        calibration_file: the file behind ``"calibrated"``, if any.
    """

    cfg: CameraConfig
    truth: CameraModel
    models: dict[str, CameraModel]
    chosen: str
    calibration_file: Path | None


def _lens_mismatch_px(a: CameraModel, b: CameraModel) -> float:
    """Largest distance [px] between where two lens models put points of ``b``'s image."""
    u, v = np.meshgrid(np.linspace(0, b.width - 1, 9), np.linspace(0, b.height - 1, 7))
    xn = (np.column_stack([u.ravel(), v.ravel()]) - b.K[:2, 2]) / np.diag(b.K)[:2]
    da = LensDistortion(np.asarray(a.dist)).distort(xn)
    db = LensDistortion(np.asarray(b.dist)).distort(xn)
    return float(np.max(np.linalg.norm(da - db, axis=1)) * b.K[0, 0])


def camera_setup(cfg: CameraConfig, truth: CameraModel, scene: str) -> CameraSetup:
    """Resolve ``cfg.model`` into the pipeline's model and the models compared.

    ``"auto"`` uses ``calibration/<scene>_<camera>.yaml`` when it exists and fits the camera; a
    file that does not fit (other image size or camera) is logged and the truth used. An explicit
    ``"calibration"`` or path must load. ``"pinhole"`` is the uncalibrated camera: the true
    intrinsics and pose without the lens (:func:`~visionsync.calibration.files.pinhole_model`),
    as by a pipeline that ignores the distortion its frames go through.

    Raises:
        CalibrationError: the chosen calibration file is missing, malformed or for another
            camera or image size.
    """
    src = cfg.model
    default = calibration_file(default_calibration_name(scene, cfg.name))
    models: dict[str, CameraModel] = {"truth": truth}
    file: Path | None = None
    chosen = "truth"
    if src == "pinhole":
        models["pinhole"] = pinhole_model(truth)
        chosen = "pinhole"
    elif src == "truth" or src == "auto":
        if default.is_file():
            try:
                models["calibrated"] = load_camera_model(default, truth=truth, scene=scene)
                file = default
            except CalibrationError as exc:
                log.warning("camera %r: calibration file not usable, using the ground truth (%s)",
                            cfg.name, exc)
        if src == "auto" and "calibrated" in models:
            chosen = "calibrated"
    else:
        file = default if src == "calibration" else Path(src)
        models["calibrated"] = load_camera_model(file, truth=truth, scene=scene)
        chosen = "calibrated"
    if "calibrated" in models:
        mismatch = _lens_mismatch_px(models["calibrated"], truth)
        if mismatch > LENS_MISMATCH_PX:
            log.warning(
                "camera %r: the calibration %s describes another lens than the frames are rendered "
                "with (distortion %s vs %s moves points by up to %.1f px); recalibrate with "
                "`visionsync calibrate --distortion`", cfg.name, file,
                np.round(models["calibrated"].dist, 4).tolist(), list(cfg.distortion), mismatch)
    log.info("camera %r: pipeline uses the %s model%s", cfg.name, chosen,
             f" ({file})" if chosen == "calibrated" else "")
    return CameraSetup(cfg, truth, models, chosen, file)


def camera_renderer(model: mujoco.MjModel, cfg: CameraConfig, settings: RenderSettings
                    ) -> FrameRenderer:
    """A plain renderer for an ideal lens, a distorting one otherwise, with the camera's optics
    (``cfg.multisample``, and ``cfg.blur`` for the RGB frames; segmentation is never blurred)."""
    settings = replace(settings, multisample=cfg.multisample, blur=cfg.blur)
    if cfg.distorted:
        return DistortingRenderer(model, cfg.name, cfg.distortion, settings)
    return CameraRenderer(model, cfg.name, settings)


def parse_resolution(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); ConfigError otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"resolution must look like 640x480, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise ConfigError(f"resolution must be positive, got {text!r}")
    return w, h
