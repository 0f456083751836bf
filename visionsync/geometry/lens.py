"""Synthetic lens distortion: OpenCV's (k1, k2, p1, p2, k3) model applied to rendered frames.

MuJoCo renders an ideal pinhole. A real lens bends rays; OpenCV models it on normalised image
coordinates (x, y) = (X/Z, Y/Z) with r^2 = x^2 + y^2 ("plumb_bob", Brown-Conrady)::

    x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y
    u = fx x_d + cx,   v = fy y_d + cy

A distorted frame is made by *remapping*: every output pixel (u, v) looks up the ideal image at
the undistorted point of (u, v). Barrel distortion (k1 < 0) pulls the scene inwards, so the output
border sees rays outside the ideal field of view; the ideal image is therefore rendered on a
larger *canvas* with the same focal length (``Remap.canvas_*``), as a real lens with a wider
field would. The maps are built once per camera.

The vision pipeline goes the other way (:class:`Rectifier`): it remaps a distorted frame, with the
camera model it *believes* (true or calibrated), onto an ideal pinhole image and detects markers
there. Detecting in the distorted frame and undistorting the corners afterwards is biased: the
marker's edges are curved there and the corner refinement fits straight lines (measured on the
pot_carry base markers at k1 = -0.2: 1.0 px rms corner error against 0.3 px after rectifying).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import cast

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.errors import ConfigError
from visionsync.geometry.camera import CameraModel

__all__ = ["LensDistortion", "DistortionRemap", "Rectifier", "parse_distortion"]


def parse_distortion(text: str) -> tuple[float, float, float, float, float]:
    """``"k1,k2,p1,p2,k3"`` (fewer values are padded with zeros) as a 5-tuple.

    Raises:
        ConfigError: non-numeric or non-finite values, or more than five of them.
    """
    parts = [p.strip() for p in text.split(",") if p.strip()]
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise ConfigError(f"distortion must be numbers k1,k2,p1,p2,k3; got {text!r}") from exc
    if not 1 <= len(values) <= 5:
        raise ConfigError(f"distortion takes 1 to 5 values k1,k2,p1,p2,k3; got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"distortion must be finite numbers k1,k2,p1,p2,k3; got {text!r}")
    values += [0.0] * (5 - len(values))
    return (values[0], values[1], values[2], values[3], values[4])


@dataclass(frozen=True)
class LensDistortion:
    """OpenCV lens distortion on normalised image coordinates.

    Attributes:
        coeffs: (k1, k2, p1, p2, k3), shape (5,), dimensionless.
    """

    coeffs: NDArray[np.float64]

    def __post_init__(self) -> None:
        c = np.array(self.coeffs, dtype=float).reshape(-1)
        if c.shape != (5,) or not np.all(np.isfinite(c)):
            raise ConfigError(f"distortion needs 5 finite coefficients k1,k2,p1,p2,k3; got {c}")
        c.setflags(write=False)
        object.__setattr__(self, "coeffs", c)

    @property
    def is_identity(self) -> bool:
        """Whether every coefficient is zero (an ideal pinhole)."""
        return not np.any(self.coeffs)

    def distort(self, xn: ArrayLike) -> NDArray[np.float64]:
        """Distorted normalised coordinates, shape (N, 2), of ideal ones, shape (N, 2)."""
        k1, k2, p1, p2, k3 = self.coeffs
        p = np.asarray(xn, dtype=float).reshape(-1, 2)
        x, y = p[:, 0], p[:, 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def _jacobian(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        k1, k2, p1, p2, k3 = self.coeffs
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        d_radial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
        J = np.empty(x.shape + (2, 2))
        J[..., 0, 0] = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x
        J[..., 0, 1] = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
        J[..., 1, 0] = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
        J[..., 1, 1] = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x
        return J

    def undistort(
        self, xd: ArrayLike, tol: float = 1e-13, max_iter: int = 50
    ) -> NDArray[np.float64]:
        """Ideal normalised coordinates, shape (N, 2), of distorted ones, shape (N, 2).

        Newton's method on ``distort(x) = x_d`` from ``x = x_d`` (quadratic convergence; OpenCV's
        default ``undistortPoints`` runs 5 fixed-point steps, which leaves tenths of a pixel at
        the corners of a strongly distorted image).

        Raises:
            ConfigError: if the model is not invertible there (the point lies beyond the radius
                where the distortion folds back).
        """
        target = np.asarray(xd, dtype=float).reshape(-1, 2)
        if self.is_identity:
            return target.copy()
        x = target.copy()
        for _ in range(max_iter):
            residual = self.distort(x) - target
            if np.max(np.abs(residual), initial=0.0) < tol:
                break
            J = self._jacobian(x[:, 0], x[:, 1])
            x = x - np.linalg.solve(J, residual[..., None])[..., 0]
        residual = self.distort(x) - target
        if not np.all(np.abs(residual) < 1e-9):
            raise ConfigError(
                f"distortion {self.coeffs.tolist()} cannot be inverted over the image: "
                "it folds back inside the field of view (reduce |k1|, |k2| or |k3|)"
            )
        return x


@dataclass(frozen=True)
class DistortionRemap:
    """Remap maps from an ideal canvas render to a distorted ``width`` x ``height`` frame.

    Attributes:
        K: intrinsics of the distorted camera (and of the ideal one), shape (3, 3), [px].
        lens: the distortion applied.
        width, height: output image size [px].
        pad: canvas margin on each side (x, y) [px]; the canvas is
            ``(width + 2 pad_x) x (height + 2 pad_y)`` with the same focal length.
        map_x, map_y: for each output pixel, the canvas pixel it samples, shape (H, W), float32.
    """

    K: NDArray[np.float64]
    lens: LensDistortion
    width: int
    height: int
    pad: tuple[int, int] = field(init=False)
    map_x: NDArray[np.float32] = field(init=False, repr=False)
    map_y: NDArray[np.float32] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=float)
        object.__setattr__(self, "K", K)
        u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        pix = np.stack([u.ravel(), v.ravel()], axis=1)
        xd = (pix - K[:2, 2]) / np.diag(K)[:2]
        ideal = self.lens.undistort(xd) * np.diag(K)[:2] + K[:2, 2]
        # Canvas margin: how far outside the output frame the ideal sample points reach (+1 px
        # for the bilinear neighbour).
        over_x = max(-ideal[:, 0].min(), ideal[:, 0].max() - (self.width - 1), 0.0)
        over_y = max(-ideal[:, 1].min(), ideal[:, 1].max() - (self.height - 1), 0.0)
        pad = (0, 0)
        if not self.lens.is_identity:
            pad = (int(math.ceil(over_x)) + 1, int(math.ceil(over_y)) + 1)
        object.__setattr__(self, "pad", pad)
        mx = (ideal[:, 0] + pad[0]).reshape(self.height, self.width).astype(np.float32)
        my = (ideal[:, 1] + pad[1]).reshape(self.height, self.width).astype(np.float32)
        object.__setattr__(self, "map_x", mx)
        object.__setattr__(self, "map_y", my)

    @property
    def canvas_size(self) -> tuple[int, int]:
        """(width, height) of the ideal canvas to render [px]."""
        return (self.width + 2 * self.pad[0], self.height + 2 * self.pad[1])

    @property
    def canvas_K(self) -> NDArray[np.float64]:
        """Intrinsics of the ideal canvas: same focal length, principal point shifted by pad."""
        K = self.K.copy()
        K[0, 2] += self.pad[0]
        K[1, 2] += self.pad[1]
        return K

    def apply(self, canvas: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Distorted frame, shape (height, width[, C]), from an ideal canvas render."""
        expected = self.canvas_size
        if canvas.shape[1] != expected[0] or canvas.shape[0] != expected[1]:
            got = f"{canvas.shape[1]}x{canvas.shape[0]}"
            raise ConfigError(f"canvas must be {expected[0]}x{expected[1]} px; got {got}")
        if self.lens.is_identity:
            return canvas
        out = cv2.remap(canvas, self.map_x, self.map_y, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        return cast(NDArray[np.uint8], out)  # remap keeps the source's dtype


class Rectifier:
    """Undistorts frames of a camera with a given model onto an ideal pinhole canvas.

    The canvas keeps the model's focal length (K_new = K, principal point shifted by the pad) and
    is padded so that every pixel of the distorted frame lands inside it: barrel distortion
    (k1 < 0) pushes the rectified image outwards, and a canvas of the frame's own size would cut
    off markers near the frame's border. With zero coefficients it is the identity.

    Args:
        camera: the model the pipeline uses (its ``dist`` is undone).

    Attributes:
        camera: that model.
        pinhole: the canvas as a camera: same pose, ``dist`` zero, intrinsics of the canvas.
        pad: canvas margin (x, y) [px] on each side.
    """

    def __init__(self, camera: CameraModel) -> None:
        self.camera = camera
        self.lens = LensDistortion(np.asarray(camera.dist, dtype=float))
        if self.lens.is_identity:
            self.pad = (0, 0)
            self.pinhole = camera
            self._maps: tuple[NDArray[np.float32], NDArray[np.float32]] | None = None
            return
        K, w, h = np.asarray(camera.K), camera.width, camera.height
        f, c = np.diag(K)[:2], K[:2, 2]
        # Where the border of the distorted frame falls in the ideal image.
        edge_u = np.arange(-0.5, w, 1.0)
        edge_v = np.arange(-0.5, h, 1.0)
        border = np.vstack([
            np.column_stack([edge_u, np.full_like(edge_u, -0.5)]),
            np.column_stack([edge_u, np.full_like(edge_u, h - 0.5)]),
            np.column_stack([np.full_like(edge_v, -0.5), edge_v]),
            np.column_stack([np.full_like(edge_v, w - 0.5), edge_v]),
        ])
        ideal = self.lens.undistort((border - c) / f) * f + c
        pad_x = int(math.ceil(max(-0.5 - ideal[:, 0].min(), ideal[:, 0].max() - (w - 0.5), 0.0)))
        pad_y = int(math.ceil(max(-0.5 - ideal[:, 1].min(), ideal[:, 1].max() - (h - 0.5), 0.0)))
        self.pad = (pad_x, pad_y)
        K_new = K.copy()
        K_new[0, 2] += pad_x
        K_new[1, 2] += pad_y
        self.pinhole = replace(camera, width=w + 2 * pad_x, height=h + 2 * pad_y, K=K_new,
                               dist=np.zeros(5))
        u, v = np.meshgrid(np.arange(self.pinhole.width, dtype=float),
                           np.arange(self.pinhole.height, dtype=float))
        xn = (np.stack([u.ravel(), v.ravel()], axis=1) - K_new[:2, 2]) / f
        src = self.lens.distort(xn) * f + c
        shape = (self.pinhole.height, self.pinhole.width)
        self._maps = (src[:, 0].reshape(shape).astype(np.float32),
                      src[:, 1].reshape(shape).astype(np.float32))

    @property
    def is_identity(self) -> bool:
        """Whether the model has no distortion (frames pass through unchanged)."""
        return self._maps is None

    def rectify(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """The ideal-pinhole image of :attr:`pinhole` from a frame of :attr:`camera`."""
        if self._maps is None:
            return image
        if image.shape[0] != self.camera.height or image.shape[1] != self.camera.width:
            got = f"{image.shape[1]}x{image.shape[0]}"
            raise ConfigError(f"frame must be {self.camera.width}x{self.camera.height} px; got {got}")
        out = cv2.remap(image, self._maps[0], self._maps[1], cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        return cast(NDArray[np.uint8], out)  # remap keeps the source's dtype

    def to_frame(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """Canvas pixels, shape (N, 2), as pixels of the distorted frame, shape (N, 2)."""
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if self._maps is None:
            return uv.copy()
        f = np.diag(self.camera.K)[:2]
        xn = (uv - self.pinhole.K[:2, 2]) / f
        return self.lens.distort(xn) * f + self.camera.K[:2, 2]
