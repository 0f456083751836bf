"""Calibrate a scene camera as one calibrates a real one, and score it against MuJoCo's truth.

The driver adds a ChArUco board (a mocap body) to the scene at run time, moves it through
planned poses, renders each view through the camera's (optionally distorted) lens, detects the
board and calibrates intrinsics and distortion. The camera's pose in the world comes from two
independent routes: the board placed at a known world pose, and the arm-base markers at their
known world positions. Everything estimated is compared with the ground truth.

Marker routes (measured on pot_carry's overhead camera, 640 x 480, 1.3 m above the table):
frames are rectified with the calibrated lens before detection (ArUco corners found in a
barrel-distorted frame and undistorted afterwards were 1.0 px rms off, 0.3 px after rectifying),
ArUco's corners are replaced by intersections of lines fitted to the rendered edges (0.27 ->
0.05 px rms; ArUco's sit ~0.3 px inside the square), every corner enters ``solvePnP`` at its
known world position (site pose and marker size), and each pose comes with its covariance.
Two bases 0.8 m apart are a weak target for the rotation about the line joining them: only the
foreshortening inside each 31 px marker tells that tilt from a sideways shift, so 0.05 px of
corner error leaves ~0.1 deg and ~2 mm there (``sigma_weakest_rotation_deg``). Adding the arm
markers with the arms parked at known joint angles (what a real cell does at start-up) spreads
the points over the image and brings it to ~0.02 deg and ~0.4 mm.
"""

from __future__ import annotations

import datetime as _dt
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from visionsync.errors import CalibrationError, ConfigError, SceneError
from visionsync.sensing.calibration import (
    CALIBRATION_DIR,
    BoardPose,
    CameraCalibration,
    Format,
    IntrinsicCalibration,
    calibrate_intrinsics,
    default_calibration_name,
    plan_views,
    pose_from_board,
    pose_from_points,
    pose_uncertainty,
    rotation_error_deg,
    write_calibration,
)
from visionsync.sensing.camera import CameraModel, camera_names
from visionsync.sensing.charuco import BoardDetection, CharucoSpec, CharucoTarget, add_board_body
from visionsync.sensing.detect import ArucoMarkerDetector
from visionsync.sensing.distortion import DistortingRenderer, Rectifier
from visionsync.sensing.edges import refine_square_corners
from visionsync.sensing.markers import MarkerLayout
from visionsync.sensing.render import RenderSettings
from visionsync.sim.plant import resolve_scene_path

__all__ = ["CalibrateConfig", "CalibrationRun", "build_board_scene", "run_calibration"]

log = logging.getLogger(__name__)

BOARD_NAME = "calib_board"
SURVEY_NAME = "survey_board"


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


def build_board_scene(
    scene: str | Path, target: CharucoTarget, survey: CharucoTarget | None = None
) -> mujoco.MjModel:
    """The scene compiled with the calibration board added as mocap body ``calib_board`` (and
    the survey board as ``survey_board``)."""
    path = resolve_scene_path(scene)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        add_board_body(spec, target, name=BOARD_NAME)
        if survey is not None:
            add_board_body(spec, survey, name=SURVEY_NAME)
        return spec.compile()
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
        raise SceneError(f"scene {str(path)!r} with the calibration board does not compile: {first}") from exc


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


class _Stage:
    """The scene, the board body and the distorted camera, wired for calibration."""

    def __init__(self, cfg: CalibrateConfig, target: CharucoTarget):
        plain = build_board_scene(cfg.scene, target)
        if mujoco.mj_name2id(plain, mujoco.mjtObj.mjOBJ_CAMERA, cfg.camera) < 0:
            listed = ", ".join(camera_names(plain)) or "none"
            raise ConfigError(f"unknown camera {cfg.camera!r}; available cameras: {listed}")
        d0 = mujoco.MjData(plain)
        mujoco.mj_kinematics(plain, d0)
        mujoco.mj_camlight(plain, d0)
        nominal = CameraModel.from_mujoco(plain, d0, cfg.camera, cfg.width, cfg.height)
        survey_spec, self.survey_pose = survey_board(plain, d0, nominal)
        self.survey = CharucoTarget(survey_spec)
        self.model = build_board_scene(cfg.scene, target, self.survey)
        self.data = mujoco.MjData(self.model)
        self.mocaps = {
            name: int(self.model.body_mocapid[
                mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)])
            for name in (BOARD_NAME, SURVEY_NAME)
        }
        self.park()
        self.renderer = DistortingRenderer(
            self.model, cfg.camera, cfg.dist, RenderSettings(width=cfg.width, height=cfg.height)
        )
        self.truth = self.renderer.true_camera(self.model, self.data)

    def park(self) -> None:
        """Move the boards far out of every camera's view."""
        for k, mocap in enumerate(self.mocaps.values()):
            self.data.mocap_pos[mocap] = [10.0 * k, 0.0, -100.0]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def show(self, pose: BoardPose, board: str = BOARD_NAME) -> np.ndarray:
        """Render with ``board`` at ``pose`` (the other board parked)."""
        self.park()
        mocap = self.mocaps[board]
        self.data.mocap_pos[mocap] = pose.p_world_board
        self.data.mocap_quat[mocap] = pose.quat_wxyz()
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self.renderer.render(self.data)

    def close(self) -> None:
        self.renderer.close()


#: Height of the survey board above the task plane [m] (clear of the arms and their markers).
SURVEY_HEIGHT = 0.07


def survey_board(model: mujoco.MjModel, data: mujoco.MjData, camera: CameraModel
                 ) -> tuple[CharucoSpec, BoardPose]:
    """A large board laid over the working plane at a known pose (the board route's extrinsics).

    The board lies :data:`SURVEY_HEIGHT` above the plane of the scene's ``task`` site (the plane
    the tracked markers move in), centred where the optical axis meets that plane, its x axis
    along the image x axis, printed face towards the camera; 8 x 6 squares spanning 70 % of the
    image width. Estimating the pose at the working plane makes the residual focal-length error
    cancel in the plane intersections the vision pipeline does there.
    """
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "task")
    if site < 0:
        raise SceneError("the board route needs the scene's 'task' site (the working plane)")
    n = data.site_xmat[site].reshape(3, 3)[:, 2].copy()
    if n @ (camera.p_world_cam - data.site_xpos[site]) < 0:
        n = -n  # towards the camera
    origin = data.site_xpos[site] + SURVEY_HEIGHT * n
    axis = camera.R_world_cam[:, 2]
    denom = float(axis @ n)
    if abs(denom) < 0.2:
        raise CalibrationError(f"camera {camera.name!r} views the working plane too obliquely "
                               "for the board route")
    centre = camera.p_world_cam + float((origin - camera.p_world_cam) @ n) / denom * axis
    distance = float(np.linalg.norm(centre - camera.p_world_cam))
    square = 0.7 * camera.width * distance / camera.K[0, 0] / 8
    spec = CharucoSpec(squares_x=8, squares_y=6, square_length=round(square, 4),
                       marker_length=round(0.75 * square, 4), dictionary="DICT_5X5_100")
    x = camera.R_world_cam[:, 0] - (camera.R_world_cam[:, 0] @ n) * n
    x /= np.linalg.norm(x)
    z = -n
    R = np.column_stack([x, np.cross(z, x), z])
    half = np.array([4 * spec.square_length, 3 * spec.square_length, 0.0])
    return spec, BoardPose(R_world_board=R, p_world_board=centre - R @ half)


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


#: Joint angles (shoulder, elbow) [rad] at which the arms are parked, in turn, for the
#: arm-marker route: known configurations (encoders read them exactly), chosen so that the
#: markers do not lie on one line and spread over the image.
PARK_Q = ((0.9, -1.6), (2.3, 1.5), (0.3, 1.3), (1.6, -0.6))


def _marker_corners(
    frame: NDArray[np.uint8], rectifier: Rectifier, detector: ArucoMarkerDetector,
    layout: MarkerLayout, cells: int,
) -> dict[int, NDArray[np.float64]]:
    """Edge-refined corners (4, 2) of every marker seen, in the rectified canvas [px], by id."""
    image = rectifier.rectify(frame)
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    out = {}
    for det in detector.detect(image):
        if det.marker_id not in layout.by_id:
            continue
        c = refine_square_corners(cast(NDArray[np.uint8], gray), det.corners, det.side_px / cells)
        if c is not None:
            out[det.marker_id] = c
    return out


#: Corner accuracy of edge-refined marker corners [px rms per corner], measured against their true
#: projection in frames rectified with the true lens (pot_carry overhead, 640 x 480: 0.03-0.05 px
#: on the base markers, 0.045-0.07 px over all markers, with and without k1 = -0.2). The
#: residuals of a route underestimate it where the pose absorbs part of the error (the weak
#: rotation of the base route), so each route is also reported at this noise.
CORNER_SIGMA_PX = 0.05


def _solve_route(points: list[NDArray[np.float64]], pixels: list[NDArray[np.float64]],
                 camera: CameraModel) -> dict[str, Any]:
    """Camera pose and its covariance from corners at known world positions (pinhole canvas).

    ``uncertainty`` scales the covariance with the residuals' own noise estimate (what a real
    cell can compute); ``uncertainty_at_corner_sigma`` with :data:`CORNER_SIGMA_PX`.
    """
    P, uv = np.vstack(points), np.vstack(pixels)
    if P.shape[0] < 4:
        raise CalibrationError(f"the camera pose needs 4 or more points; got {P.shape[0]}")
    R, p = pose_from_points(P, uv, camera.K, np.zeros(5))
    return {
        "R_world_cam": R, "p_world_cam": p, "points": int(P.shape[0]),
        "uncertainty": pose_uncertainty(P, uv, camera.K, R, p).as_dict(),
        "uncertainty_at_corner_sigma": pose_uncertainty(P, uv, camera.K, R, p,
                                                        sigma_px=CORNER_SIGMA_PX).as_dict(),
    }


def _marker_routes(
    stage: _Stage, K: NDArray[np.float64], dist: NDArray[np.float64]
) -> dict[str, dict[str, Any]]:
    """Camera pose from scene markers at known world positions (two routes).

    Every frame is rectified with the calibrated lens (``K``, ``dist``) onto an ideal pinhole
    canvas, markers are detected there and their corners refined on the rendered edges
    (:func:`~visionsync.sensing.edges.refine_square_corners`); each corner's world position
    follows from the marker's site pose and side.

    * ``base_markers``: the corners of the arm-base markers (fixed to the world), accumulated
      over the frames of the start-up sequence (parked arms, then each :data:`PARK_Q`
      configuration): per corner the median over the frames where the marker was found, so a
      frame where a moving arm covers a base does not spoil it. ``corner_scatter_px`` is the
      largest deviation of a frame from that median (zero for an unoccluded base in a
      deterministic renderer: accumulating removes noise, not the corners' bias).
    * ``arm_markers``: the base corners plus the corners of every arm marker, with the arms
      parked in turn at the known joint configurations :data:`PARK_Q`.

    Each route reports the PnP covariance (``uncertainty``), scaled by the a-posteriori pixel
    noise of its own residuals.
    """
    m, d = stage.model, stage.data
    layout = MarkerLayout(m, d)
    if not layout.markers:
        raise CalibrationError("the scene has no ArUco markers for the marker routes")
    detector = ArucoMarkerDetector(layout.dictionary, ids=set(layout.by_id))
    cells = int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, layout.dictionary)).markerSize) + 2
    calibrated = CameraModel(stage.truth.name, stage.truth.width, stage.truth.height, K, dist,
                             np.eye(3), np.zeros(3))
    rectifier = Rectifier(calibrated)
    canvas = rectifier.pinhole
    base = [mk for mk in layout.markers if mk.point.endswith("/base")]
    on_arm = [mk for mk in layout.markers if any(mk.point.startswith(f"{a}/") for a in layout.arms)]
    moving = [mk for mk in on_arm if mk not in base]

    base_seen: dict[int, list[NDArray[np.float64]]] = {mk.marker_id: [] for mk in base}
    arm_pts: list[NDArray[np.float64]] = []
    arm_pix: list[NDArray[np.float64]] = []
    qpos0 = d.qpos.copy()
    frames = 0
    try:
        for park in (None, *PARK_Q):
            if park is not None:
                for arm in layout.arms:
                    for joint, q in zip(("shoulder", "elbow"), park, strict=True):
                        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{arm}/{joint}")
                        d.qpos[m.jnt_qposadr[j]] = q
            mujoco.mj_kinematics(m, d)
            seen = _marker_corners(stage.renderer.render(d), rectifier, detector, layout, cells)
            frames += 1
            for mk in base:
                if mk.marker_id in seen:
                    base_seen[mk.marker_id].append(seen[mk.marker_id])
            if park is None:
                continue
            for mk in moving:
                if mk.marker_id in seen:
                    arm_pts.append(mk.corners_world(d))
                    arm_pix.append(seen[mk.marker_id])
    finally:
        d.qpos[:] = qpos0
        mujoco.mj_kinematics(m, d)

    base_pts, base_pix, scatter = [], [], 0.0
    for mk in base:
        obs = base_seen[mk.marker_id]
        if obs:
            med = np.median(np.array(obs), axis=0)
            scatter = max(scatter, float(np.max(np.linalg.norm(np.array(obs) - med, axis=2))))
            base_pts.append(mk.corners_world(d))
            base_pix.append(med)
    out: dict[str, dict[str, Any]] = {}
    try:
        out["base_markers"] = _solve_route(base_pts, base_pix, canvas) if base_pts else {
            "error": f"no base marker seen by camera {stage.truth.name!r}"}
        if base_pts:
            out["base_markers"].update(
                frames=frames, markers=len(base_pts), corner_scatter_px=scatter,
                frames_per_marker=[len(base_seen[mk.marker_id]) for mk in base])
    except CalibrationError as exc:
        out["base_markers"] = {"error": str(exc)}
    try:
        out["arm_markers"] = _solve_route(base_pts + arm_pts, base_pix + arm_pix, canvas)
        out["arm_markers"]["configurations"] = len(PARK_Q)
    except (CalibrationError, ValueError) as exc:
        out["arm_markers"] = {"error": str(exc)}
    return out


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
    target = CharucoTarget(cfg.board)
    stage = _Stage(cfg, target)
    try:
        truth = stage.truth
        rng = np.random.default_rng(cfg.seed)
        poses = plan_views(truth, cfg.board, cfg.views, rng, max_tilt_deg=cfg.max_tilt_deg)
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
        intr = calibrate_intrinsics(detections, (cfg.width, cfg.height), collinear,
                                    min_views=cfg.min_views)
        t_intr = time.perf_counter() - t0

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
            routes.update(_marker_routes(stage, intr.K, intr.dist))
        except CalibrationError as exc:
            routes["base_markers"] = {"error": str(exc)}
        for name, r in routes.items():
            if "error" in r:
                log.warning("%s extrinsics unavailable: %s", name, r["error"])
    finally:
        stage.close()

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
    est = CameraModel(name=cfg.camera, width=cfg.width, height=cfg.height, K=intr.K,
                      dist=intr.dist, R_world_cam=routes["board"]["R_world_cam"],
                      p_world_cam=routes["board"]["p_world_cam"])
    scene_name = Path(cfg.scene).stem
    meta: dict[str, object] = {
        "produced_by": "visionsync calibrate",
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "scene": scene_name,
        "views_requested": cfg.views,
        "views_used": int(intr.used.size),
        "seed": cfg.seed,
        "board": cfg.board.to_dict(),
        "rms_px": intr.rms_px,
        "per_view_rms_px": intr.per_view_rms_px.tolist(),
        "applied_distortion": list(cfg.dist),
        "extrinsics_route": "board",
    }
    calibration = CameraCalibration(camera=est, has_pose=True, meta=meta)
    paths: list[Path] = []
    out = cfg.out or CALIBRATION_DIR / default_calibration_name(scene_name, cfg.camera)
    if cfg.write:
        paths = write_calibration(calibration, out, fmt=cfg.fmt)
        if cfg.figure:
            from visionsync.experiment.calibration_plot import coverage_figure

            fig_path = out.with_name(out.stem + "_coverage.png")
            coverage_figure(detections, intr, (cfg.width, cfg.height), fig_path,
                            title=f"{scene_name} / {cfg.camera}: {intr.used.size} views, "
                                  f"RMS {intr.rms_px:.3f} px")
            paths.append(fig_path)

    check = None
    if cfg.check_poses > 0:
        from visionsync.experiment.calibration_check import compare_camera_models

        check = compare_camera_models(cfg.scene, cfg.camera, {"calibrated": est}, dist=cfg.dist,
                                      n_poses=cfg.check_poses, seed=cfg.seed)

    report: dict[str, Any] = {
        "scene": scene_name,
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
    return CalibrationRun(report, calibration, intr, detections, paths)
