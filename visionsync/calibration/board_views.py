"""Calibration views: :func:`plan_views` chooses ChArUco board poses that cover the image and tilt
in several directions (what an operator does when calibrating a real camera).

Poses: ``R_a_b`` rotates frame-b coordinates into frame a, ``p_a_b`` is b's origin in a. The
camera frame is OpenCV's (x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visionsync.calibration.charuco import CharucoSpec
from visionsync.errors import ConfigError
from visionsync.geometry.camera import CameraModel
from visionsync.geometry.rotations import rotation_matrix

__all__ = ["BoardPose", "plan_views"]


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
        R_cam_board = (rotation_matrix([math.cos(phi), math.sin(phi), 0.0], tilt)
                       @ rotation_matrix([0, 0, 1], psi))
        p_cam_board = p_cam_centre - R_cam_board @ centre_board
        poses.append(BoardPose(
            R_world_board=camera.R_world_cam @ R_cam_board,
            p_world_board=camera.p_world_cam + camera.R_world_cam @ p_cam_board,
        ))
    return poses
