"""H.264 video files written atomically (imageio-ffmpeg's ffmpeg with libx264)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["VideoFile"]

log = logging.getLogger(__name__)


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
