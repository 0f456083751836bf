"""H.264 video files written atomically, and only called written when the encoder says so.

The frames go to ffmpeg (the one imageio-ffmpeg ships, with libx264) through a pipe; its exit
status and its messages are checked when the file is finished: an encoder that fails (a full
disk, a killed process) is a :class:`~visionsync.errors.WriteError` naming the video and ffmpeg's
own words, never a video reported as written. Without ffmpeg, OpenCV's mp4v writer is used, and
its file is read back to count the frames.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from visionsync.errors import WriteError

__all__ = ["VideoFile", "MACRO_BLOCK"]

log = logging.getLogger(__name__)

#: Frame sizes are padded (scaled) to a multiple of this for the H.264 encoder [px].
MACRO_BLOCK = 8


class VideoFile:
    """H.264 MP4 through ffmpeg (plays in browsers); mp4v through OpenCV otherwise.

    Frames go to a temporary file beside ``path``; :meth:`close` checks that the encoder finished
    it and renames it into place, :meth:`abort` discards it, so a video that exists is a finished
    one.

    Attributes:
        path: the video.
        size: (width, height) of the frames [px].
        codec: ``"h264"`` or ``"mp4v"``.
        frames: frames written so far.
    """

    def __init__(self, path: Path, size: tuple[int, int], fps: float) -> None:
        self.path, self.size = Path(path), (int(size[0]), int(size[1]))
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix or '.mp4'}")
        self.codec = "h264"
        self.frames = 0
        self._proc: subprocess.Popen[bytes] | None = None
        self._messages: IO[bytes] | None = None
        self._cv: cv2.VideoWriter | None = None
        try:
            import imageio_ffmpeg

            exe = imageio_ffmpeg.get_ffmpeg_exe()
        except Exception as exc:  # noqa: BLE001 - fall back, and say so
            log.warning("H.264 unavailable (%s); writing mp4v, which few browsers play", exc)
            self.codec = "mp4v"
            self._cv = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter.fourcc(*"mp4v"), fps, self.size)
            if not self._cv.isOpened():
                raise WriteError(self.path, "OpenCV cannot open an mp4v video writer there") from None
            return
        w, h = self.size
        rate = Fraction(fps).limit_denominator()
        cmd = [exe, "-y", "-hide_banner", "-f", "rawvideo",
               "-vcodec", "rawvideo", "-s", f"{w}x{h}", "-pix_fmt", "rgb24", "-r", str(rate),
               "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p"]
        pad_w, pad_h = -w % MACRO_BLOCK, -h % MACRO_BLOCK
        if pad_w or pad_h:
            cmd += ["-vf", f"scale={w + pad_w}:{h + pad_h}"]
        cmd += ["-v", "error", "-f", "mp4", str(self._tmp)]
        self._messages = tempfile.TemporaryFile()
        try:
            # Its own session (3.10 has no process_group=): Ctrl-C reaches this process, which ends the
            # encoder itself.
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                          stderr=self._messages, start_new_session=True)
        except OSError as exc:
            self._messages.close()
            raise WriteError(self.path, f"the video encoder cannot start: {exc.strerror or exc}") from exc

    def write(self, rgb: NDArray[np.uint8]) -> None:
        """Append a frame, RGB, shape (H, W, 3) of the size given at construction.

        Raises:
            WriteError: the encoder has stopped (its message named); the file is discarded.
            ValueError: a frame of another shape.
        """
        w, h = self.size
        if rgb.shape != (h, w, 3):
            raise ValueError(f"a video frame must have shape ({h}, {w}, 3), got {rgb.shape}")
        if self._proc is not None:
            assert self._proc.stdin is not None
            try:
                self._proc.stdin.write(np.ascontiguousarray(rgb, dtype=np.uint8).data)
            except OSError as exc:  # BrokenPipeError: ffmpeg has exited
                raise self._failed(exc.strerror or str(exc)) from None
        elif self._cv is not None:
            self._cv.write(np.ascontiguousarray(rgb[:, :, ::-1]))
        self.frames += 1

    def _ffmpeg_says(self) -> str:
        if self._messages is None:
            return ""
        self._messages.seek(0)
        lines = [ln.strip() for ln in self._messages.read().decode(errors="replace").splitlines()]
        lines = [re.sub(r"^(\[[^\]]*\]\s*)+", "", ln) for ln in lines if ln]  # "[vost#0:0 @ 0x..]"
        # The cause is usually the first line ("... No space left on device"); the rest follows.
        cause = next((ln for ln in lines if "No space left" in ln or "Permission denied" in ln), None)
        return cause or (lines[0] if lines else "")

    def _end_encoder(self) -> int | None:
        proc, self._proc = self._proc, None
        if proc is None:
            return None
        try:
            if proc.stdin is not None:
                proc.stdin.close()
        except OSError:
            pass
        try:
            return proc.wait(timeout=60)
        except BaseException:
            proc.kill()
            proc.wait()
            raise

    def _failed(self, why: str) -> WriteError:
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()
        status = self._end_encoder()
        said = self._ffmpeg_says()
        self._discard()
        detail = said or why or (f"exit status {status}" if status is not None else "")
        return WriteError(self.path, f"the video encoder failed: {detail}")

    def _discard(self) -> None:
        self._tmp.unlink(missing_ok=True)
        if self._messages is not None:
            self._messages.close()
            self._messages = None

    def close(self) -> None:
        """Finish the file, check it, and move it to its path.

        Raises:
            WriteError: the encoder did not finish the file (its exit status and message named),
                or the file holds fewer frames than were written; nothing is left behind.
        """
        if self._proc is not None:
            status = self._end_encoder()
            if status != 0:
                said = self._ffmpeg_says()
                self._discard()
                raise WriteError(self.path, f"the video encoder failed (exit status {status})"
                                 + (f": {said}" if said else ""))
        elif self._cv is not None:
            self._cv.release()
            self._cv = None
            counted = _frame_count(self._tmp)
            if counted != self.frames:
                self._discard()
                raise WriteError(self.path, f"the mp4v writer wrote {counted} of {self.frames} frames "
                                 "(is the disk full?)")
        if self.frames and not (self._tmp.is_file() and self._tmp.stat().st_size > 0):
            self._discard()
            raise WriteError(self.path, "the video encoder left no file")
        try:
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self._discard()
            raise WriteError(self.path, exc.strerror or str(exc)) from exc
        if self._messages is not None:
            self._messages.close()
            self._messages = None

    def abort(self) -> None:
        """Stop writing and remove the unfinished file."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()
        try:
            self._end_encoder()
        except OSError:
            pass
        if self._cv is not None:
            self._cv.release()
            self._cv = None
        self._discard()

    def __enter__(self) -> VideoFile:
        return self

    def __exit__(self, *exc: Any) -> None:
        if exc[0] is None:
            self.close()
        else:
            self.abort()


def _frame_count(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    try:
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    finally:
        cap.release()
