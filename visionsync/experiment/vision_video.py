"""The ``vision-check`` video: each frame with its detections and the true marker positions drawn."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from visionsync.sensing.camera import CameraModel
from visionsync.sensing.detect import MarkerDetection
from visionsync.sensing.markers import MarkerLayout

__all__ = ["draw_overlay", "VideoFile"]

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


class VideoFile:
    """H.264 MP4 through imageio-ffmpeg (plays in browsers); mp4v through OpenCV otherwise.

    Frames go to a temporary file beside ``path``; :meth:`close` renames it into place,
    :meth:`abort` discards it, so a video that exists is a finished one.
    """

    def __init__(self, path: Path, size: tuple[int, int], fps: float) -> None:
        self.path, self.size = Path(path), size
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix or '.mp4'}")
        path = self._tmp
        self.codec = "h264"
        try:
            import imageio_ffmpeg

            self._gen = imageio_ffmpeg.write_frames(
                str(path), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                macro_block_size=8, ffmpeg_log_level="error",
            )
            self._gen.send(None)
            self._cv: cv2.VideoWriter | None = None
        except Exception as exc:  # noqa: BLE001 - fall back, and say so
            log.warning("H.264 unavailable (%s); writing mp4v, which few browsers play", exc)
            self.codec = "mp4v"
            self._gen = None
            self._cv = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, size)

    def write(self, rgb: NDArray[np.uint8]) -> None:
        """Append a frame, RGB, shape (H, W, 3) of the size given at construction."""
        if self._gen is not None:
            self._gen.send(np.ascontiguousarray(rgb))
        elif self._cv is not None:
            self._cv.write(np.ascontiguousarray(rgb[:, :, ::-1]))

    def _finish(self) -> None:
        if self._gen is not None:
            self._gen.close()
        elif self._cv is not None:
            self._cv.release()

    def close(self) -> None:
        """Finish the file and move it to its path."""
        self._finish()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Stop writing and remove the unfinished file."""
        self._finish()
        self._tmp.unlink(missing_ok=True)
