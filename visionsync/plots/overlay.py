"""Camera frames annotated for videos: each frame with its detections and the true marker positions drawn."""

from __future__ import annotations

import logging

import cv2
import numpy as np
from numpy.typing import NDArray

from visionsync.geometry.camera import CameraModel
from visionsync.perception.detect import MarkerDetection
from visionsync.perception.markers import MarkerLayout

__all__ = ["draw_overlay"]

log = logging.getLogger(__name__)


def draw_overlay(img: NDArray[np.uint8], cam: CameraModel, dets: list[MarkerDetection],
                 truth: dict[str, NDArray[np.float64]], layout: MarkerLayout) -> NDArray[np.uint8]:
    """``img`` (RGB) with detected outlines and labels (green), true points (red crosses) and the
    camera name."""
    out = np.ascontiguousarray(img[:, :, ::-1])  # BGR for cv2 drawing
    for d in dets:
        cv2.polylines(out, [np.round(d.corners * 4).astype(np.int32)], True, (0, 200, 0), 1,
                      cv2.LINE_AA, shift=2)
        mk = layout.by_id.get(d.marker_id)
        label = mk.point if mk else f"?{d.marker_id}"
        c = d.centre
        cv2.putText(out, label, (int(c[0]) + 12, int(c[1]) - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (0, 120, 0), 1, cv2.LINE_AA)
    for p in truth.values():
        uv = cam.project(p[None])[0]
        if np.all(np.isfinite(uv)):
            x, y = int(round(uv[0])), int(round(uv[1]))
            cv2.drawMarker(out, (x, y), (0, 0, 255), cv2.MARKER_CROSS, 8, 1)
    cv2.putText(out, cam.name, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (40, 40, 40), 1,
                cv2.LINE_AA)
    return out[:, :, ::-1]
