"""The video of ``visionsync compare --video``: the camera's view of a run, with what it measured.

Two ways, the same drawing (:func:`~visionsync.comparison.drawing.draw_estimates` over
:func:`~visionsync.plots.overlay.draw_overlay`): detections (green outlines), the true tracked
points (red crosses), and each arm's end-effector estimate (blue dot) with its ``N_SIGMA``
covariance ellipse (magnified by one power of ten for the whole video, written on the frame).

* **Live** (:func:`run_with_video`, a camera mode): the loop camera's own frames through its
  ``frame_hook`` — the grey image the pipeline measured (pixel noise, blur and all), its
  detections, and each arm's point filter predicted to the frame's capture time with its
  covariance (the filter is only read: ``predict_to`` leaves its posterior as it was, so the run's
  numbers are those of a run without video).
* **Replay** (:func:`write_compare_video`, any run, e.g. ``encoder`` while the camera modes are
  skipped): the recorded states re-rendered through the camera (the config's first
  ``[[cameras]]``, else the scene's camera at 640×480, 60 frames/s), the markers re-detected in
  that noise-free render; the estimate is the controller's own (``P/x_est`` where the estimator
  gave one, else the forward kinematics of ``P/q_meas``), with a covariance ellipse only where the
  run recorded ``P/x_est_cov`` ((N, 2, 2) [m²], base frame).

Estimates are in the arm's believed base frame; both ways draw them in the world through the
scene's true base pose, so an error of the believed base shows as an offset from the red cross.
Every frame carries its colour key (top right) and the run's name and time (top left); the labels
are placed where they overlap nothing (:class:`~visionsync.plots.overlay.Labels`).

Which runs are filmed (:class:`VideoPlan`): those ``--video MODE[:sync|nosync]`` names, checked
before any run (:func:`parse_video`), and by default the best camera mode's sync run
(:func:`~visionsync.comparison.rows.best_row`) — known only when every run has finished, so
every camera column's sync run is filmed live and the others' films are dropped
(:func:`write_videos`, which also writes each video's poster frame).
"""

from __future__ import annotations

import dataclasses as dc
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.atomic import write_bytes
from visionsync.comparison.drawing import annotate_frame
from visionsync.comparison.headline import what_stopped
from visionsync.comparison.rows import PRESETS, Column, RunRow, best_row
from visionsync.config import ExperimentConfig
from visionsync.dynamics.arm import fk
from visionsync.errors import ConfigError, RenderError
from visionsync.experiment.run_video import default_camera
from visionsync.experiment.runner import RunResult, simulate
from visionsync.experiment.setup import build_experiment
from visionsync.geometry.camera import CameraModel, camera_id
from visionsync.perception.detect import ArucoMarkerDetector
from visionsync.perception.markers import MarkerLayout
from visionsync.perception.pipeline import MarkerPipeline
from visionsync.rendering.render import CameraRenderer, RenderSettings, ensure_gl_backend
from visionsync.sim.scene import Scene
from visionsync.video import VideoFile

__all__ = ["check_video_camera", "write_compare_video", "run_with_video", "FrameDrawer",
           "estimate_magnification", "position_covariance", "N_SIGMA", "VideoPlan", "parse_video",
           "video_requests", "write_videos"]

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
    plant = Scene(cfg.scene, tuple(a.name for a in cfg.arms))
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
    return np.array(fk(l1, l2, q[0], q[1]))


def write_compare_video(result: RunResult, path: Path, label: str, camera: str | None = None) -> Path:
    """Render the camera's view of ``result`` with its detections and estimates to ``path``
    (H.264 MP4, written atomically); ``label`` (the run, e.g. ``encoder sync``) heads each frame's text.

    Raises:
        RenderError: the run recorded fewer than two states, or no GL backend.
    """
    arrays = result.arrays
    t = arrays["t"]
    if "qpos" not in arrays or t.size < 2:
        raise RenderError("the run recorded no states to replay")
    cfg = result.config
    names = [a.name for a in cfg.arms]
    plant = Scene(cfg.scene, tuple(names))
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
                est = {f"{P}/ee": _estimate(arrays, P, int(k), d, base_sites[P], lengths[P]) for P in names}
                video.write(annotate_frame(frame, obs.camera, obs.detections, truth, layout, est,
                                           _lines(arrays, int(k), label), magnify, N_SIGMA,
                                           ellipses=f"{names[0]}/x_est_cov" in arrays))
        except BaseException:
            video.abort()
            raise
        video.close()
    log.debug("rendered %s (%d frames, camera %r, %s)", path, len(rows), cam_name, video.codec)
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


def _lines(arrays: dict[str, NDArray[np.float64]], k: int, label: str) -> list[str]:
    lines = [f"{label}   t = {arrays['t'][k]:6.3f} s"]
    if "sync_error" in arrays:
        lines.append(f"|eps| = {1e3 * float(np.linalg.norm(arrays['sync_error'][k])):6.2f} mm")
    return lines


# ------------------------------------------------------------------ live: the camera's frame hook
def position_covariance(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """The (2, 2) position block of a point filter's covariance [m²]: ``PointKalman`` orders its
    state [x, x', (x''), y, y', ...]; ``FusedKalman`` gives one (3, 3) of [x, v, b] for every axis."""
    P = np.asarray(P, dtype=float)
    if P.shape == (3, 3):
        return float(P[0, 0]) * np.eye(2)
    k = P.shape[0] // 2
    return P[np.ix_([0, k], [0, k])]


class FrameDrawer:
    """A camera sensor's ``frame_hook`` that writes every frame, drawn on, to a video.

    Args:
        path: the video file (H.264 MP4, renamed into place by :meth:`close`).
        fps: its frame rate (the camera's).
        layout: the scene's markers (truth crosses, detection labels).
        data: the live simulator state (the true points and base poses at each capture).
        base_sites: each arm's base site id.
        estimators: each arm's estimator (its ``filters`` read, never fed).
        label: the first line written on each frame.
    """

    def __init__(self, path: Path, fps: float, layout: MarkerLayout, data: mujoco.MjData,
                 base_sites: dict[str, int], estimators: dict[str, object], label: str) -> None:
        self.path, self.fps, self.layout, self.data = Path(path), fps, layout, data
        self.base_sites, self.estimators, self.label = base_sites, estimators, label
        self.video: VideoFile | None = None
        self.magnify: float | None = None
        self.frames = 0

    def _estimates(self, t: float, cam: CameraModel
                   ) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64] | None]]:
        out = {}
        for P, est in self.estimators.items():
            f = getattr(est, "filters", {}).get(f"{P}/ee")
            try:
                pe = f.predict_to(t, cov=True) if f is not None else None
            except ValueError:  # a posterior newer than the frame (it is drawn next frame)
                pe = None
            if pe is None:
                continue
            p0, R2 = _base_pose(self.data, self.base_sites[P])
            cov = None
            if pe.P is not None:
                cov = R2 @ position_covariance(pe.P) @ R2.T
                if self.magnify is None:
                    sigma = math.sqrt(max(float(np.max(np.linalg.eigvalsh(cov))), 0.0))
                    depth = float(cam.world_to_cam(p0[None])[0, 2])
                    self.magnify = estimate_magnification(sigma, depth / float(cam.K[0, 0]))
            out[f"{P}/ee"] = (p0 + R2 @ np.asarray(pe.p[:2], dtype=float), cov)
        return out

    def __call__(self, t: float, image: NDArray[np.uint8], cam: CameraModel, detections: list[Any],
                 measurements: Any) -> None:
        truth = {mk.point: self.data.site_xpos[mk.point_site].copy() for mk in self.layout.markers}
        est = self._estimates(t, cam)
        lines = [f"{self.label}   t = {t:6.3f} s"]
        img = annotate_frame(image, cam, list(detections), truth, self.layout, est, lines,
                             self.magnify or 1.0, N_SIGMA)
        if self.video is None:
            self.video = VideoFile(self.path, (img.shape[1], img.shape[0]), self.fps)
        self.video.write(img)
        self.frames += 1

    def close(self) -> None:
        """Finish the video (none is written when no frame came)."""
        if self.video is not None:
            self.video.close()

    def abort(self) -> None:
        """Discard the unfinished video."""
        if self.video is not None:
            self.video.abort()


def run_with_video(cfg: ExperimentConfig, path: Path, camera: str | None = None,
                   label: str | None = None) -> tuple[RunResult, bool]:
    """Run ``cfg`` with its loop camera's frames drawn into a video at ``path`` (``label``, e.g.
    ``fused:kalman sync``, heads each frame's text).

    Returns the run and whether a video was written: False when the camera renders no pixels
    (``sensing = "fast"``: marker corners projected, nothing rendered), when its sensor has no
    ``frame_hook`` (the video is then made by :func:`write_compare_video` from the recorded
    states, rendered), or when it gave no frame.
    """
    exp = build_experiment(cfg)
    try:
        name = camera or (cfg.cameras[0].name if cfg.cameras else None)
        key = next((c.key for c in cfg.cameras if c.name == name), None)
        sensor = next((s.sensor for s in exp.sensors if s.key == key), None)
        rendered = any(c.name == name and c.sensing == "rendered" for c in cfg.cameras)
        if sensor is None or not rendered or not hasattr(sensor, "frame_hook"):
            return simulate(exp), False
        m, d = exp.scene.model, exp.scene.data
        layout = getattr(sensor, "layout", None) or MarkerLayout(m, d)
        names = [a.config.name for a in exp.arms]
        base_sites = {P: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{P}/base") for P in names}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        drawer = FrameDrawer(path, 1.0 / sensor.period, layout, d, base_sites,
                             {a.config.name: a.estimator for a in exp.arms},
                             label or f"{cfg.name} sync")
        sensor.frame_hook = drawer
        try:
            result = simulate(exp)
        except BaseException:
            drawer.abort()
            raise
        drawer.close()
        return result, drawer.frames > 0
    finally:
        exp.close()


# ------------------------------------------------------------------ which runs, and the files
Key = tuple[str, str]


@dataclass(frozen=True)
class VideoPlan:
    """The videos a comparison makes.

    Attributes:
        requested: the runs asked for by ``--video MODE[:sync|nosync]``, in order.
        best: also the default, the best camera mode's sync run (known only once every run has
            finished, so every camera column's sync run is filmed and the others' films dropped).
    """

    requested: tuple[Key, ...] = ()
    best: bool = True

    def live(self, configs: Mapping[Key, ExperimentConfig]) -> list[Key]:
        """The runs to film while they run (camera modes: the loop camera's own frames)."""
        keys = list(self.requested) + ([k for k in configs if k[1] == "sync"] if self.best else [])
        return [k for k in dict.fromkeys(keys)
                if k in configs and configs[k].has_cameras]


def _camera_columns(configs: Mapping[Key, ExperimentConfig]) -> list[str]:
    return list(dict.fromkeys(c for (c, _), cfg in configs.items() if cfg.has_cameras))


def parse_video(spec: str, configs: Mapping[Key, ExperimentConfig], skipped: Mapping[str, str],
                estimators: Sequence[str]) -> Key:
    """The run ``--video SPEC`` names: ``MODE[:ESTIMATOR][:sync|nosync]`` (sync by default; a camera
    mode without an estimator: the first of ``estimators``).

    Raises:
        ConfigError: an unknown mode, a mode without a camera in its loop, or a skipped one; the
            valid ones listed.
    """
    cams = _camera_columns(configs)
    valid = ", ".join(cams) if cams else "none (no camera mode runs)"
    parts = spec.split(":")
    run = parts.pop() if len(parts) > 1 and parts[-1] in ("sync", "nosync") else "sync"
    col = Column.parse(parts[0])
    est = parts[1] if len(parts) > 1 else (estimators[0] if estimators else "")
    tail = " (each MODE[:sync|nosync], sync by default)"
    preset = PRESETS.get(col.mode)
    if preset is None or len(parts) > 2:
        raise ConfigError(f"--video {spec!r}: unknown mode; valid: {valid}{tail}")
    if not preset.points:
        raise ConfigError(f"--video {spec!r}: feedback {col.mode!r} has no camera in its loop; "
                          f"valid: {valid}{tail}")
    column = dc.replace(col, estimator=est).name
    if column in skipped:
        raise ConfigError(f"--video {spec!r}: {column} is skipped ({skipped[column]}); valid: {valid}")
    if (column, run) not in configs:
        raise ConfigError(f"--video {spec!r}: no run {column} {run}; valid: {valid}{tail}")
    return column, run


def video_requests(video: bool | Sequence[str], configs: Mapping[Key, ExperimentConfig],
                   skipped: Mapping[str, str], estimators: Sequence[str]) -> VideoPlan | None:
    """The :class:`VideoPlan` of ``compare``'s ``video`` argument: False, None; True, the default
    (the best camera mode's sync run); a list of names (:func:`parse_video`, each checked before
    any run), those, and the default too where the list holds an empty name."""
    if video is False:
        return None
    if video is True:
        return VideoPlan()
    names = [v for v in video if v]
    keys = tuple(dict.fromkeys(parse_video(v, configs, skipped, estimators) for v in names))
    return VideoPlan(keys, best=not names or any(not v for v in video))


def _poster(video: Path, poster: Path) -> tuple[int, float, tuple[int, int]]:
    """Write the middle frame of ``video`` as the PNG ``poster``; returns (frames, fps, size)."""
    cap = cv2.VideoCapture(str(video))
    try:
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or 60.0
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        cap.set(cv2.CAP_PROP_POS_FRAMES, max(0, frames // 2))
        ok, img = cap.read()
    finally:
        cap.release()
    if ok:
        ok, png = cv2.imencode(".png", img)
        if ok:
            write_bytes(poster, png.tobytes())
    return frames, fps, size


def _caption(row: RunRow, how: str, duration: float, default: bool) -> str:
    which = "the best camera mode's synchronized run" if default else "as asked"
    text = f"{row.column} {row.run} ({which}): {how}, {duration:.2f} s"
    if not row.finished:
        text += (f". The run stopped at {row.stopped_at or 0.0:.2f} s ({what_stopped(row)}); the video "
                 "ends there")
    else:
        text += ", the whole run"
    return text + ". Green: detected markers with their labels; red crosses: the true points; blue: each " \
        "arm's end-effector estimate with its covariance ellipse (the key in the frame)."


def write_videos(folder: Path, plan: VideoPlan, outcomes: Mapping[Key, Any], rows: Sequence[RunRow],
                 camera: str | None) -> list[dict[str, Any]]:
    """The videos of ``plan`` in ``folder`` (``COLUMN_RUN.mp4`` and its poster ``.png``), each
    run's live film kept where it was filmed, else its recorded states replayed; the default's
    unchosen films removed. Returns ``compare.json``'s ``videos`` entries (file, poster, column,
    run, caption, frames, duration_s, width, height, how)."""
    by_key = {r.key: r for r in rows}
    chosen = list(plan.requested)
    best = None
    if plan.best:
        best = (best_row(rows, camera=True) or best_row(rows, camera=True, finished=False)
                or best_row(rows) or next((r for r in rows if r.run == "sync"), None))
        if best is not None and best.key not in chosen:
            chosen.insert(0, best.key)
    for p in folder.glob("*.mp4") if folder.is_dir() else []:
        if p.stem not in {_stem(k) for k in chosen}:
            p.unlink()
    out: list[dict[str, Any]] = []
    for key in chosen:
        row = by_key[key]
        path = folder / f"{_stem(key)}.mp4"
        how = "the loop camera's own frames (grey, as measured)"
        if not path.exists():
            res = outcomes[key].result
            if res is None or res.arrays["t"].size < 2:
                out.append({"file": None, "column": key[0], "run": key[1],
                            "caption": f"No video of {key[0]} {key[1]}: it recorded nothing "
                                       f"({row.message})."})
                continue
            folder.mkdir(parents=True, exist_ok=True)
            write_compare_video(res, path, f"{key[0]} {key[1]}", camera=camera)
            how = "its recorded states re-rendered through the camera"
        poster = path.with_suffix(".png")
        frames, fps, size = _poster(path, poster)
        out.append({"file": path.name, "poster": poster.name if poster.exists() else None, "column": key[0],
                    "run": key[1],
                    "caption": _caption(row, how, frames / fps, best is not None and key == best.key),
                    "frames": frames,
                    "duration_s": round(frames / fps, 3), "width": size[0], "height": size[1],
                    "how": "live" if how.startswith("the loop") else "replay"})
    return out


def _stem(key: Key) -> str:
    return f"{key[0].replace(':', '-')}_{key[1]}"
