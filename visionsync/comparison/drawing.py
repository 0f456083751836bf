"""The estimate overlay of ``visionsync compare``'s video; the comparison's figures are
:mod:`visionsync.comparison.figures` (re-exported here)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from visionsync.comparison.figures import MODE_COLOURS, compare_figures, save_figure_png
from visionsync.geometry.camera import CameraModel
from visionsync.perception.markers import MarkerLayout
from visionsync.plots.overlay import DETECTION_BGR, TRUTH_BGR, Labels, draw_key, draw_overlay, text_box

__all__ = ["MODE_COLOURS", "compare_figures", "save_figure_png", "ellipse_points", "draw_estimates",
           "ESTIMATE_BGR", "colour_key", "annotate_frame"]

#: Colour of an estimate and its covariance ellipse in the video (BGR, cv2's order).
ESTIMATE_BGR = (255, 120, 0)


# ------------------------------------------------------------------ the video's overlay
def ellipse_points(p: NDArray[np.float64], cov: NDArray[np.float64], n_sigma: float = 3.0,
                   n: int = 72) -> NDArray[np.float64]:
    """Points of the ``n_sigma`` ellipse of a position estimate, shape (n, 3), world [m].

    ``cov`` is the (3, 3) world covariance [m²] of ``p`` (rank 2 for a planar estimate: the
    ellipse lies in the plane of its two largest principal axes).
    """
    w, v = np.linalg.eigh(np.asarray(cov, dtype=float))
    w = np.clip(w, 0.0, None)
    a, b = v[:, 2] * math.sqrt(w[2]), v[:, 1] * math.sqrt(w[1])
    th = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.asarray(p, dtype=float) + n_sigma * (np.outer(np.cos(th), a) + np.outer(np.sin(th), b))


def draw_estimates(img: NDArray[np.uint8], cam: CameraModel,
                   estimates: Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64] | None]],
                   n_sigma: float = 3.0, magnify: float = 1.0, lines: Sequence[str] = (),
                   labels: Labels | None = None) -> NDArray[np.uint8]:
    """``img`` (RGB) with each estimate drawn: a dot at the position and, with a covariance, its
    ``n_sigma`` ellipse magnified ``magnify`` times (:data:`ESTIMATE_BGR`), and ``lines`` of text
    on dark boxes at the bottom left (reserved in ``labels``).

    Args:
        img: the camera frame, RGB, shape (H, W, 3) (a copy is drawn on).
        cam: the model the frame is seen through (its pixels).
        estimates: point name → (position, shape (3,), world [m]; covariance, shape (3, 3),
            world [m²], or None).
        n_sigma: ellipse size in standard deviations.
        magnify: scale of the ellipse about the position (a 0.1 mm σ is a fraction of a pixel).
        lines: text written at the bottom left.
        labels: the frame's label placer (its reserved areas grow by the text lines).
    """
    out = np.ascontiguousarray(img[:, :, ::-1])  # BGR for cv2 drawing
    for p, cov in estimates.values():
        p = np.asarray(p, dtype=float)
        if not np.all(np.isfinite(p)):
            continue
        uv = cam.project(p[None])[0]
        if not np.all(np.isfinite(uv)):
            continue
        if cov is not None and np.all(np.isfinite(cov)):
            pts = ellipse_points(p, np.asarray(cov) * magnify**2, n_sigma)
            px = cam.project(pts)
            if np.all(np.isfinite(px)):
                cv2.polylines(out, [np.round(px * 4).astype(np.int32)], True, ESTIMATE_BGR, 1,
                              cv2.LINE_AA, shift=2)
        cv2.circle(out, (int(round(uv[0] * 4)), int(round(uv[1] * 4))), 10, ESTIMATE_BGR, -1,
                   cv2.LINE_AA, shift=2)
    h = out.shape[0]
    for i, text in enumerate(reversed(list(lines))):
        rect = text_box(out, text, (6, h - 6 - 22 * (i + 1)), (235, 235, 235))
        if labels is not None:
            labels.reserve(rect)
    return out[:, :, ::-1].copy()


def colour_key(magnify: float, n_sigma: float = 3.0, ellipses: bool = True
               ) -> list[tuple[str, tuple[int, int, int], str]]:
    """The video's colour key (:func:`~visionsync.plots.overlay.draw_key` entries)."""
    ellipse = ("estimate, " + f"{n_sigma:g} sigma ellipse" + (f" x{magnify:g}" if magnify != 1 else "")
               if ellipses else "estimate")
    return [("box", DETECTION_BGR, "detected marker"), ("cross", TRUTH_BGR, "true point"),
            ("dot", ESTIMATE_BGR, ellipse)]


def annotate_frame(frame: NDArray[np.uint8], cam: CameraModel, detections: list[Any],
                   truth: dict[str, NDArray[np.float64]], layout: MarkerLayout,
                   estimates: Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64] | None]],
                   lines: Sequence[str], magnify: float, n_sigma: float = 3.0, ellipses: bool = True
                   ) -> NDArray[np.uint8]:
    """A video frame (RGB): the colour key (top right; ``ellipses``: the estimates have covariance
    ellipses) and ``lines`` (top left, under the camera's name) first, so the detection labels placed
    after them avoid both; then detections, true points and estimates."""
    rgb = np.repeat(frame[:, :, None], 3, axis=2) if frame.ndim == 2 else frame
    labels = Labels(rgb.shape)
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    draw_key(bgr, colour_key(magnify, n_sigma, ellipses), labels)
    for i, text in enumerate(lines):  # under the camera's name, clear of a player's controls
        labels.reserve(text_box(bgr, text, (6, 32 + 22 * i), (235, 235, 235)))
    img = draw_overlay(np.ascontiguousarray(bgr[:, :, ::-1]), cam, detections, truth, layout, labels)
    return draw_estimates(img, cam, estimates, n_sigma, magnify)
