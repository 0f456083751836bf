"""Camera frames annotated for videos: each frame with its detections and the true marker positions drawn.

Text is legible on any background: :data:`LABEL_SCALE` of OpenCV's Hershey simplex font
(14 px capitals, 18 px with descenders) on a dark box; :class:`Labels` places every box where it
overlaps no other (the markers of two grippers holding one pot are a few pixels apart), with a
leader line back to its point when it had to move away.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from visionsync.geometry.camera import CameraModel
from visionsync.perception.detect import MarkerDetection
from visionsync.perception.markers import MarkerLayout

__all__ = ["draw_overlay", "draw_key", "Labels", "text_box", "LABEL_SCALE", "DETECTION_BGR", "TRUTH_BGR"]

log = logging.getLogger(__name__)

#: Font scale of every label (FONT_HERSHEY_SIMPLEX: 14 px capitals).
LABEL_SCALE = 0.5
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_PAD = 3
#: Colours (BGR): a detection's outline and label, a true point's cross.
DETECTION_BGR = (60, 220, 60)
TRUTH_BGR = (40, 40, 255)

Rect = tuple[int, int, int, int]  # x0, y0, x1, y1


def _size(text: str, scale: float = LABEL_SCALE) -> tuple[int, int, int]:
    (w, h), base = cv2.getTextSize(text, _FONT, scale, 1)
    return w, h, base


def text_box(img: NDArray[np.uint8], text: str, org: tuple[int, int], colour: tuple[int, int, int],
             scale: float = LABEL_SCALE) -> Rect:
    """Write ``text`` in ``colour`` on a dark box whose top-left corner is ``org`` (BGR ``img``,
    in place); returns the box."""
    w, h, base = _size(text, scale)
    x0, y0 = org
    x1, y1 = x0 + w + 2 * _PAD, y0 + h + base + 2 * _PAD
    H, W = img.shape[:2]
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    if xb > xa and yb > ya:
        roi = img[ya:yb, xa:xb]
        roi[:] = (0.3 * roi + 0.7 * np.array((20, 20, 20))).astype(np.uint8)
    cv2.putText(img, text, (x0 + _PAD, y0 + _PAD + h), _FONT, scale, colour, 1, cv2.LINE_AA)
    return x0, y0, x1, y1


def _overlap(a: Rect, b: Rect) -> int:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return max(w, 0) * max(h, 0)


class Labels:
    """Label boxes placed so that none overlaps another or a reserved area (greedy, first fit).

    Args:
        shape: the frame's (height, width).
    """

    def __init__(self, shape: Sequence[int]) -> None:
        self.height, self.width = int(shape[0]), int(shape[1])
        self.taken: list[Rect] = []

    def reserve(self, rect: Rect) -> None:
        """Keep ``rect`` free of labels."""
        self.taken.append(rect)

    def _candidates(self, x: int, y: int, w: int, h: int) -> list[tuple[int, int]]:
        out = []
        for d in (10, 24, 40, 60, 84):
            out += [(x + d, y - d - h), (x + d, y + d), (x - d - w, y - d - h), (x - d - w, y + d),
                    (x - w // 2, y - d - h), (x - w // 2, y + d)]
        return out

    def place(self, img: NDArray[np.uint8], text: str, anchor: tuple[float, float],
              colour: tuple[int, int, int]) -> Rect:
        """Write ``text`` near ``anchor`` [px] where it overlaps nothing placed before (else where
        it overlaps least), with a leader line when it lies away from the anchor."""
        tw, th, base = _size(text)
        w, h = tw + 2 * _PAD, th + base + 2 * _PAD
        x, y = int(round(anchor[0])), int(round(anchor[1]))
        best: tuple[int, Rect] | None = None
        for cx, cy in self._candidates(x, y, w, h):
            rect = (cx, cy, cx + w, cy + h)
            inside = rect[0] >= 0 and rect[1] >= 0 and rect[2] <= self.width and rect[3] <= self.height
            cost = sum(_overlap(rect, t) for t in self.taken) + (0 if inside else 10**6)
            if best is None or cost < best[0]:
                best = (cost, rect)
            if cost == 0:
                break
        assert best is not None
        rect = best[1]
        cx = min(max(x, rect[0]), rect[2])
        cy = min(max(y, rect[1]), rect[3])
        if abs(cx - x) + abs(cy - y) > 14:
            cv2.line(img, (x, y), (cx, cy), colour, 1, cv2.LINE_AA)
        text_box(img, text, (rect[0], rect[1]), colour)
        self.taken.append(rect)
        return rect


def draw_key(img: NDArray[np.uint8], entries: Sequence[tuple[str, tuple[int, int, int], str]],
             labels: Labels | None = None) -> Rect:
    """A colour key in the top-right corner of BGR ``img`` (in place): one line per entry
    (symbol ``"box"``, ``"cross"`` or ``"dot"``, its colour, its text); returns its area."""
    H, W = img.shape[:2]
    line_h = _size("Ag")[1] + _size("Ag")[2] + 2 * _PAD
    w = max(_size(t)[0] for _, _, t in entries) + 2 * _PAD + 22
    x0, y0 = W - w - 6, 6
    rect = (x0, y0, W - 6, y0 + line_h * len(entries) + 2)
    roi = img[rect[1]:rect[3], rect[0]:rect[2]]
    roi[:] = (0.3 * roi + 0.7 * np.array((20, 20, 20))).astype(np.uint8)
    for i, (symbol, colour, text) in enumerate(entries):
        cy = y0 + i * line_h + line_h // 2 + 1
        cx = x0 + 11
        if symbol == "box":
            cv2.rectangle(img, (cx - 6, cy - 6), (cx + 6, cy + 6), colour, 1, cv2.LINE_AA)
        elif symbol == "cross":
            cv2.drawMarker(img, (cx, cy), colour, cv2.MARKER_CROSS, 10, 1)
        else:
            cv2.circle(img, (cx, cy), 4, colour, -1, cv2.LINE_AA)
        _, th, _ = _size(text)
        cv2.putText(img, text, (x0 + 22, cy + th // 2), _FONT, LABEL_SCALE, (235, 235, 235), 1, cv2.LINE_AA)
    if labels is not None:
        labels.reserve(rect)
    return rect


def draw_overlay(img: NDArray[np.uint8], cam: CameraModel, dets: list[MarkerDetection],
                 truth: dict[str, NDArray[np.float64]], layout: MarkerLayout,
                 labels: Labels | None = None) -> NDArray[np.uint8]:
    """``img`` (RGB) with detected outlines and labels (green), true points (red crosses) and the
    camera name; the labels placed by ``labels`` (a new :class:`Labels` when None)."""
    out = np.ascontiguousarray(img[:, :, ::-1])  # BGR for cv2 drawing
    labels = labels if labels is not None else Labels(out.shape)
    labels.reserve(text_box(out, cam.name, (6, 6), (235, 235, 235)))
    for p in truth.values():
        uv = cam.project(p[None])[0]
        if np.all(np.isfinite(uv)):
            x, y = int(round(uv[0])), int(round(uv[1]))
            cv2.drawMarker(out, (x, y), TRUTH_BGR, cv2.MARKER_CROSS, 10, 1)
    for d in dets:
        cv2.polylines(out, [np.round(d.corners * 4).astype(np.int32)], True, DETECTION_BGR, 1,
                      cv2.LINE_AA, shift=2)
    for d in sorted(dets, key=lambda d: (float(d.centre[1]), float(d.centre[0]))):
        mk = layout.by_id.get(d.marker_id)
        label = mk.point if mk else f"?{d.marker_id}"
        labels.place(out, label, (float(d.centre[0]), float(d.centre[1])), DETECTION_BGR)
    return np.ascontiguousarray(out[:, :, ::-1])
