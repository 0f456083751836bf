"""Camera pose (extrinsics) from points at known world positions, and its uncertainty.

* :func:`pose_from_board` / :func:`pose_from_points` give the camera's pose in the world from a
  board at a known world pose, or from points (marker centres) at known world positions.
* :func:`pose_uncertainty` gives the first-order covariance of such a pose.

Poses: ``R_a_b`` rotates frame-b coordinates into frame a, ``p_a_b`` is b's origin in a. The
camera frame is OpenCV's (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from visionsync.calibration.board_views import BoardPose
from visionsync.calibration.charuco import BoardDetection
from visionsync.calibration.intrinsics import MIN_CORNERS
from visionsync.errors import CalibrationError
from visionsync.geometry.rotations import rotation_matrix

__all__ = ["pose_from_board", "pose_from_points", "PoseUncertainty", "pose_uncertainty"]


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
    R_cam_world = Rotation.from_rotvec(rvec.reshape(3)).as_matrix()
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
        R = R0 @ rotation_matrix(x[3:], 1.0) if np.any(x[3:]) else R0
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
