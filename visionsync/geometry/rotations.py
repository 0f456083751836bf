"""Rotations of the calibration code: a matrix from an axis and angle, the angle between two.

Both are :class:`scipy.spatial.transform.Rotation` one-liners, kept as named functions because the
calibration code reads better with them. Poses: ``R_a_b`` rotates frame-b coordinates into frame a.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = ["rotation_matrix", "rotation_error_deg"]


def rotation_matrix(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Rotation of the Rodrigues vector ``axis * angle`` (by ``|axis| angle`` [rad]), shape (3, 3)."""
    return Rotation.from_rotvec(np.asarray(axis, dtype=float).reshape(3) * angle).as_matrix()


def rotation_error_deg(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle of the rotation ``R_a^T R_b`` between two orientations, [deg].

    From the quaternion (``2 atan2(|v|, |w|)``), accurate at small angles too, where the
    ``acos((tr R - 1) / 2)`` formula loses half the digits.
    """
    R = Rotation.from_matrix(np.asarray(R_a, dtype=float)).inv() * Rotation.from_matrix(
        np.asarray(R_b, dtype=float))
    return math.degrees(float(R.magnitude()))
