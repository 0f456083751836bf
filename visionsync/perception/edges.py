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

The same mid-level crossings locate a square's corners without the detector's inward bias
(:func:`refine_square_corners`): fit a straight line to the crossings along each edge and
intersect neighbouring lines. On rendered markers this takes the corner error from ~0.27 px rms
(ArUco's sub-pixel refinement, ~0.3 px inside) to ~0.05 px, which is what a camera pose from a
few small markers needs. It assumes straight edges: rectify a distorted image first.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["EdgeSamples", "edge_offsets", "fit_shift_inset", "corner_offsets", "refine_square_corners"]


@dataclass(frozen=True)
class EdgeSamples:
    """Signed offsets of rendered edges from projected ones.

    Attributes:
        normals: inward unit normals of the sampled edge points, shape (N, 2).
        offsets: rendered edge minus projected edge along the inward normal, shape (N,), [px].
    """

    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]


def _edges(
    corners: NDArray[np.float64],
) -> Iterator[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]:
    """Each edge of a square with corners (4, 2): its ends ``a`` (corner k), ``b`` (corner k + 1)
    and its unit normal ``n`` pointing into the square."""
    centre = corners.mean(axis=0)
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        t_dir = (b - a) / np.linalg.norm(b - a)
        n = np.array([-t_dir[1], t_dir[0]])
        if (centre - a) @ n < 0:
            n = -n
        yield a, b, n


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
    normals, offsets = [], []
    half = 0.5 * cell_px
    steps = np.linspace(-half, half, max(9, int(4 * half) + 1))
    for a, b, n in _edges(corners):
        for s in np.linspace(0.2, 0.8, samples_per_edge):
            off = _crossing(img, a + s * (b - a), n, steps)
            if off is not None:
                normals.append(n)
                offsets.append(off)
    return EdgeSamples(np.array(normals).reshape(-1, 2), np.array(offsets))


def _crossing(img: NDArray[np.float32], p: NDArray[np.float64], n: NDArray[np.float64],
              steps: NDArray[np.float64]) -> float | None:
    """Offset [px] along ``n`` from ``p`` where the profile (light outside, dark inside) crosses
    its mid level; None without contrast (occluded, blurred) or without a crossing."""
    pts = p[None] + steps[:, None] * n[None]
    prof = cv2.remap(img, pts[:, 0].astype(np.float32).reshape(1, -1),
                     pts[:, 1].astype(np.float32).reshape(1, -1), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).reshape(-1).astype(float)
    hi, lo = prof[:2].mean(), prof[-2:].mean()
    if hi - lo < 40:  # no contrast: occluded or blurred
        return None
    mid = 0.5 * (hi + lo)
    below = np.flatnonzero(prof < mid)
    if below.size == 0 or below[0] == 0:
        return None
    j = below[0]
    frac = (prof[j - 1] - mid) / (prof[j - 1] - prof[j])
    return float(steps[j - 1] + frac * (steps[j] - steps[j - 1]))


def refine_square_corners(
    gray: NDArray[np.uint8], corners: NDArray[np.float64], cell_px: float,
    samples_per_edge: int = 15, iterations: int = 2, min_samples: int = 5,
) -> NDArray[np.float64] | None:
    """Corners (4, 2) [px] of a dark square from straight lines fitted to its rendered edges.

    Starting from ``corners`` (e.g. ArUco's, in the same order), each edge is sampled on its
    middle 70 % with profiles along the normal over +-half a cell (white quiet zone outside, black
    border inside); a total-least-squares line through the mid-level crossings replaces the edge
    and neighbouring lines are intersected. Two iterations converge from a start within a pixel.

    Returns:
        The refined corners, or None when an edge has fewer than ``min_samples`` crossings
        (occluded, or too little contrast).
    """
    img = gray.astype(np.float32)
    c = np.asarray(corners, dtype=float).reshape(4, 2).copy()
    half = 0.5 * cell_px
    steps = np.linspace(-half, half, max(9, int(8 * half) + 1))
    for _ in range(iterations):
        lines = []
        for a, b, n in _edges(c):
            pts = []
            for s in np.linspace(0.15, 0.85, samples_per_edge):
                p = a + s * (b - a)
                off = _crossing(img, p, n, steps)
                if off is not None:
                    pts.append(p + off * n)
            if len(pts) < min_samples:
                return None
            P = np.array(pts)
            mu = P.mean(axis=0)
            direction = np.linalg.svd(P - mu)[2][0]
            lines.append(np.cross(np.append(mu, 1.0), np.append(mu + direction, 1.0)))
        new = []
        for k in range(4):
            x = np.cross(lines[(k - 1) % 4], lines[k])
            if abs(x[2]) < 1e-12:
                return None
            new.append(x[:2] / x[2])
        c = np.array(new)
    return c


def fit_shift_inset(
    normals: NDArray[np.float64], offsets: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float, float]:
    """Least-squares ``o = n . s + i``; returns (shift s (2,) [px], inset i [px], rms residual)."""
    if len(offsets) < 3:
        return np.full(2, np.nan), float("nan"), float("nan")
    A = np.column_stack([normals, np.ones(len(offsets))])
    x = cast(NDArray[np.float64], np.linalg.lstsq(A, offsets, rcond=None)[0])  # stubs: floating[Any]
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
