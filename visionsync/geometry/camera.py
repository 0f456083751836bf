"""Pinhole camera model of a MuJoCo camera, in the OpenCV convention.

Frames
------
* MuJoCo camera frame: x right, y up, the camera looks along -z.
* OpenCV camera frame ("cam" below): x right, y down, z forward. ``R_mj_cv = diag(1, -1, -1)``
  maps OpenCV camera coordinates to MuJoCo camera coordinates.

Pixel convention
----------------
Pixel coordinates follow OpenCV: the *centre* of pixel (column i, row j) is at (u, v) = (i, j);
the image spans u in [-0.5, W - 0.5], v in [-0.5, H - 0.5]. OpenGL renders a symmetric frustum
whose optical axis passes through the middle of the image, so the principal point is
``(cx, cy) = ((W - 1) / 2, (H - 1) / 2)``.

MuJoCo's ``camprojection`` sensor uses the other common convention (image edges at 0 and W, so
pixel centres at half integers, principal point W / 2): ``camprojection = project(p) + 0.5``.
``tests/test_camera.py`` proves both the formula and this offset against the sensor, and a
rendered plain square checks that the rendered image agrees with :meth:`CameraModel.project`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import cv2
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.errors import ConfigError

__all__ = ["CameraModel", "R_MJ_CV", "camera_names", "camera_id"]

#: OpenCV camera axes expressed in the MuJoCo camera frame (x right, y down, z forward).
R_MJ_CV = np.diag([1.0, -1.0, -1.0])


def camera_names(model: mujoco.MjModel) -> list[str]:
    """Names of the cameras of ``model`` (unnamed cameras as ``"#<id>"``)."""
    out = []
    for i in range(model.ncam):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i)
        out.append(name if name else f"#{i}")
    return out


def camera_id(model: mujoco.MjModel, camera: str) -> int:
    """Id of camera ``camera`` in ``model``.

    Raises:
        ConfigError: unknown camera (lists the available ones).
    """
    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cam_id < 0:
        listed = ", ".join(camera_names(model)) or "none"
        raise ConfigError(f"unknown camera {camera!r}; available cameras: {listed}")
    return int(cam_id)


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Ideal (or calibrated) pinhole camera with OpenCV intrinsics and its pose in the world.

    Attributes:
        name: camera name in the scene.
        width: image width [px].
        height: image height [px].
        K: intrinsic matrix, shape (3, 3), [px] (pixel-centre convention of the module).
        dist: OpenCV distortion (k1, k2, p1, p2, k3), shape (5,); zeros for MuJoCo's pinhole.
        R_world_cam: orientation of the OpenCV camera frame in the world, shape (3, 3).
        p_world_cam: position of the optical centre in the world, shape (3,), [m].
    """

    name: str
    width: int
    height: int
    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    R_world_cam: NDArray[np.float64]
    p_world_cam: NDArray[np.float64]

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=float)
        dist = np.array(self.dist, dtype=float).reshape(-1)
        R = np.array(self.R_world_cam, dtype=float)
        p = np.array(self.p_world_cam, dtype=float).reshape(-1)
        if K.shape != (3, 3) or dist.shape != (5,) or R.shape != (3, 3) or p.shape != (3,):
            raise ConfigError(
                f"camera {self.name!r}: expected K (3,3), dist (5,), R_world_cam (3,3), "
                f"p_world_cam (3,); got {K.shape}, {dist.shape}, {R.shape}, {p.shape}"
            )
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"camera {self.name!r}: image size must be positive")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ConfigError(f"camera {self.name!r}: R_world_cam is not a rotation")
        for attr, value in (("K", K), ("dist", dist), ("R_world_cam", R), ("p_world_cam", p)):
            value.setflags(write=False)
            object.__setattr__(self, attr, value)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_mujoco(
        cls, model: mujoco.MjModel, data: mujoco.MjData, camera: str, width: int, height: int
    ) -> CameraModel:
        """The camera ``camera`` of ``model`` as rendered at ``width`` x ``height`` pixels.

        Intrinsics come from ``fovy`` (f_y = (H/2) / tan(fovy/2), f_x = f_y: square pixels, as
        OpenGL renders the frustum with the viewport's aspect ratio), or, when ``sensorsize`` is
        set, from ``focal`` / ``sensorsize`` scaled to the render size. The pose is read from
        ``data.cam_xpos`` / ``cam_xmat`` (call ``mj_forward`` or ``mj_kinematics`` first).

        Raises:
            ConfigError: unknown camera (lists the available ones), orthographic camera, or a
                principal-point offset, which this model does not represent.
        """
        cam_id = camera_id(model, camera)
        if int(model.cam_projection[cam_id]) != int(mujoco.mjtProjection.mjPROJ_PERSPECTIVE):
            raise ConfigError(f"camera {camera!r} is orthographic; only perspective is modelled")
        sensor = model.cam_sensorsize[cam_id]
        if sensor[0] > 0 and sensor[1] > 0:
            focal = model.cam_intrinsic[cam_id, :2]
            principal = model.cam_intrinsic[cam_id, 2:]
            if np.any(np.abs(principal) > 0):
                raise ConfigError(
                    f"camera {camera!r}: a principal-point offset is not supported; "
                    "remove 'principal' from the camera"
                )
            fx = float(focal[0] / sensor[0] * width)
            fy = float(focal[1] / sensor[1] * height)
        else:
            fy = 0.5 * height / math.tan(math.radians(float(model.cam_fovy[cam_id])) / 2.0)
            fx = fy
        K = np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fy, (height - 1) / 2.0], [0, 0, 1.0]])
        R_world_mj = data.cam_xmat[cam_id].reshape(3, 3)
        return cls(
            name=camera,
            width=int(width),
            height=int(height),
            K=K,
            dist=np.zeros(5),
            R_world_cam=R_world_mj @ R_MJ_CV,
            p_world_cam=data.cam_xpos[cam_id].copy(),
        )

    # ----------------------------------------------------------------- geometry
    @property
    def T_world_cam(self) -> NDArray[np.float64]:
        """Homogeneous pose of the OpenCV camera frame in the world, shape (4, 4)."""
        T = np.eye(4)
        T[:3, :3] = self.R_world_cam
        T[:3, 3] = self.p_world_cam
        return T

    def world_to_cam(self, points_world: ArrayLike) -> NDArray[np.float64]:
        """World points, shape (N, 3), in the OpenCV camera frame, shape (N, 3), [m]."""
        p = np.asarray(points_world, dtype=float).reshape(-1, 3)
        return (p - self.p_world_cam) @ self.R_world_cam

    def rvec_tvec(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World-to-camera transform as OpenCV wants it: ``x_cam = R(rvec) x_world + tvec``.

        Returns:
            ``(rvec, tvec)``, each shape (3,): Rodrigues vector [rad] and translation [m].
        """
        R_cam_world = self.R_world_cam.T
        rvec = cast(NDArray[np.float64], cv2.Rodrigues(R_cam_world)[0])  # float64 in, float64 out
        return rvec.reshape(3), -R_cam_world @ self.p_world_cam

    def project(self, points_world: ArrayLike) -> NDArray[np.float64]:
        """Pixel coordinates, shape (N, 2), of world points, shape (N, 3) (module convention).

        Points behind the camera (z_cam <= 0) come back as NaN.
        """
        p_cam = self.world_to_cam(points_world)
        z = p_cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = p_cam[:, :2] / z[:, None]
        xn = self._distort(xn)
        uv = xn @ self.K[:2, :2].T + self.K[:2, 2]
        uv[z <= 0] = np.nan
        return uv

    def _distort(self, xn: NDArray[np.float64]) -> NDArray[np.float64]:
        if not np.any(self.dist):
            return xn
        k1, k2, p1, p2, k3 = self.dist
        x, y = xn[:, 0], xn[:, 1]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def normalized(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Undistorted normalised image coordinates (x/z, y/z), shape (N, 2), of pixels (N, 2)."""
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if not np.any(self.dist):
            return (uv - self.K[:2, 2]) / np.diag(self.K)[:2]
        out = cast(NDArray[np.float64], cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.dist))
        return out.reshape(-1, 2)

    def pixel_rays(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Unit directions in the world, shape (N, 3), of the rays through pixels (N, 2).

        Every ray starts at :attr:`p_world_cam`.
        """
        xn = self.normalized(pixels)
        d_cam = np.concatenate([xn, np.ones((xn.shape[0], 1))], axis=1)
        d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
        return d_cam @ self.R_world_cam.T

    def intersect_plane(
        self, pixels: ArrayLike, plane_point: ArrayLike, plane_normal: ArrayLike
    ) -> NDArray[np.float64]:
        """World points, shape (N, 3), where the rays of ``pixels`` (N, 2) meet a plane.

        Rays parallel to the plane or meeting it behind the camera give NaN.
        """
        d = self.pixel_rays(pixels)
        n = np.asarray(plane_normal, dtype=float)
        n = n / np.linalg.norm(n)
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((np.asarray(plane_point, dtype=float) - self.p_world_cam) @ n) / denom
        t = np.where((np.abs(denom) > 1e-12) & (t > 0), t, np.nan)
        return self.p_world_cam + t[:, None] * d

    def in_image(self, pixels: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether pixels (N, 2) lie inside the image, at least ``margin`` [px] from its edge."""
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        lo = -0.5 + margin
        return (
            (uv[:, 0] >= lo) & (uv[:, 0] <= self.width - 0.5 - margin)
            & (uv[:, 1] >= lo) & (uv[:, 1] <= self.height - 0.5 - margin)
        )
