"""A camera that renders through a known lens: an ideal canvas render, remapped.

The lens model and its remap maps are camera geometry (:mod:`visionsync.geometry.lens`); this
module renders with them.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import cv2
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.geometry.camera import CameraModel
from visionsync.geometry.lens import DistortionRemap, LensDistortion
from visionsync.rendering.render import (
    CameraRenderer,
    FrameRenderer,
    RenderSettings,
    check_offscreen_size,
    point_spread,
)

__all__ = ["DistortingRenderer"]


class DistortingRenderer(FrameRenderer):
    """A camera that renders through a known lens distortion (composes :class:`CameraRenderer`).

    The ideal canvas is rendered from a private copy of ``model`` whose camera has a wider field
    of view at the same focal length (``fovy``, or ``sensorsize`` for cameras given by their
    intrinsics), then remapped to ``settings.width`` x ``settings.height``. With all-zero
    coefficients it is a plain :class:`CameraRenderer`.

    Args:
        model: the compiled scene (not modified).
        camera: camera name.
        dist: (k1, k2, p1, p2, k3) of the lens.
        settings: render settings of the *output* frame.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str,
        dist: ArrayLike = (0.0, 0.0, 0.0, 0.0, 0.0),
        settings: RenderSettings | None = None,
    ) -> None:
        self.settings = settings or RenderSettings()
        # The output size must fit the scene's buffer before any map is built (the canvas
        # itself may be larger: its model copy gets a larger buffer below).
        check_offscreen_size(model, self.settings.width, self.settings.height)
        self.lens = LensDistortion(np.asarray(dist, dtype=float))
        self.camera = camera
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        ideal = CameraModel.from_mujoco(model, data, camera, self.settings.width,
                                        self.settings.height)
        self.remap = DistortionRemap(ideal.K, self.lens, self.settings.width, self.settings.height)
        w, h = self.remap.canvas_size
        canvas_model = model
        if (w, h) != (self.settings.width, self.settings.height):
            cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            canvas_model = copy.deepcopy(model)
            sensor = canvas_model.cam_sensorsize[cam_id]
            if sensor[0] > 0 and sensor[1] > 0:
                sensor[0] *= w / self.settings.width
                sensor[1] *= h / self.settings.height
            else:
                fy = ideal.K[1, 1]
                canvas_model.cam_fovy[cam_id] = math.degrees(2 * math.atan(0.5 * h / fy))
            g = canvas_model.vis.global_
            g.offwidth, g.offheight = max(g.offwidth, w), max(g.offheight, h)
        self._canvas_model = canvas_model
        # The lens's point spread acts on the distorted frame (below), not on the ideal canvas.
        self._renderer = CameraRenderer(
            canvas_model, camera, replace(self.settings, width=w, height=h, blur=0.0)
        )

    def true_camera(self, model: mujoco.MjModel, data: mujoco.MjData) -> CameraModel:
        """Ground-truth model of this camera: MuJoCo's pinhole with the lens's coefficients."""
        ideal = CameraModel.from_mujoco(model, data, self.camera, self.width, self.height)
        return replace(ideal, dist=self.lens.coeffs.copy())

    def render(self, data: mujoco.MjData) -> NDArray[np.uint8]:
        """Distorted RGB frame, shape (H, W, 3), uint8 (a new array each call)."""
        canvas = self._renderer.render(data)
        out = self.remap.apply(canvas)
        return point_spread(out.copy() if out is canvas else out, self.settings.blur)

    def segmentation(self, data: mujoco.MjData) -> NDArray[np.int32]:
        """Geom id seen at each distorted pixel, shape (H, W), int32; -1 where none."""
        seg = self._renderer.segmentation(data)
        if self.lens.is_identity:
            return seg
        return cv2.remap(seg.astype(np.float32), self.remap.map_x, self.remap.map_y,
                         cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE).astype(np.int32)

    def close(self) -> None:
        """Free the GL context."""
        self._renderer.close()
