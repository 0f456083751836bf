"""An ArUco-independent check of the camera model: rendered square edges against their projection.

Detected ArUco corners sit a fraction of a pixel inside the true corners; a half-pixel slip of
the principal point would look similar in corner errors. The rendered black border of a marker
tells the two apart without the detector: along the normal of each projected edge, the rendered
intensity crosses halfway between the white quiet zone and the black border exactly at the edge
(anti-aliasing and texture filtering are symmetric). Fitting offsets

    o_k = n_k . s + i        (n_k: inward unit normal of edge sample k)

gives a global image shift ``s`` [px] (a camera-model slip) and an inward inset ``i`` [px]
(a size error). The same fit on corner errors (d_k = s + i u_k, u_k: inward diagonal direction)
gives the detector's shift and inset.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["EdgeSamples", "edge_offsets", "fit_shift_inset", "corner_offsets"]


@dataclass(frozen=True)
class EdgeSamples:
    """Signed offsets of rendered edges from projected ones.

    Attributes:
        normals: inward unit normals of the sampled edge points, shape (N, 2).
        offsets: rendered edge minus projected edge along the inward normal, shape (N,), [px].
    """

    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]


def edge_offsets(
    gray: NDArray[np.uint8], corners: NDArray[np.float64], cell_px: float,
    samples_per_edge: int = 7,
) -> EdgeSamples:
    """Offsets of the rendered outer edge of a dark square with projected corners (4, 2) [px].

    Profiles run along each edge's normal from half a cell outside to half a cell inside, at
    points on the middle 60 % of the edge; the crossing of the mid level between the profile's
    ends (white quiet zone, black border) is located by linear interpolation.
    """
    img = gray.astype(np.float32)
    centre = corners.mean(axis=0)
    normals, offsets = [], []
    half = 0.5 * cell_px
    steps = np.linspace(-half, half, max(9, int(4 * half) + 1))
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        t_dir = (b - a) / np.linalg.norm(b - a)
        n = np.array([-t_dir[1], t_dir[0]])
        if (centre - a) @ n < 0:
            n = -n
        for s in np.linspace(0.2, 0.8, samples_per_edge):
            p = a + s * (b - a)
            pts = p[None] + steps[:, None] * n[None]
            prof = cv2.remap(img, pts[:, 0].astype(np.float32).reshape(1, -1),
                             pts[:, 1].astype(np.float32).reshape(1, -1), cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE).reshape(-1).astype(float)
            hi, lo = prof[:2].mean(), prof[-2:].mean()
            if hi - lo < 40:  # no contrast: occluded or blurred
                continue
            mid = 0.5 * (hi + lo)
            below = np.flatnonzero(prof < mid)
            if below.size == 0 or below[0] == 0:
                continue
            j = below[0]
            frac = (prof[j - 1] - mid) / (prof[j - 1] - prof[j])
            normals.append(n)
            offsets.append(steps[j - 1] + frac * (steps[j] - steps[j - 1]))
    return EdgeSamples(np.array(normals).reshape(-1, 2), np.array(offsets))


def fit_shift_inset(
    normals: NDArray[np.float64], offsets: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float, float]:
    """Least-squares ``o = n . s + i``; returns (shift s (2,) [px], inset i [px], rms residual)."""
    if len(offsets) < 3:
        return np.full(2, np.nan), float("nan"), float("nan")
    A = np.column_stack([normals, np.ones(len(offsets))])
    x, *_ = np.linalg.lstsq(A, offsets, rcond=None)
    res = offsets - A @ x
    return x[:2], float(x[2]), float(np.sqrt(np.mean(res**2)))


def corner_offsets(
    detected: NDArray[np.float64], true: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Corner errors as fit inputs: the inward diagonal direction as 'normal' and the
    displacement along it.

    With ``d = s + i u`` (u: unit inward diagonal direction of the corner), ``d . u = s . u + i``
    has the form :func:`fit_shift_inset` fits. (Splitting ``d`` per image axis and dividing by
    ``u_e`` instead weights a corner by ``1 / u_e^2``, which blows up for a marker turned by
    ~45 deg, where one component of ``u`` nearly vanishes.)

    Returns ``(normals (4, 2), offsets (4,))`` for :func:`fit_shift_inset`.
    """
    centre = true.mean(axis=0)
    u = centre - true
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    offsets = np.sum((detected - true) * u, axis=1)
    return u, offsets
