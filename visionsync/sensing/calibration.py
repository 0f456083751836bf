"""Camera calibration from ChArUco views: intrinsics, lens distortion and camera pose.

* :func:`plan_views` chooses board poses that cover the image and tilt in several directions.
* :func:`check_pose_diversity` rejects a degenerate set (all fronto-parallel: Zhang's method then
  cannot separate the focal length from the board's distance).
* :func:`calibrate_intrinsics` runs ``cv2.calibrateCamera`` on the detected corners, rejecting
  views with too few or collinear corners and views whose reprojection error is an outlier.
* :func:`pose_from_board` / :func:`pose_from_points` give the camera's pose in the world from a
  board at a known world pose, or from points (marker centres) at known world positions.
* :class:`CameraCalibration` is what a calibration file holds; :func:`write_calibration` writes it
  as OpenCV FileStorage YAML and (optionally) ROS ``camera_info`` YAML, :func:`read_calibration`
  reads both back losslessly, and :func:`load_camera_model` picks the ground-truth or calibrated
  model for the vision pipeline.

Poses: ``R_a_b`` rotates frame-b coordinates into frame a, ``p_a_b`` is b's origin in a. The
camera frame is OpenCV's (x right, y down, z forward).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, cast

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync import paths as _paths
from visionsync.errors import CalibrationError, ConfigError
from visionsync.sensing.camera import CameraModel
from visionsync.sensing.charuco import BoardDetection, CharucoSpec

__all__ = [
    "BoardPose",
    "IntrinsicCalibration",
    "CameraCalibration",
    "plan_views",
    "check_pose_diversity",
    "calibrate_intrinsics",
    "pose_from_board",
    "pose_from_points",
    "PoseUncertainty",
    "pose_uncertainty",
    "rotation_error_deg",
    "write_calibration",
    "read_calibration",
    "load_camera_model",
    "CALIBRATION_DIR",
]

log = logging.getLogger(__name__)

#: Where calibration files are kept (``calibration/`` at the repository root).
CALIBRATION_DIR = _paths.CALIBRATION_DIR  # the repository's calibration/ or the installed copy

#: Fewest chessboard corners a view needs to enter the calibration.
MIN_CORNERS = 8
#: Relative depth variation across the board below which a view counts as fronto-parallel.
FRONTO_PARALLEL_DEPTH_RATIO = 0.01


@dataclass(frozen=True)
class BoardPose:
    """Pose of the board frame in the world.

    Attributes:
        R_world_board: orientation, shape (3, 3).
        p_world_board: origin (outer corner of the first square), shape (3,), [m].
    """

    R_world_board: NDArray[np.float64]
    p_world_board: NDArray[np.float64]

    def quat_wxyz(self) -> NDArray[np.float64]:
        """Orientation as a MuJoCo quaternion (w, x, y, z), shape (4,)."""
        import mujoco

        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(self.R_world_board).reshape(-1))
        return q


def _rot(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    R, _ = cv2.Rodrigues(np.asarray(axis, dtype=float).reshape(3) * angle)
    return cast(NDArray[np.float64], R)  # float64 in, float64 out


def rotation_error_deg(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle of the rotation between two orientations, [deg]."""
    R = np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return math.degrees(math.acos(c))


def plan_views(
    camera: CameraModel,
    board: CharucoSpec,
    n: int,
    rng: np.random.Generator,
    max_tilt_deg: float = 30.0,
    fill: tuple[float, float] = (0.5, 0.8),
    spread: float = 0.28,
) -> list[BoardPose]:
    """``n`` board poses that cover the image of ``camera`` and tilt in several directions.

    View ``i`` puts the board centre on the ray of a point of a 3 x 3 grid over the image
    (jittered), at the distance where the board spans a fraction ``fill`` of the image width,
    tilted by 60-100 % of ``max_tilt_deg`` about an in-plane axis whose direction turns by the
    golden angle from view to view, and turned in its plane by up to +-30 deg.
    ``max_tilt_deg = 0`` gives fronto-parallel views (a degenerate set, for tests).

    Args:
        camera: the camera's nominal model (the pose an operator sees in a live image).
        board: board layout.
        n: number of views.
        rng: the random source (seeded by the caller).
        max_tilt_deg: largest tilt of the board out of the image plane [deg].
        fill: range of the board's width over the image width.
        spread: offset of the outer grid points from the image centre, as a fraction of the
            image size.
    """
    if n < 1:
        raise ConfigError(f"the number of views must be positive; got {n}")
    width_m = board.squares_x * board.square_length
    height_m = board.squares_y * board.square_length
    centre_board = np.array([width_m / 2, height_m / 2, 0.0])
    fx = camera.K[0, 0]
    ticks = (0.5 - spread, 0.5, 0.5 + spread)
    grid = [(gx, gy) for gy in ticks for gx in ticks]
    golden = math.pi * (3.0 - math.sqrt(5.0))
    poses = []
    for i in range(n):
        gx, gy = grid[i % len(grid)]
        u = (gx + rng.uniform(-0.06, 0.06)) * camera.width
        v = (gy + rng.uniform(-0.06, 0.06)) * camera.height
        frac = rng.uniform(*fill)
        depth = fx * width_m / (frac * camera.width)
        xn = (np.array([u, v]) - camera.K[:2, 2]) / np.diag(camera.K)[:2]
        p_cam_centre = depth * np.array([xn[0], xn[1], 1.0])
        phi = i * golden
        tilt = math.radians(max_tilt_deg) * rng.uniform(0.6, 1.0)
        psi = math.radians(rng.uniform(-30.0, 30.0))
        R_cam_board = _rot([math.cos(phi), math.sin(phi), 0.0], tilt) @ _rot([0, 0, 1], psi)
        p_cam_board = p_cam_centre - R_cam_board @ centre_board
        poses.append(BoardPose(
            R_world_board=camera.R_world_cam @ R_cam_board,
            p_world_board=camera.p_world_cam + camera.R_world_cam @ p_cam_board,
        ))
    return poses


def _depth_ratio(det: BoardDetection) -> tuple[float, NDArray[np.float64]]:
    """Relative depth variation across the detected corners, from the board-to-image homography.

    With ``H`` mapping board (x, y) to pixels, ``w = h31 x + h32 y + h33`` is proportional to the
    depth of each corner (pinhole: w = Z / Z_ref), whatever the intrinsics. Returns the largest
    ``|w / mean(w) - 1|`` and the depth gradient direction (normalised w gradient, shape (2,),
    [1/m]).
    """
    H, _ = cv2.findHomography(det.points_board[:, :2], det.pixels, 0)
    if H is None:
        return 0.0, np.zeros(2)
    h = cast(NDArray[np.float64], H)  # findHomography returns float64
    w = det.points_board[:, :2] @ h[2, :2] + h[2, 2]
    mean = float(np.mean(w))
    return float(np.max(np.abs(w / mean - 1.0))), h[2, :2] / mean


def check_pose_diversity(detections: Sequence[BoardDetection]) -> None:
    """Raise if the views cannot determine the focal lengths.

    Zhang's planar calibration needs the board tilted relative to the image plane: a
    fronto-parallel board images as a similarity, and focal length and distance trade off
    exactly. The focal lengths also need tilts about two different axes.

    Raises:
        CalibrationError: all views fronto-parallel, or all tilted about one axis only.
    """
    ratios, grads = [], []
    for det in detections:
        if det.count >= 4:
            r, g = _depth_ratio(det)
            ratios.append(r)
            grads.append(g)
    if not ratios:
        return
    tilted = [g for r, g in zip(ratios, grads, strict=True) if r >= FRONTO_PARALLEL_DEPTH_RATIO]
    if not tilted:
        raise CalibrationError(
            f"degenerate views: all {len(ratios)} views are fronto-parallel (the depth varies by "
            f"at most {100 * max(ratios):.2f} % across the board), so the focal length is "
            "unobservable; tilt the board by 10 deg or more about at least two axes"
        )
    G = np.array(tilted)
    G /= np.linalg.norm(G, axis=1, keepdims=True)
    eig = np.linalg.eigvalsh(G.T @ G / len(G))
    if eig[0] < 0.02:
        raise CalibrationError(
            f"degenerate views: the {len(tilted)} tilted views all tilt about one axis, so one "
            "focal length is unobservable; tilt the board about a second axis as well"
        )


@dataclass(frozen=True)
class IntrinsicCalibration:
    """Result of :func:`calibrate_intrinsics`.

    Attributes:
        K: intrinsic matrix, shape (3, 3), [px].
        dist: (k1, k2, p1, p2, k3), shape (5,).
        width, height: image size [px].
        rms_px: RMS reprojection error over all corners of the used views [px].
        used: indices of the views used, shape (V,).
        per_view_rms_px: RMS reprojection error of each used view, shape (V,), [px].
        rejected: view index -> why it was left out.
        std_intrinsics: standard deviations of (fx, fy, cx, cy, k1, k2, p1, p2, k3), shape (9,).
        R_cam_board: board orientation of each used view, shape (V, 3, 3).
        p_cam_board: board origin of each used view, shape (V, 3), [m].
    """

    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    width: int
    height: int
    rms_px: float
    used: NDArray[np.int64]
    per_view_rms_px: NDArray[np.float64]
    rejected: dict[int, str] = field(default_factory=dict)
    std_intrinsics: NDArray[np.float64] = field(default_factory=lambda: np.zeros(9))
    R_cam_board: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3, 3)))
    p_cam_board: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))


def calibrate_intrinsics(
    detections: Sequence[BoardDetection],
    image_size: tuple[int, int],
    collinear: Sequence[bool] | None = None,
    min_views: int = 8,
    outlier_factor: float = 3.0,
    outlier_floor_px: float = 0.5,
) -> IntrinsicCalibration:
    """Intrinsics and distortion from ChArUco detections (``cv2.calibrateCamera``).

    Views are rejected when they have fewer than :data:`MIN_CORNERS` corners, when their corners
    are collinear, or, after a first solve, when their RMS error exceeds
    ``max(outlier_factor * median, outlier_floor_px)`` (then the solve is repeated).

    Args:
        detections: one detection per view (zero corners when the board was not found).
        image_size: (width, height) [px].
        collinear: per view, whether its corners lie on one line
            (``board.checkCharucoCornersCollinear``).
        min_views: fewest usable views accepted.

    Raises:
        CalibrationError: the board was never seen, too few usable views (the message counts
            them and gives the reasons of the others), or a degenerate set of poses.
    """
    width, height = image_size
    rejected: dict[int, str] = {}
    usable = []
    for i, det in enumerate(detections):
        if det.count == 0:
            rejected[i] = "board not found"
        elif det.count < MIN_CORNERS:
            rejected[i] = f"only {det.count} corners (need {MIN_CORNERS})"
        elif collinear is not None and collinear[i]:
            rejected[i] = "corners collinear"
        else:
            usable.append(i)
    if all(det.count == 0 for det in detections):
        raise CalibrationError(
            f"the board was never visible: no corner found in any of the {len(detections)} views; "
            "check that the board lies in the camera's field of view and is lit"
        )
    _require_views(usable, rejected, len(detections), min_views)
    check_pose_diversity([detections[i] for i in usable])

    flags = 0
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    for _ in range(4):
        obj = [detections[i].points_board.astype(np.float32) for i in usable]
        img = [detections[i].pixels.astype(np.float32).reshape(-1, 1, 2) for i in usable]
        # The stubs require cameraMatrix / distCoeffs; None (OpenCV allocates them) is valid.
        rms, K, dist, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
            obj, img, (width, height), None, None, flags=flags, criteria=criteria
        )
        per_view = np.asarray(per_view, dtype=float).reshape(-1)
        limit = max(outlier_factor * float(np.median(per_view)), outlier_floor_px)
        bad = [usable[k] for k in np.flatnonzero(per_view > limit)]
        if not bad:
            break
        for i in bad:
            k = usable.index(i)
            rejected[i] = f"reprojection error {per_view[k]:.2f} px > {limit:.2f} px"
        usable = [i for i in usable if i not in bad]
        _require_views(usable, rejected, len(detections), min_views)
    std = np.asarray(std_in, dtype=float).reshape(-1)[:9]
    rel_f = std[:2] / np.diag(K)[:2]
    if not np.all(np.isfinite(rel_f)) or np.max(rel_f) > 0.01:
        raise CalibrationError(
            f"degenerate views: the focal length is poorly determined (sigma fx = "
            f"{100 * rel_f[0]:.2f} %, fy = {100 * rel_f[1]:.2f} %); add views with the board "
            "tilted about two axes"
        )
    R = np.array([cv2.Rodrigues(r)[0] for r in rvecs])
    return IntrinsicCalibration(
        K=np.asarray(K, dtype=float),
        dist=np.asarray(dist, dtype=float).reshape(-1)[:5],
        width=width,
        height=height,
        rms_px=float(rms),
        used=np.asarray(usable, dtype=np.int64),
        per_view_rms_px=per_view,
        rejected=rejected,
        std_intrinsics=std,
        R_cam_board=R,
        p_cam_board=np.asarray(tvecs, dtype=float).reshape(-1, 3),
    )


def _require_views(usable: list[int], rejected: dict[int, str], total: int, need: int) -> None:
    if len(usable) >= need:
        return
    reasons: dict[str, list[int]] = {}
    for i, why in sorted(rejected.items()):
        key = why.split(" (")[0] if why.startswith("only") else why
        key = "reprojection error above the outlier limit" if why.startswith("reproj") else key
        key = "too few corners" if why.startswith("only") else key
        reasons.setdefault(key, []).append(i)
    listed = "; ".join(f"{k}: views {', '.join(map(str, v))}" for k, v in reasons.items())
    raise CalibrationError(
        f"too few usable views: {len(usable)} of {total} usable, {need} needed; rejected: "
        f"{listed or 'none'}"
    )


def pose_from_points(
    points_world: ArrayLike, pixels: ArrayLike, K: ArrayLike, dist: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera pose in the world from points at known world positions and their pixels.

    ``cv2.solvePnP`` with ``SOLVEPNP_SQPNP`` (globally optimal, any configuration of 4 or more
    points, near-coplanar included, where the DLT start of ``SOLVEPNP_ITERATIVE`` can land in a
    wrong minimum), refined by ``cv2.solvePnPRefineLM``.

    Returns:
        ``(R_world_cam, p_world_cam)``, shapes (3, 3) and (3,), [m].

    Raises:
        CalibrationError: fewer than 4 points or no solution.
    """
    P = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if P.shape[0] < 4 or P.shape[0] != uv.shape[0]:
        raise CalibrationError(
            f"the camera pose needs 4 or more points with pixels; got {P.shape[0]} points and "
            f"{uv.shape[0]} pixels"
        )
    K = np.asarray(K, dtype=np.float64)
    d = np.asarray(dist, dtype=np.float64).reshape(-1)
    ok, rvec, tvec = cv2.solvePnP(P, uv, K, d, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise CalibrationError("solvePnP found no camera pose for the given points")
    rvec, tvec = cv2.solvePnPRefineLM(P, uv, K, d, rvec, tvec)
    R_cam_world = cast(NDArray[np.float64], cv2.Rodrigues(rvec)[0])  # float64 in, float64 out
    R_world_cam = R_cam_world.T
    return R_world_cam, -R_world_cam @ tvec.reshape(3)


@dataclass(frozen=True)
class PoseUncertainty:
    """First-order uncertainty of a camera pose from PnP (Gauss-Newton covariance).

    Perturbations: camera position ``dp`` in the world [m] and a small rotation ``dtheta`` of the
    camera about its own (OpenCV) axes [rad], ``R' = R_world_cam exp([dtheta]x)``.

    Attributes:
        sigma_px: pixel noise the covariance is scaled with (per coordinate) [px].
        reprojection_rms_px: RMS reprojection residual per coordinate [px].
        dof: residual degrees of freedom (2 N - 6).
        covariance: of (dp, dtheta), shape (6, 6), [m^2, m rad, rad^2].
        sigma_position_mm: 1-sigma of the camera position along the world axes, shape (3,), [mm].
        sigma_orientation_deg: 1-sigma of the rotation about the camera axes, shape (3,), [deg].
        weakest_axis_world: unit axis (world) of the worst-determined rotation, shape (3,).
        sigma_weakest_deg: 1-sigma of the rotation about that axis [deg].
    """

    sigma_px: float
    reprojection_rms_px: float
    dof: int
    covariance: NDArray[np.float64]
    sigma_position_mm: NDArray[np.float64]
    sigma_orientation_deg: NDArray[np.float64]
    weakest_axis_world: NDArray[np.float64]
    sigma_weakest_deg: float

    def as_dict(self) -> dict[str, object]:
        """Plain values for a JSON report."""
        return {
            "sigma_px": self.sigma_px,
            "reprojection_rms_px": self.reprojection_rms_px,
            "dof": self.dof,
            "sigma_position_mm": self.sigma_position_mm.tolist(),
            "sigma_position_mm_norm": float(np.linalg.norm(self.sigma_position_mm)),
            "sigma_orientation_deg": self.sigma_orientation_deg.tolist(),
            "weakest_rotation_axis_world": self.weakest_axis_world.tolist(),
            "sigma_weakest_rotation_deg": self.sigma_weakest_deg,
        }


def pose_uncertainty(
    points_world: ArrayLike, pixels: ArrayLike, K: ArrayLike, R_world_cam: ArrayLike,
    p_world_cam: ArrayLike, sigma_px: float | None = None, step: float = 1e-7,
) -> PoseUncertainty:
    """Covariance of a PnP camera pose: ``sigma^2 (J^T J)^-1`` with ``J = d pixels / d pose``.

    ``J`` is taken by central differences of the ideal pinhole projection (undistorted pixels).
    Without ``sigma_px`` the noise is estimated from the residuals, ``sigma^2 = sum r^2 / (2N - 6)``
    (the a-posteriori variance of least squares; with a deterministic renderer the residuals are
    the corner errors that do not look like a pose change, bias included).

    Raises:
        CalibrationError: fewer than 4 points.
    """
    P = np.asarray(points_world, dtype=float).reshape(-1, 3)
    uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
    if P.shape[0] < 4 or P.shape[0] != uv.shape[0]:
        raise CalibrationError(f"the pose covariance needs 4 or more points with pixels; got "
                               f"{P.shape[0]} points and {uv.shape[0]} pixels")
    K = np.asarray(K, dtype=float)
    R0 = np.asarray(R_world_cam, dtype=float)
    p0 = np.asarray(p_world_cam, dtype=float).reshape(3)

    def project(x: NDArray[np.float64]) -> NDArray[np.float64]:
        R = R0 @ _rot(x[3:], 1.0) if np.any(x[3:]) else R0
        pc = (P - (p0 + x[:3])) @ R
        return (pc[:, :2] / pc[:, 2:3] @ K[:2, :2].T + K[:2, 2]).reshape(-1)

    J = np.empty((2 * P.shape[0], 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = step
        J[:, i] = (project(e) - project(-e)) / (2 * step)
    r = uv.reshape(-1) - project(np.zeros(6))
    dof = 2 * P.shape[0] - 6
    rms = float(np.sqrt(np.mean(r**2)))
    if sigma_px is None:
        sigma_px = float(np.sqrt(np.sum(r**2) / dof)) if dof > 0 else float("nan")
    cov = cast(NDArray[np.float64], np.linalg.inv(J.T @ J) * sigma_px**2)  # stubs: floating[Any]
    w, V = np.linalg.eigh(cov[3:, 3:])
    axis = R0 @ V[:, -1]
    axis = axis * np.sign(axis[np.argmax(np.abs(axis))])
    return PoseUncertainty(
        sigma_px=float(sigma_px),
        reprojection_rms_px=rms,
        dof=dof,
        covariance=cov,
        sigma_position_mm=1e3 * np.sqrt(np.diag(cov)[:3]),
        sigma_orientation_deg=np.degrees(np.sqrt(np.diag(cov)[3:])),
        weakest_axis_world=axis,
        sigma_weakest_deg=float(np.degrees(np.sqrt(w[-1]))),
    )


def pose_from_board(
    detection: BoardDetection, board_pose: BoardPose, K: ArrayLike, dist: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera pose in the world from the board seen at a known world pose.

    Returns:
        ``(R_world_cam, p_world_cam)``, shapes (3, 3) and (3,), [m].

    Raises:
        CalibrationError: the board was not seen, or too few corners.
    """
    if detection.count < MIN_CORNERS:
        raise CalibrationError(
            f"the board at its known pose shows {detection.count} corners; {MIN_CORNERS} needed"
        )
    points_world = detection.points_board @ board_pose.R_world_board.T + board_pose.p_world_board
    return pose_from_points(points_world, detection.pixels, K, dist)


# --------------------------------------------------------------------------- files
@dataclass(frozen=True)
class CameraCalibration:
    """Contents of a calibration file.

    Attributes:
        camera: the calibrated model (intrinsics, distortion and, when known, pose).
        has_pose: whether the file holds the camera's pose (ROS ``camera_info`` does not).
        meta: how it was produced (scene, board, views, date, RMS ...), plain values.
    """

    camera: CameraModel
    has_pose: bool = True
    meta: dict[str, object] = field(default_factory=dict)


Format = Literal["opencv", "ros", "both"]


def _ros_path(path: Path) -> Path:
    return path.with_name(path.stem + ".ros.yaml")


def write_calibration(
    calibration: CameraCalibration, path: Path, fmt: Format = "both"
) -> list[Path]:
    """Write ``calibration`` to ``path`` (OpenCV FileStorage YAML) and/or ``<stem>.ros.yaml``.

    The write is atomic (a temporary file renamed). Doubles are written with 17 significant
    digits, so :func:`read_calibration` returns exactly the same numbers.

    Returns:
        The paths written.
    """
    if fmt not in ("opencv", "ros", "both"):
        raise ConfigError(f"unknown calibration format {fmt!r}; valid: opencv, ros, both")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    written = []
    cam = calibration.camera
    if fmt in ("opencv", "both"):
        tmp = path.with_name(path.name + ".tmp.yaml")
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        fs.write("camera_name", cam.name)
        fs.write("image_width", int(cam.width))
        fs.write("image_height", int(cam.height))
        fs.write("camera_matrix", np.asarray(cam.K, dtype=np.float64))
        fs.write("distortion_model", "plumb_bob")
        fs.write("distortion_coefficients", np.asarray(cam.dist, dtype=np.float64).reshape(1, 5))
        if calibration.has_pose:
            fs.write("R_world_cam", np.asarray(cam.R_world_cam, dtype=np.float64))
            fs.write("p_world_cam", np.asarray(cam.p_world_cam, dtype=np.float64).reshape(3, 1))
        fs.startWriteStruct("meta", cv2.FileNode_MAP)
        for key, value in calibration.meta.items():
            _write_value(fs, key, value)
        fs.endWriteStruct()
        fs.release()
        tmp.replace(path)
        written.append(path)
    if fmt in ("ros", "both"):
        ros = _ros_path(path) if fmt == "both" else path
        tmp = ros.with_name(ros.name + ".tmp")
        tmp.write_text(_ros_text(cam))
        tmp.replace(ros)
        written.append(ros)
    return written


def _write_value(fs: cv2.FileStorage, key: str, value: object) -> None:
    if isinstance(value, dict):
        fs.startWriteStruct(key, cv2.FileNode_MAP)
        for k, v in value.items():
            _write_value(fs, str(k), v)
        fs.endWriteStruct()
    elif isinstance(value, bool):
        fs.write(key, int(value))
    elif isinstance(value, (int, float, str)):
        fs.write(key, value)
    elif isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value, dtype=np.float64)
        fs.write(key, arr.reshape(1, -1) if arr.ndim <= 1 else arr)
    else:
        kind = type(value).__name__
        raise ConfigError(f"calibration metadata {key!r} has unsupported type {kind}")


def _fmt(values: ArrayLike) -> str:
    return ", ".join(repr(float(v)) for v in np.asarray(values, dtype=float).reshape(-1))


def _ros_text(cam: CameraModel) -> str:
    P = np.hstack([cam.K, np.zeros((3, 1))])
    return (
        f"image_width: {cam.width}\n"
        f"image_height: {cam.height}\n"
        f"camera_name: {cam.name}\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{_fmt(cam.K)}]\n"
        "distortion_model: plumb_bob\n"
        f"distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{_fmt(cam.dist)}]\n"
        f"rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [{_fmt(np.eye(3))}]\n"
        f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: [{_fmt(P)}]\n"
    )


def _read_matrix(
    fs: cv2.FileStorage, key: str, shape: tuple[int, int], path: Path
) -> NDArray[np.float64]:
    node = fs.getNode(key)
    if node.empty():
        raise CalibrationError(f"calibration file {str(path)!r} lacks {key!r}")
    if node.isMap() and node.getNode("dt").empty():  # ROS layout: rows, cols, data
        data = node.getNode("data")
        values = [data.at(i).real() for i in range(data.size())]
        arr = np.array(values, dtype=np.float64)
    else:
        mat = node.mat()
        if mat is None:
            raise CalibrationError(f"calibration file {str(path)!r}: {key!r} is not a matrix")
        arr = np.asarray(mat, dtype=np.float64)
    if arr.size != shape[0] * shape[1]:
        raise CalibrationError(
            f"calibration file {str(path)!r}: {key!r} has {arr.size} values; expected "
            f"{shape[0]}x{shape[1]}"
        )
    return arr.reshape(shape)


def _read_value(node: cv2.FileNode) -> object:
    if node.isMap():
        if not node.getNode("dt").empty():
            return np.asarray(node.mat(), dtype=float).reshape(-1).tolist()
        return {k: _read_value(node.getNode(k)) for k in node.keys()}
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    if node.isSeq():
        return [_read_value(node.at(i)) for i in range(node.size())]
    return None


def read_calibration(path: Path | str) -> CameraCalibration:
    """Read a calibration file written by :func:`write_calibration` (either layout).

    Raises:
        CalibrationError: the file is missing, is not YAML OpenCV can parse, or lacks or
            malforms a field (the message names the file and the field).
    """
    path = Path(path)
    if not path.is_file():
        listed = sorted(p.name for p in CALIBRATION_DIR.glob("*.yaml"))
        raise CalibrationError(
            f"calibration file {str(path)!r} does not exist; files in {CALIBRATION_DIR}: "
            f"{', '.join(listed) or 'none'}"
        )
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        ok = fs.isOpened()
    except (cv2.error, SystemError) as exc:  # OpenCV's parser raises SystemError from Python
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"calibration file {str(path)!r} is malformed YAML: {first}") from exc
    if not ok:
        raise CalibrationError(f"calibration file {str(path)!r} cannot be parsed as YAML")
    try:
        name = fs.getNode("camera_name").string() or path.stem
        w_node, h_node = fs.getNode("image_width"), fs.getNode("image_height")
        if w_node.empty() or h_node.empty() or not (w_node.isInt() and h_node.isInt()):
            raise CalibrationError(
                f"calibration file {str(path)!r} lacks integer image_width / image_height"
            )
        width, height = int(w_node.real()), int(h_node.real())
        K = _read_matrix(fs, "camera_matrix", (3, 3), path)
        dist = _read_matrix(fs, "distortion_coefficients", (1, 5), path).reshape(5)
        model = fs.getNode("distortion_model")
        if not model.empty() and model.string() != "plumb_bob":
            raise CalibrationError(
                f"calibration file {str(path)!r}: distortion_model {model.string()!r} is not "
                "supported; valid: plumb_bob"
            )
        has_pose = not fs.getNode("R_world_cam").empty()
        if has_pose:
            R = _read_matrix(fs, "R_world_cam", (3, 3), path)
            p = _read_matrix(fs, "p_world_cam", (3, 1), path).reshape(3)
        else:
            R, p = np.eye(3), np.zeros(3)
        meta_node = fs.getNode("meta")
        meta = _read_value(meta_node) if not meta_node.empty() else {}
    finally:
        fs.release()
    if not (np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0 and np.all(np.isfinite(dist))):
        raise CalibrationError(f"calibration file {str(path)!r}: camera_matrix is not valid")
    try:
        camera = CameraModel(name=name, width=width, height=height, K=K,
                             dist=dist, R_world_cam=R, p_world_cam=p)
    except ConfigError as exc:
        raise CalibrationError(f"calibration file {str(path)!r}: {exc}") from exc
    return CameraCalibration(camera=camera, has_pose=has_pose,
                             meta=meta if isinstance(meta, dict) else {})


def load_camera_model(
    source: str | Path,
    truth: CameraModel,
    calibration_dir: Path = CALIBRATION_DIR,
    scene: str | None = None,
) -> CameraModel:
    """The camera model the vision pipeline uses.

    Args:
        source: ``"truth"`` (MuJoCo's camera with the configured lens distortion), ``"auto"``
            (the calibration file ``<scene>_<camera>.yaml`` when present, else truth),
            ``"calibration"`` (that file, which must exist) or the path of a calibration file.
        truth: the ground-truth model (name and image size are checked against the file).
        calibration_dir: where ``"auto"`` and ``"calibration"`` look.
        scene: scene name, for the default file name.

    Raises:
        CalibrationError: missing or malformed file, a file without the camera pose, or one whose
            image size or camera name does not match the camera.
    """
    src = str(source)
    if src == "truth":
        return truth
    default = Path(calibration_dir) / default_calibration_name(scene or "scene", truth.name)
    if src == "auto":
        if not default.is_file():
            log.info("no calibration file %s; using the ground-truth camera model", default)
            return truth
        path = default
    elif src == "calibration":
        path = default
    else:
        path = Path(src)
    calib = read_calibration(path)
    cam = calib.camera
    if (cam.width, cam.height) != (truth.width, truth.height):
        raise CalibrationError(
            f"calibration file {str(path)!r} is for a {cam.width}x{cam.height} image but camera "
            f"{truth.name!r} renders {truth.width}x{truth.height}; recalibrate at that size"
        )
    if cam.name != truth.name:
        raise CalibrationError(
            f"calibration file {str(path)!r} is for camera {cam.name!r}, not {truth.name!r}"
        )
    if not calib.has_pose:
        raise CalibrationError(
            f"calibration file {str(path)!r} holds intrinsics only (ROS camera_info layout); the "
            "vision pipeline also needs the camera pose: use the OpenCV file"
        )
    return cam


def default_calibration_name(scene: str, camera: str) -> str:
    """File name of a scene camera's calibration: ``<scene>_<camera>.yaml``."""
    return f"{Path(scene).stem}_{camera}.yaml"
