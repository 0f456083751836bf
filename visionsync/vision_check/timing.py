"""Frame times of ``vision-check``: render + detect per frame against a bare ``Renderer.render()``."""

from __future__ import annotations

import time
from collections import defaultdict
from typing import NamedTuple

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.perception.pipeline import MarkerPipeline
from visionsync.rendering.render import FrameRenderer
from visionsync.sim.scene import Scene
from visionsync.vision_check.poses import set_pose

__all__ = ["FrameTimes", "bare_render_ms", "render_timing"]


class FrameTimes(NamedTuple):
    """Per camera: render and detect time of each frame [ms], and the median bare render [ms]."""

    render_ms: dict[str, list[float]]
    detect_ms: dict[str, list[float]]
    bare_ms: dict[str, float]


def bare_render_ms(model: mujoco.MjModel, data: mujoco.MjData, camera: str, width: int,
                   height: int, frames: int = 60) -> float:
    """Median time of a bare ``Renderer.update_scene`` + ``render()`` of ``camera`` [ms]."""
    r = mujoco.Renderer(model, height=height, width=width)
    try:
        r.update_scene(data, camera=camera)
        r.render()
        times = []
        for _ in range(frames):
            t0 = time.perf_counter()
            r.update_scene(data, camera=camera)
            r.render()
            times.append(time.perf_counter() - t0)
    finally:
        r.close()
    return 1e3 * float(np.median(times))


def render_timing(plant: Scene, poses: list[dict[str, NDArray[np.float64]]],
                  renderers: dict[str, FrameRenderer],
                  pipes: dict[str, MarkerPipeline], model: mujoco.MjModel, data: mujoco.MjData,
                  rounds: int = 2) -> FrameTimes:
    """Render+detect and bare-render times [ms], in alternating blocks over the same poses.

    "Detect" includes rectifying the frame with the pipeline's model (a remap when it has lens
    distortion); "render" includes the distortion remap of a distorted camera.

    Timed apart from the scoring loop, whose segmentation and blob renders switch GL contexts
    between frames (a context switch costs as much as a frame on a software rasteriser).
    """
    render_ms: dict[str, list[float]] = defaultdict(list)
    detect_ms: dict[str, list[float]] = defaultdict(list)
    bare_ms: dict[str, list[float]] = defaultdict(list)
    for c, r in renderers.items():
        bare = mujoco.Renderer(model, height=r.height, width=r.width)
        try:
            for _ in range(rounds):
                for pose in poses:
                    set_pose(plant, pose)
                    t0 = time.perf_counter()
                    img = r.render(data)
                    t1 = time.perf_counter()
                    pipes[c].detector.detect(pipes[c].rectifier.rectify(img))
                    t2 = time.perf_counter()
                    render_ms[c].append(1e3 * (t1 - t0))
                    detect_ms[c].append(1e3 * (t2 - t1))
                for pose in poses:
                    set_pose(plant, pose)
                    t0 = time.perf_counter()
                    bare.update_scene(data, camera=c)
                    bare.render()
                    bare_ms[c].append(1e3 * (time.perf_counter() - t0))
        finally:
            bare.close()
    return FrameTimes(render_ms, detect_ms, {c: float(np.median(v)) for c, v in bare_ms.items()})
