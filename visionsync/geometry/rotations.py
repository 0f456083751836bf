"""Rotations of the calibration code: a matrix from an axis and angle, the angle between two.

Poses: ``R_a_b`` rotates frame-b coordinates into frame a.
"""

from __future__ import annotations

import math
from typing import cast

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["rotation_matrix", "rotation_error_deg"]


def rotation_matrix(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Rotation of the Rodrigues vector ``axis * angle`` (by ``|axis| angle`` [rad]), shape (3, 3)."""
    R, _ = cv2.Rodrigues(np.asarray(axis, dtype=float).reshape(3) * angle)
    return cast(NDArray[np.float64], R)  # float64 in, float64 out


def rotation_error_deg(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle of the rotation between two orientations, [deg]."""
    R = np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return math.degrees(math.acos(c))
