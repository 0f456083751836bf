"""Marker detection in images: ArUco (OpenCV 5 ``ArucoDetector``) and colour blobs (moments).

Pixel coordinates follow :mod:`visionsync.geometry.camera` (OpenCV: pixel centres at integers).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from visionsync.errors import ConfigError

__all__ = ["MarkerDetection", "ArucoMarkerDetector", "BlobDetection", "BlobDetector",
           "diagonal_centre"]


def diagonal_centre(corners: NDArray[np.float64]) -> NDArray[np.float64]:
    """Image of a square's centre: the intersection of its diagonals, shape (2,), [px].

    Unlike the mean of the corners, this is exact under perspective (a projective map keeps
    incidence, so the diagonals' intersection is the projection of the centre).
    """
    # The homogeneous cross products written out on floats, in np.cross's order of operations
    # (each component a product less a product: the same bits), without its array machinery.
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = np.asarray(corners, dtype=float).tolist()
    a0, a1, a2 = y0 - y2, x2 - x0, x0 * y2 - y0 * x2  # the diagonal p0 x p2
    b0, b1, b2 = y1 - y3, x3 - x1, x1 * y3 - y1 * x3  # the diagonal p1 x p3
    # (divided as arrays: diagonals that do not cross give inf / nan, as np.cross's did)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2]) / np.float64(a0 * b1 - a1 * b0)


@dataclass(frozen=True)
class MarkerDetection:
    """One detected ArUco marker.

    Attributes:
        marker_id: decoded id.
        corners: corners, shape (4, 2), [px], ArUco order (TL, TR, BR, BL of the marker image).
        centre: intersection of the diagonals, shape (2,), [px].
        side_px: mean edge length [px] (a quality figure: larger is better).
    """

    marker_id: int
    corners: NDArray[np.float64]
    centre: NDArray[np.float64]
    side_px: float


class ArucoMarkerDetector:
    """ArUco detection with sub-pixel corner refinement; ids outside ``ids`` are dropped.

    Args:
        dictionary: OpenCV predefined dictionary name, e.g. ``"DICT_4X4_50"``.
        ids: ids that exist in the scene (others are counted in :attr:`rejected_ids`).
        refine_window: half size of the sub-pixel window [px]; keep it below a marker cell
            (too large a window biases corners by pixels).
    """

    def __init__(self, dictionary: str, ids: set[int] | None = None, refine_window: int = 2):
        if not hasattr(cv2.aruco, dictionary):
            raise ConfigError(f"unknown ArUco dictionary {dictionary!r}")
        self.dictionary = dictionary
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = int(refine_window)
        params.cornerRefinementMaxIterations = 50
        params.cornerRefinementMinAccuracy = 0.005
        self._detector = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params
        )
        self.ids = None if ids is None else set(ids)
        self.rejected_ids: list[int] = []

    def detect(self, image: NDArray[np.uint8]) -> list[MarkerDetection]:
        """Markers in an RGB (H, W, 3) or grey (H, W) image."""
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None or len(corners) == 0:
            return []
        out = []
        for c, i in zip(corners, np.asarray(ids).reshape(-1), strict=True):
            marker_id = int(i)
            if self.ids is not None and marker_id not in self.ids:
                self.rejected_ids.append(marker_id)
                continue
            c4 = np.asarray(c, dtype=float).reshape(4, 2)
            side = float(np.mean(np.linalg.norm(c4 - np.roll(c4, -1, axis=0), axis=1)))
            out.append(MarkerDetection(marker_id, c4, diagonal_centre(c4), side))
        return out


@dataclass(frozen=True)
class BlobDetection:
    """One colour blob.

    Attributes:
        point: tracked point the blob's hue names.
        centre: centroid of the thresholded region (image moments), shape (2,), [px].
        area_px: pixels in the region.
    """

    point: str
    centre: NDArray[np.float64]
    area_px: int


class BlobDetector:
    """Colour blobs by hue thresholding and moments of the largest connected region.

    Args:
        hues: hue [deg] of each point's blob.
        hue_tolerance: accepted hue deviation [deg].
        min_saturation: minimum HSV saturation (0..1); the scene's links and table stay below.
        min_area_px: smaller regions count as not seen.
    """

    def __init__(self, hues: dict[str, float], hue_tolerance: float = 12.0,
                 min_saturation: float = 0.6, min_area_px: int = 20):
        self.hues = dict(hues)
        self.hue_tolerance = hue_tolerance
        self.min_saturation = min_saturation
        self.min_area_px = min_area_px

    def detect(self, image_rgb: NDArray[np.uint8]) -> list[BlobDetection]:
        """Blobs in an RGB image (H, W, 3)."""
        hsv = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2HSV_FULL)  # hue 0..255 for 0..360 deg
        hue = hsv[..., 0].astype(np.int16)
        sat_ok = hsv[..., 1] >= int(round(self.min_saturation * 255))
        val_ok = hsv[..., 2] >= 40
        tol = self.hue_tolerance * 256.0 / 360.0
        out = []
        for point, h_deg in self.hues.items():
            h = h_deg * 256.0 / 360.0
            dh = np.abs(((hue - h + 128) % 256) - 128)
            mask = ((dh <= tol) & sat_ok & val_ok).astype(np.uint8)
            n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
            if n <= 1:
                continue
            k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            area = int(stats[k, cv2.CC_STAT_AREA])
            if area < self.min_area_px:
                continue
            out.append(BlobDetection(point, np.asarray(cents[k], dtype=float), area))
        return out
