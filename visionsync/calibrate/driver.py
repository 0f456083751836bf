"""Calibrate a scene camera as one calibrates a real one, and score it against MuJoCo's truth.

The driver adds a ChArUco board (a mocap body) to the scene at run time
(:class:`~visionsync.calibrate.stage.CalibrationStage`), moves it through planned
poses, renders each view through the camera's (optionally distorted) lens, detects the board and
calibrates intrinsics and distortion. The camera's pose in the world comes from two independent
routes: the board placed at a known world pose, and the scene's markers at their known world
positions (:mod:`~visionsync.calibrate.marker_routes`). Everything estimated is compared with
the ground truth.
"""

from __future__ import annotations

import datetime as _dt
import logging
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from visionsync.atomic import MANIFEST_SUFFIX, OutputTarget, atomic_files, unit_targets
from visionsync.calibrate.marker_routes import marker_routes
from visionsync.calibrate.settings import CalibrateConfig
from visionsync.calibrate.stage import SURVEY_NAME, CalibrationStage
from visionsync.calibration.board_views import plan_views
from visionsync.calibration.charuco import BoardDetection, CharucoTarget
from visionsync.calibration.extrinsics import pose_from_board
from visionsync.calibration.files import (
    CALIBRATION_DIR,
    CameraCalibration,
    calibration_paths,
    calibration_writers,
    default_calibration_name,
)
from visionsync.calibration.intrinsics import IntrinsicCalibration, calibrate_intrinsics
from visionsync.environment import versions
from visionsync.errors import CalibrationError
from visionsync.geometry.camera import CameraModel
from visionsync.geometry.rotations import rotation_error_deg
from visionsync.rendering.render import RenderSettings

__all__ = ["CalibrateConfig", "CalibrationRun", "run_calibration", "output_paths", "output_targets"]

log = logging.getLogger(__name__)


@dataclass
class CalibrationRun:
    """Outcome of :func:`run_calibration`.

    Attributes:
        report: the JSON-ready report (see :func:`run_calibration`).
        calibration: what the file holds.
        intrinsics: the intrinsic solve (used views, per-view errors, board poses).
        detections: the detection of every view.
        paths: files written.
    """

    report: dict[str, Any]
    calibration: CameraCalibration
    intrinsics: IntrinsicCalibration
    detections: list[BoardDetection]
    paths: list[Path]


def _intrinsic_errors(est: CameraModel, truth: CameraModel) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, (i, j) in {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}.items():
        diff = float(est.K[i, j] - truth.K[i, j])
        out[f"{key}_px"] = diff
        out[f"{key}_pct"] = 100.0 * diff / float(truth.K[i, j])
    out["dist"] = (np.asarray(est.dist) - np.asarray(truth.dist)).tolist()
    return out


def _intrinsics_dict(cam: CameraModel) -> dict[str, Any]:
    return {
        "fx": float(cam.K[0, 0]), "fy": float(cam.K[1, 1]),
        "cx": float(cam.K[0, 2]), "cy": float(cam.K[1, 2]),
        "dist": [float(v) for v in cam.dist],
    }


def _out(cfg: CalibrateConfig) -> Path:
    return cfg.out or CALIBRATION_DIR / default_calibration_name(Path(cfg.scene).stem, cfg.camera)


def _coverage_path(out: Path) -> Path:
    return out.with_name(out.stem + "_coverage.png")


def _manifest_path(out: Path) -> Path:
    return out.with_name(out.stem + MANIFEST_SUFFIX)


def output_paths(cfg: CalibrateConfig) -> list[Path]:
    """Every file :func:`run_calibration` writes for ``cfg`` (none without ``cfg.write``): the
    calibration file(s), the coverage figure, and last the unit's manifest
    (``<stem>.manifest.json``: every other file with its SHA-256)."""
    if not cfg.write:
        return []
    out = _out(cfg)
    files = calibration_paths(out, cfg.fmt) + ([_coverage_path(out)] if cfg.figure else [])
    return [*files, _manifest_path(out)]


def output_targets(cfg: CalibrateConfig) -> list[OutputTarget]:
    """The checked targets of :func:`output_paths` (before any rendering), published together
    by :func:`visionsync.atomic.atomic_files`: all of them, or none.

    Raises:
        OutputExistsError: a file exists and ``cfg.force`` is not set (in a checkout the default
            path is the shipped calibration the vision check and the tests read); an earlier
            calibration cut off while it was published (its manifest and some of its files) is
            replaced.
        OutputError: a file cannot be written there.
    """
    paths = output_paths(cfg)
    if not paths:
        return []
    label = "--out" if cfg.out is not None else "calibration file"
    return unit_targets(paths[:-1], paths[-1], force=cfg.force, label=label, produced_by=PRODUCED_BY,
                        mark=is_calibration_file)


#: Who made a calibration: in its manifest and in its OpenCV file's ``meta``.
PRODUCED_BY = "visionsync calibrate"
_MARK = re.compile(r"^meta:[ \t]*\n(?:[ \t]+.*\n)*?[ \t]+produced_by:[ \t]*visionsync calibrate[ \t]*$", re.M)


def is_calibration_file(path: Path) -> bool:
    """Whether ``path`` is recognisably an OpenCV calibration file this command wrote (its format's
    own header, ``%YAML``, and ``meta.produced_by: visionsync calibrate``); its first MiB is read."""
    try:
        with open(path, "rb") as f:
            text = f.read(1 << 20).decode("utf-8", errors="replace")
    except OSError:
        return False
    return text.startswith("%YAML") and _MARK.search(text) is not None


def run_calibration(cfg: CalibrateConfig, progress: bool = True) -> CalibrationRun:
    """Render, detect, calibrate, score against the truth and (optionally) write the file.

    The report holds ``rms_px``, ``per_view_rms_px``, ``views_used`` and ``rejected`` (view ->
    reason), ``estimated`` and ``truth`` (``fx``, ``fy``, ``cx``, ``cy`` [px], ``dist``),
    ``errors`` (differences in px and %), ``extrinsics`` per route with
    ``camera_position_error_mm`` and ``camera_orientation_error_deg`` (also gathered at the top
    level by route), ``file`` and ``wall_time_s``.

    Raises:
        SceneError, ConfigError: unknown scene or camera.
        CalibrationError: board never visible, too few usable views, degenerate poses.
    """
    t0 = time.perf_counter()
    targets = output_targets(cfg)  # every file checked before anything is rendered
    target = CharucoTarget(cfg.board)
    stage = CalibrationStage(cfg, target)
    try:
        truth = stage.truth
        detections, collinear = _board_views(cfg, stage, target, progress)
        intr = calibrate_intrinsics(detections, (cfg.width, cfg.height), collinear,
                                    min_views=cfg.min_views)
        t_intr = time.perf_counter() - t0
        routes = _extrinsic_routes(stage, intr)
    finally:
        stage.close()

    extrinsics = _scored_routes(routes, truth)
    est = CameraModel(name=cfg.camera, width=cfg.width, height=cfg.height, K=intr.K,
                      dist=intr.dist, R_world_cam=routes["board"]["R_world_cam"],
                      p_world_cam=routes["board"]["p_world_cam"])
    calibration = CameraCalibration(camera=est, has_pose=True, meta=_meta(cfg, intr))
    paths = _write(targets, calibration, cfg, detections, intr)
    check = None
    if cfg.check_poses > 0:
        from visionsync.calibrate.check import compare_camera_models

        check = compare_camera_models(cfg.scene, cfg.camera, {"calibrated": est}, dist=cfg.dist,
                                      n_poses=cfg.check_poses, seed=cfg.seed,
                                      settings=RenderSettings(multisample=cfg.multisample, blur=cfg.blur))
    report = _report(cfg, intr, est, truth, extrinsics, check, paths, t0, t_intr)
    return CalibrationRun(report, calibration, intr, detections, paths)


def _board_views(cfg: CalibrateConfig, stage: CalibrationStage, target: CharucoTarget,
                 progress: bool) -> tuple[list[BoardDetection], list[bool]]:
    """Each planned board view rendered and detected, and whether its corners are collinear."""
    rng = np.random.default_rng(cfg.seed)
    poses = plan_views(stage.truth, cfg.board, cfg.views, rng, max_tilt_deg=cfg.max_tilt_deg)
    detections: list[BoardDetection] = []
    collinear: list[bool] = []
    for pose in tqdm(poses, desc=f"render+detect {cfg.camera}", unit="view",
                     disable=not progress, leave=False):
        det = target.detect(stage.show(pose))
        detections.append(det)
        collinear.append(
            det.count > 0
            and bool(target.board.checkCharucoCornersCollinear(det.ids.reshape(-1, 1)))
        )
    return detections, collinear


def _extrinsic_routes(stage: CalibrationStage, intr: IntrinsicCalibration) -> dict[str, dict[str, Any]]:
    """The camera's pose in the world by each route, or why a route has none (logged)."""
    # Route 1: a board laid over the working plane at a known world pose.
    known = stage.survey_pose
    det_known = stage.survey.detect(stage.show(known, SURVEY_NAME))
    R_b, p_b = pose_from_board(det_known, known, intr.K, intr.dist)
    routes: dict[str, dict[str, Any]] = {
        "board": {"R_world_cam": R_b, "p_world_cam": p_b, "points": det_known.count}
    }
    # Route 2: scene markers at their known world positions.
    stage.park()
    try:
        routes.update(marker_routes(stage, intr.K, intr.dist))
    except CalibrationError as exc:
        routes["base_markers"] = {"error": str(exc)}
    for name, r in routes.items():
        if "error" in r:
            log.warning("%s extrinsics unavailable: %s", name, r["error"])
    return routes


def _scored_routes(routes: dict[str, dict[str, Any]], truth: CameraModel) -> dict[str, Any]:
    """Each route's camera pose against the truth (the report's ``extrinsics``)."""
    extrinsics: dict[str, Any] = {}
    for name, r in routes.items():
        if "error" in r:
            extrinsics[name] = {"error": r["error"]}
            continue
        extrinsics[name] = {
            "points": r["points"],
            "p_world_cam": [float(v) for v in r["p_world_cam"]],
            "camera_position_error_mm": 1e3 * float(np.linalg.norm(r["p_world_cam"] - truth.p_world_cam)),
            "camera_orientation_error_deg": rotation_error_deg(r["R_world_cam"], truth.R_world_cam),
            **{k: v for k, v in r.items() if k not in ("R_world_cam", "p_world_cam", "points")},
        }
    return extrinsics


def _meta(cfg: CalibrateConfig, intr: IntrinsicCalibration) -> dict[str, object]:
    """The calibration file's ``meta``: who made it, when, and from what."""
    return {
        "produced_by": PRODUCED_BY,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "scene": Path(cfg.scene).stem,
        "views_requested": cfg.views,
        "views_used": int(intr.used.size),
        "seed": cfg.seed,
        "board": cfg.board.to_dict(),
        "rms_px": intr.rms_px,
        "per_view_rms_px": intr.per_view_rms_px.tolist(),
        "applied_distortion": list(cfg.dist),
        "optics": {"multisample": cfg.multisample, "blur_px": cfg.blur},
        "extrinsics_route": "board",
    }


def _write(targets: list[OutputTarget], calibration: CameraCalibration, cfg: CalibrateConfig,
           detections: list[BoardDetection], intr: IntrinsicCalibration) -> list[Path]:
    """Publish the calibration file(s), the coverage figure and the manifest together (none
    without ``targets``); returns the files written, the manifest last."""
    if not targets:
        return []
    writers = calibration_writers(calibration, cfg.fmt)
    manifest = {"produced_by": PRODUCED_BY, "date": calibration.meta["date"], "versions": versions()}
    with atomic_files(targets, manifest=manifest) as temps:
        for write, tmp in zip(writers, temps):
            write(tmp)
        if cfg.figure:
            from visionsync.plots.calibration import coverage_figure

            coverage_figure(detections, intr, (cfg.width, cfg.height), temps[len(writers)],
                            title=f"{Path(cfg.scene).stem} / {cfg.camera}: {intr.used.size} views, "
                                  f"RMS {intr.rms_px:.3f} px")
    return [t.path for t in targets]


def _report(cfg: CalibrateConfig, intr: IntrinsicCalibration, est: CameraModel, truth: CameraModel,
            extrinsics: dict[str, Any], check: dict[str, Any] | None, paths: list[Path],
            t0: float, t_intr: float) -> dict[str, Any]:
    """The JSON-ready report of :func:`run_calibration` (``t0``: when it started, ``t_intr``: how
    long the intrinsics took [s])."""
    return {
        "scene": Path(cfg.scene).stem,
        "camera": cfg.camera,
        "image_size": [cfg.width, cfg.height],
        "applied_distortion": list(cfg.dist),
        "views_requested": cfg.views,
        "views_used": int(intr.used.size),
        "rejected": {str(k): v for k, v in sorted(intr.rejected.items())},
        "rms_px": intr.rms_px,
        "per_view_rms_px": {
            str(int(i)): float(e) for i, e in zip(intr.used, intr.per_view_rms_px, strict=True)
        },
        "estimated": _intrinsics_dict(est),
        "truth": _intrinsics_dict(truth),
        "errors": _intrinsic_errors(est, truth),
        "std_intrinsics": dict(zip(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"),
                                   intr.std_intrinsics.tolist(), strict=False)),
        "extrinsics": extrinsics,
        "camera_position_error_mm": {
            k: v.get("camera_position_error_mm") for k, v in extrinsics.items()
        },
        "camera_orientation_error_deg": {
            k: v.get("camera_orientation_error_deg") for k, v in extrinsics.items()
        },
        "world_error_mm": check,
        "file": str(paths[0]) if paths else None,
        "files": [str(p) for p in paths],
        "intrinsics_time_s": t_intr,
        "wall_time_s": time.perf_counter() - t0,
    }
