"""A video of a finished run, rendered offscreen from its recorded state (``run --video``).

The recorded ``qpos`` is replayed through the scene's camera: what the simulated camera would
have seen, with the time, the synchronization error and the object error written on each frame.
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import mujoco
import numpy as np

from visionsync.errors import RenderError
from visionsync.experiment.runner import RunResult
from visionsync.rendering.render import CameraRenderer, RenderSettings
from visionsync.sim.scene import Scene
from visionsync.video import VideoFile

__all__ = ["write_run_video", "default_camera"]

log = logging.getLogger(__name__)


def default_camera(model: mujoco.MjModel) -> str:
    """``overhead`` if the scene has it, else its first camera."""
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
    if not names:
        raise RenderError("the scene has no camera to render a video from")
    return "overhead" if "overhead" in names else str(names[0])


def write_run_video(
    result: RunResult,
    path: Path,
    camera: str | None = None,
    fps: float = 30.0,
    size: tuple[int, int] = (640, 480),
) -> Path:
    """Render ``result``'s recorded states at ``fps`` to an H.264 MP4 at ``path`` (atomically)."""
    arrays = result.arrays
    if "qpos" not in arrays or arrays["t"].size < 2:
        raise RenderError("the run recorded no states to replay")
    names = [a.name for a in result.config.arms]
    plant = Scene(result.config.scene, tuple(names))
    m, d = plant.model, plant.data
    cam = camera or default_camera(m)
    t, qpos = arrays["t"], arrays["qpos"]
    times = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    frames = np.minimum(np.searchsorted(t, times - 1e-9), t.size - 1)  # the sample at or after each frame
    path = Path(path)
    with CameraRenderer(m, cam, RenderSettings(width=size[0], height=size[1])) as renderer:
        video = VideoFile(path, size, fps)
        try:
            for k in frames:
                d.qpos[:] = qpos[k]
                mujoco.mj_kinematics(m, d)
                if len(names) == 2:
                    plant.place_lumped_pot(names[0], names[1])
                    mujoco.mj_kinematics(m, d)
                video.write(_annotate(renderer.render(d), arrays, int(k)))
        except BaseException:
            video.abort()
            raise
        video.close()
    log.info("wrote %s (%d frames, camera %r, %s)", path, len(frames), cam, video.codec)
    return path


def _annotate(rgb: np.ndarray, arrays: dict[str, np.ndarray], k: int) -> np.ndarray:
    lines = [f"t = {arrays['t'][k]:6.3f} s"]
    if "sync_error" in arrays:
        lines.append(f"|eps| = {1e3 * float(np.linalg.norm(arrays['sync_error'][k])):6.2f} mm")
    if "object" in arrays:
        err = 1e3 * float(np.linalg.norm(arrays["object"][k] - arrays["object_d"][k]))
        lines.append(f"object error = {err:6.2f} mm")
    if "internal_force" in arrays:
        lines.append(f"internal force = {float(arrays['internal_force'][k]):7.2f} N")
    img = np.ascontiguousarray(rgb[:, :, ::-1])
    for i, text in enumerate(lines):
        cv2.putText(
            img, text, (10, 22 + 20 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (20, 20, 20), 1, cv2.LINE_AA
        )
    return img[:, :, ::-1]
