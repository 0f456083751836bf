"""Intrinsic calibration from ChArUco views: focal lengths, principal point, lens distortion.

* :func:`check_pose_diversity` rejects a degenerate set (all fronto-parallel: Zhang's method then
  cannot separate the focal length from the board's distance).
* :func:`calibrate_intrinsics` runs ``cv2.calibrateCamera`` on the detected corners, rejecting
  views with too few or collinear corners and views whose reprojection error is an outlier.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, cast

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from visionsync.calibration.charuco import BoardDetection
from visionsync.errors import CalibrationError

__all__ = [
    "IntrinsicCalibration",
    "check_pose_diversity",
    "calibrate_intrinsics",
    "MIN_CORNERS",
]

#: Fewest chessboard corners a view needs to enter the calibration.
MIN_CORNERS = 8
#: Relative depth variation across the board below which a view counts as fronto-parallel.
FRONTO_PARALLEL_DEPTH_RATIO = 0.01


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
    usable, rejected = _screen_views(detections, collinear)
    if all(det.count == 0 for det in detections):
        raise CalibrationError(
            f"the board was never visible: no corner found in any of the {len(detections)} views; "
            "check that the board lies in the camera's field of view and is lit"
        )
    _require_views(usable, rejected, len(detections), min_views)
    check_pose_diversity([detections[i] for i in usable])
    usable, sol = _solve_without_outliers(detections, usable, rejected, (width, height), min_views,
                                          outlier_factor, outlier_floor_px)
    std = np.asarray(sol.std_in, dtype=float).reshape(-1)[:9]
    _check_focal_lengths(std, sol.K)
    R = Rotation.from_rotvec(np.reshape(sol.rvecs, (-1, 3))).as_matrix()
    return IntrinsicCalibration(
        K=np.asarray(sol.K, dtype=float),
        dist=np.asarray(sol.dist, dtype=float).reshape(-1)[:5],
        width=width,
        height=height,
        rms_px=float(sol.rms),
        used=np.asarray(usable, dtype=np.int64),
        per_view_rms_px=sol.per_view,
        rejected=rejected,
        std_intrinsics=std,
        R_cam_board=R,
        p_cam_board=np.asarray(sol.tvecs, dtype=float).reshape(-1, 3),
    )


def _screen_views(detections: Sequence[BoardDetection],
                  collinear: Sequence[bool] | None) -> tuple[list[int], dict[int, str]]:
    """The views that enter the first solve, and why each other one is left out (board not found,
    too few corners, corners collinear)."""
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
    return usable, rejected


class _Solve(NamedTuple):
    """One ``cv2.calibrateCameraExtended`` over the usable views, as it returns them."""

    rms: float
    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    rvecs: Sequence[NDArray[np.float64]]
    tvecs: Sequence[NDArray[np.float64]]
    std_in: NDArray[np.float64]
    per_view: NDArray[np.float64]  # RMS error of each view, shape (V,), [px]


def _solve(detections: Sequence[BoardDetection], usable: Sequence[int], size: tuple[int, int]) -> _Solve:
    """Intrinsics, distortion and board poses from the ``usable`` views' corners."""
    flags = 0
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    obj = [detections[i].points_board.astype(np.float32) for i in usable]
    img = [detections[i].pixels.astype(np.float32).reshape(-1, 1, 2) for i in usable]
    # The stubs require cameraMatrix / distCoeffs; None (OpenCV allocates them) is valid.
    rms, K, dist, rvecs, tvecs, std_in, _, per_view = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
        obj, img, size, None, None, flags=flags, criteria=criteria
    )
    return _Solve(rms, K, dist, rvecs, tvecs, std_in, np.asarray(per_view, dtype=float).reshape(-1))


def _solve_without_outliers(
    detections: Sequence[BoardDetection], usable: list[int], rejected: dict[int, str],
    size: tuple[int, int], min_views: int, outlier_factor: float, outlier_floor_px: float,
) -> tuple[list[int], _Solve]:
    """Solve, leave out the views whose RMS error exceeds ``max(outlier_factor * median,
    outlier_floor_px)`` (entered in ``rejected``) and solve again: at most three rounds, four
    solves; returns the views left and the solve over them (the last solve's views are kept, its
    outliers left as they are: a solve is always of the views returned)."""
    sol = _solve(detections, usable, size)
    for _ in range(3):
        per_view = sol.per_view
        limit = max(outlier_factor * float(np.median(per_view)), outlier_floor_px)
        bad = [usable[k] for k in np.flatnonzero(per_view > limit)]
        if not bad:
            break
        for i in bad:
            k = usable.index(i)
            rejected[i] = f"reprojection error {per_view[k]:.2f} px > {limit:.2f} px"
        usable = [i for i in usable if i not in bad]
        _require_views(usable, rejected, len(detections), min_views)
        sol = _solve(detections, usable, size)
    return usable, sol


def _check_focal_lengths(std: NDArray[np.float64], K: NDArray[np.float64]) -> None:
    """Raise if the solve leaves a focal length poorly determined (its sigma above 1 %)."""
    rel_f = std[:2] / np.diag(K)[:2]
    if not np.all(np.isfinite(rel_f)) or np.max(rel_f) > 0.01:
        raise CalibrationError(
            f"degenerate views: the focal length is poorly determined (sigma fx = "
            f"{100 * rel_f[0]:.2f} %, fy = {100 * rel_f[1]:.2f} %); add views with the board "
            "tilted about two axes"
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
