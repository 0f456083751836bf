"""The video of ``visionsync compare --video``: the camera's view of a run, with what it measured.

The run's recorded states are replayed through the camera of the loop (the config's first
``[[cameras]]``, at its resolution and frame rate; without one, the scene's camera at 640×480
and 60 frames/s). On each frame: the markers the perception pipeline detects in that very frame
(green outlines) and the true tracked points (red crosses), as ``vision-check`` draws them, and
each arm's end-effector estimate (blue dot) with its covariance ellipse where the run recorded one
(``P/x_est_cov``, (N, 2, 2) [m²] in the arm's base frame).

The estimate is the controller's own: ``P/x_est`` where the estimator gave one, else the forward
kinematics of the joint measurement ``P/q_meas``; it is drawn in the world through the base pose
of the replayed scene.

Wiring left for the camera loop: the replay re-detects the markers in a noise-free render, so a
loop with pixel noise, blur or frame loss shows its own measurements only once the camera sensor
exposes its frames (a frame hook that hands over the image, its detections and the estimator's
covariance at each frame); the ellipses appear as soon as the loop records ``P/x_est_cov``.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import ExperimentConfig
from visionsync.errors import RenderError
from visionsync.experiment.run_video import default_camera
from visionsync.experiment.runner import RunResult
from visionsync.geometry.camera import CameraModel, camera_id
from visionsync.perception.detect import ArucoMarkerDetector
from visionsync.perception.markers import MarkerLayout
from visionsync.perception.pipeline import MarkerPipeline
from visionsync.plots.compare import draw_estimates
from visionsync.plots.overlay import draw_overlay
from visionsync.rendering.render import CameraRenderer, RenderSettings, ensure_gl_backend
from visionsync.sim.plant import Plant
from visionsync.video import VideoFile

__all__ = ["check_video_camera", "write_compare_video", "estimate_magnification", "N_SIGMA"]

log = logging.getLogger(__name__)

#: Ellipse size [standard deviations].
N_SIGMA = 3.0
#: Size and rate of the video without a loop camera.
_DEFAULT_SIZE, _DEFAULT_FPS = (640, 480), 60.0


def _camera_of(cfg: ExperimentConfig, camera: str | None, model: mujoco.MjModel
               ) -> tuple[str, tuple[int, int], float]:
    if camera is None and cfg.cameras:
        c = cfg.cameras[0]
        return c.name, (c.width, c.height), c.rate
    for c in cfg.cameras:
        if c.name == camera:
            return c.name, (c.width, c.height), c.rate
    return camera or default_camera(model), _DEFAULT_SIZE, _DEFAULT_FPS


def check_video_camera(cfg: ExperimentConfig, camera: str | None = None) -> str:
    """The video's camera, checked before any run: it exists in the scene, a GL backend works.

    Raises:
        ConfigError: no such camera (the available ones listed).
        RenderError: no GL backend, or a scene without cameras.
    """
    plant = Plant(cfg.scene, tuple(a.name for a in cfg.arms))
    name, _, _ = _camera_of(cfg, camera, plant.model)
    camera_id(plant.model, name)
    ensure_gl_backend()
    return name


def estimate_magnification(sigma_m: float, metres_per_px: float, target_px: float = 6.0) -> float:
    """A power of ten that makes an ``N_SIGMA`` ellipse of ``sigma_m`` about ``target_px`` wide
    (at least 1): a 0.1 mm σ seen at 2 mm/px would be a fraction of a pixel."""
    if not (sigma_m > 0 and metres_per_px > 0):
        return 1.0
    raw = target_px * metres_per_px / (N_SIGMA * sigma_m)
    return float(max(1.0, 10.0 ** round(math.log10(raw)))) if raw > 1 else 1.0


def _fk(q: NDArray[np.float64], l1: float, l2: float) -> NDArray[np.float64]:
    return np.array([l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]),
                     l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1])])


def write_compare_video(result: RunResult, path: Path, mode: str, camera: str | None = None) -> Path:
    """Render the camera's view of ``result`` with its detections and estimates to ``path``
    (H.264 MP4, written atomically).

    Raises:
        RenderError: the run recorded fewer than two states, or no GL backend.
    """
    arrays = result.arrays
    t = arrays["t"]
    if "qpos" not in arrays or t.size < 2:
        raise RenderError("the run recorded no states to replay")
    cfg = result.config
    names = [a.name for a in cfg.arms]
    plant = Plant(cfg.scene, tuple(names))
    m, d = plant.model, plant.data
    layout = MarkerLayout(m, d)
    cam_name, size, fps = _camera_of(cfg, camera, m)
    times = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    rows = np.minimum(np.searchsorted(t, times - 1e-9), t.size - 1)
    base_sites = {P: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{P}/base") for P in names}
    params = {P: result.info["arms"][P]["params"] for P in names}
    lengths = {P: (float(params[P]["l1"]), float(params[P]["l2"])) for P in names}
    detector = ArucoMarkerDetector(layout.dictionary, set(layout.by_id))
    mujoco.mj_kinematics(m, d)
    cam0 = CameraModel.from_mujoco(m, d, cam_name, *size)
    pipe = MarkerPipeline(layout, cam0, detector, pnp=False)
    magnify = _magnification(arrays, names, cam0, d, base_sites)
    path = Path(path)
    with CameraRenderer(m, cam_name, RenderSettings(width=size[0], height=size[1])) as renderer:
        video = VideoFile(path, size, fps)
        try:
            for k in rows:
                d.qpos[:] = arrays["qpos"][k]
                mujoco.mj_kinematics(m, d)
                if len(names) == 2:
                    plant.place_lumped_pot(names[0], names[1])
                    mujoco.mj_kinematics(m, d)
                frame = renderer.render(d).copy()
                obs = pipe.observe(frame, float(t[k]))
                truth = {mk.point: d.site_xpos[mk.point_site].copy() for mk in layout.markers}
                img = draw_overlay(frame, obs.camera, obs.detections, truth, layout)
                est = {f"{P}/ee": _estimate(arrays, P, int(k), d, base_sites[P], lengths[P]) for P in names}
                img = draw_estimates(img, obs.camera, est, N_SIGMA, magnify, _lines(arrays, int(k), mode,
                                                                                   magnify))
                video.write(img)
        except BaseException:
            video.abort()
            raise
        video.close()
    log.info("wrote %s (%d frames, camera %r, %s)", path, len(rows), cam_name, video.codec)
    return path


def _base_pose(d: mujoco.MjData, site: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3)[:, :2].copy()


def _estimate(arrays: dict[str, NDArray[np.float64]], P: str, k: int, d: mujoco.MjData, site: int,
              lengths: tuple[float, float]) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """World position and covariance of arm ``P``'s end-effector estimate at sample ``k``."""
    x = arrays.get(f"{P}/x_est")
    xb = x[k] if x is not None and np.all(np.isfinite(x[k])) else _fk(arrays[f"{P}/q_meas"][k], *lengths)
    p0, R2 = _base_pose(d, site)
    cov_b = arrays.get(f"{P}/x_est_cov")
    cov = None
    if cov_b is not None and np.all(np.isfinite(cov_b[k])):
        c = np.asarray(cov_b[k], dtype=float).reshape(2, 2)
        cov = R2 @ c @ R2.T
    return p0 + R2 @ xb, cov


def _magnification(arrays: dict[str, NDArray[np.float64]], names: list[str], cam: CameraModel,
                   d: mujoco.MjData, base_sites: dict[str, int]) -> float:
    """One magnification for the whole video, from the median recorded σ (1 without covariance)."""
    sig = []
    for P in names:
        c = arrays.get(f"{P}/x_est_cov")
        if c is not None:
            c2 = np.asarray(c, dtype=float).reshape(len(c), 4)[:, [0, 3]]
            sig.append(np.sqrt(np.clip(c2[np.isfinite(c2).all(axis=1)], 0, None)).ravel())
    values = np.concatenate(sig) if sig else np.zeros(0)
    if values.size == 0:
        return 1.0
    p0 = d.site_xpos[next(iter(base_sites.values()))]
    depth = float(cam.world_to_cam(p0[None])[0, 2])
    return estimate_magnification(float(np.median(values)), depth / float(cam.K[0, 0]))


def _lines(arrays: dict[str, NDArray[np.float64]], k: int, mode: str, magnify: float) -> list[str]:
    lines = [f"{mode} sync   t = {arrays['t'][k]:6.3f} s"]
    if "sync_error" in arrays:
        lines.append(f"|eps| = {1e3 * float(np.linalg.norm(arrays['sync_error'][k])):6.2f} mm")
    if any(n.endswith("/x_est_cov") for n in arrays):
        lines.append(f"ellipses: {N_SIGMA:g} sigma x {magnify:g}")
    return lines

