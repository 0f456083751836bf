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
field would. The maps are built once per camera, with OpenCV: the distorting one by undistorting
every output pixel (``cv2.undistortPoints`` run to convergence, after a monotonicity check of the
radial model), the rectifying one with ``cv2.initUndistortRectifyMap``.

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

    def check_invertible(self, r_max: float) -> None:
        """Check that the radial model can be inverted for distorted radii up to ``r_max``.

        The radial part ``f(r) = r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` maps an ideal radius to a
        distorted one; it is invertible over the image when it rises monotonically,
        ``f'(r) = 1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6 > 0``, from the centre to the ideal radius
        whose image is ``r_max`` (the corner of the frame). Checked on a grid of ideal radii (the
        grid doubles until ``f`` reaches ``r_max``) before any iteration: a folding lens is
        refused in milliseconds (k1 = -1.5 on a 640 x 480 frame: 19 ms for the whole
        :class:`DistortionRemap`, 4.7 s when Newton's method had to run out of steps first).
        The tangential terms are left to the residual check of :meth:`undistort`.

        Args:
            r_max: largest distorted radius to invert, normalised (``|x_d|``).

        Raises:
            ConfigError: if ``f`` stops rising before it reaches ``r_max`` (the distortion folds
                back inside the field of view).
        """
        k1, k2, _, _, k3 = self.coeffs
        if r_max <= 0.0 or not (k1 or k2 or k3):
            return
        r_hi = float(r_max)
        for _ in range(8):  # ideal radii up to 128 r_max: beyond, f(r) / r < 1/128 is a fold too
            r = np.linspace(0.0, r_hi, 1025)
            r2 = r * r
            f = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
            df = 1 + r2 * (3 * k1 + r2 * (5 * k2 + 7 * k3 * r2))
            reached = np.flatnonzero(f >= r_max)
            end = int(reached[0]) + 1 if reached.size else r.size
            if np.any(df[:end] <= 0.0) or np.any(np.diff(f[:end]) <= 0.0):
                break
            if reached.size:
                return
            r_hi *= 2.0
        raise ConfigError(self._fold_message())

    def _fold_message(self) -> str:
        return (f"distortion {self.coeffs.tolist()} cannot be inverted over the image: "
                "it folds back inside the field of view (reduce |k1|, |k2| or |k3|)")

    def undistort(
        self, xd: ArrayLike, tol: float = 1e-14, max_iter: int = 1000
    ) -> NDArray[np.float64]:
        """Ideal normalised coordinates, shape (N, 2), of distorted ones, shape (N, 2).

        OpenCV's iterative undistortion (``cv2.undistortPoints`` with a termination criterion;
        ``undistortPointsIter`` before OpenCV 5) run to convergence: each point iterates until
        ``|distort(x) - x_d| < tol`` or ``max_iter`` steps. OpenCV's default runs 5 fixed steps,
        which leaves tenths of a pixel at the corners of a strongly distorted image; converged,
        it agrees with a Newton solution to 2e-14 (1e-11 px at f = 579 px; measured over a
        640 x 480 frame for k1 from -0.45 to 0.15). Points close to a fold converge slowly (for
        a pure k1 the fixed-point step contracts by ``|2 k1 r^2 / (1 + k1 r^2)|``, r the ideal
        radius), hence the generous ``max_iter``: only those points use it.

        Args:
            xd: distorted normalised coordinates, shape (N, 2).
            tol: convergence threshold on the residual, normalised.
            max_iter: iteration limit per point.

        Raises:
            ConfigError: if the model is not invertible there (the radial model folds back
                before the largest radius of ``xd``, see :meth:`check_invertible`, or the
                iteration leaves a residual above 1e-9).
        """
        target = np.asarray(xd, dtype=float).reshape(-1, 2)
        if self.is_identity or target.shape[0] == 0:
            return target.copy()
        self.check_invertible(float(np.max(np.hypot(target[:, 0], target[:, 1]))))
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, max_iter, tol)
        src = np.ascontiguousarray(target.reshape(-1, 1, 2))
        eye = np.eye(3)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
            out = cv2.undistortPointsIter(src, eye, self.coeffs, None, None, criteria)
        else:  # OpenCV 5: undistortPoints takes the criterion
            out = cv2.undistortPoints(src, eye, self.coeffs, None, None, None, criteria)
        x = np.asarray(out, dtype=float).reshape(-1, 2)
        residual = self.distort(x) - target
        if not np.all(np.abs(residual) < 1e-9):
            worst = float(np.max(np.abs(residual)))
            raise ConfigError(f"{self._fold_message()}; undistorting leaves a residual of {worst:.1e}")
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
        # For each canvas pixel, the frame pixel its ray lands on (distort, in double precision,
        # stored as float32).
        map_x, map_y = cv2.initUndistortRectifyMap(
            K, self.lens.coeffs, None, K_new, (self.pinhole.width, self.pinhole.height),
            cv2.CV_32FC1)
        self._maps = (cast(NDArray[np.float32], map_x), cast(NDArray[np.float32], map_y))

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
