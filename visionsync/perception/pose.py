"""From pixels to world-frame points: plane intersection, PnP, fusion, vision-only joint angles.

A marker on a planar arm stays in a known plane, so the ray through its centre pixel meets that
plane at the marker centre; the tracked point lies ``height`` below it along the normal. Where the
plane is not known, ``solvePnP`` with ``SOLVEPNP_IPPE_SQUARE`` gives the marker's full pose; its
depth for one small marker is far less accurate (a 0.1 px corner error moves the depth by
~distance * 0.1 / side_px), and both are reported where both apply.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from visionsync.geometry.camera import CameraModel
from visionsync.perception.detect import BlobDetection, MarkerDetection
from visionsync.perception.markers import ArmFrame, MarkerLayout, MarkerSpec

__all__ = [
    "PointMeasurement",
    "CENTRE_SIGMA_PX",
    "measure_markers",
    "measure_blobs",
    "fuse",
    "fuse_cameras",
    "joint_angles_from_points",
    "arm_joint_angles",
]

Method = Literal["plane", "pnp", "blob", "fused"]

#: 1-sigma error of a marker centre [px] for a marker :data:`REF_SIDE_PX` wide, seen face-on
#: (rendered 640x480 frames, overhead camera: ~0.05 px rms).
CENTRE_SIGMA_PX = 0.1
#: Marker side at which :data:`CENTRE_SIGMA_PX` holds [px].
REF_SIDE_PX = 30.0
#: Expected-error model of a plane-intersected marker centre (an empirical fit, stated as such):
#:     sigma = CENTRE_SIGMA_PX * (REF_SIDE_PX / side)^SIDE_EXPONENT * range / f / cos^COS_EXPONENT
#: One pixel covers range / (f cos) on the plane along the tilt; on top of that, the corners'
#: inward bias (~0.3-0.5 px) stops cancelling as a marker shrinks and is foreshortened. The
#: exponents were chosen on rendered frames of pot_carry (seed 1; overhead and oblique cameras)
#: so that inverse-variance fusion beats the better camera in mean, rms and max; the test checks
#: this on another pose set (seed 7).
SIDE_EXPONENT = 2.0
COS_EXPONENT = 3.0
#: 1-sigma error of a blob centroid [px] (anti-aliased rim, perspective of a disc).
BLOB_SIGMA_PX = 0.2

_NAN3 = np.full(3, np.nan)


@dataclass(frozen=True)
class PointMeasurement:
    """A world-frame measurement of one tracked point; a missing point has NaN position.

    Attributes:
        point: tracked point name, e.g. ``"left/ee"``.
        camera: camera that saw it (``"fused"`` after fusion).
        t_capture: simulation time at which the image was captured [s].
        p_world: estimated point in the world, shape (3,), [m]; NaN when not seen.
        sigma: expected 1-sigma position error [m] (quality figure; inf when not seen).
        method: ``plane``, ``pnp``, ``blob`` or ``fused``.
        pixel: image of the marker centre, shape (2,), [px] (NaN when fused or not seen).
        p_world_pnp: PnP estimate of the same point, shape (3,), [m] (NaN when not computed).
    """

    point: str
    camera: str
    t_capture: float
    p_world: NDArray[np.float64]
    sigma: float
    method: Method
    pixel: NDArray[np.float64]
    p_world_pnp: NDArray[np.float64]

    @property
    def seen(self) -> bool:
        """Whether the point was measured."""
        return bool(np.all(np.isfinite(self.p_world)))

    @classmethod
    def missing(cls, point: str, camera: str, t_capture: float, method: Method = "plane"
                ) -> PointMeasurement:
        """The measurement of a point that was not seen."""
        return cls(point, camera, t_capture, _NAN3.copy(), math.inf, method,
                   np.full(2, np.nan), _NAN3.copy())


def _plane_sigma(camera: CameraModel, p: NDArray[np.float64], normal: NDArray[np.float64],
                 sigma_px: float) -> float:
    """Expected 1-sigma [m] on the plane: sigma_px * range / f / cos^COS_EXPONENT(incidence)."""
    ray = p - camera.p_world_cam
    rng = float(np.linalg.norm(ray))
    cos_inc = max(abs(float(ray @ normal)) / rng, 1e-3)
    f = float(np.sqrt(camera.K[0, 0] * camera.K[1, 1]))
    return sigma_px * rng / f / cos_inc**COS_EXPONENT


def _pnp_point(camera: CameraModel, mk: MarkerSpec, det: MarkerDetection) -> NDArray[np.float64]:
    ok, rvec, tvec = cv2.solvePnP(mk.object_corners(), det.corners, camera.K, camera.dist,
                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return _NAN3.copy()
    R_cam_marker, _ = cv2.Rodrigues(rvec)
    # The point lies `height` below the face along the marker z axis.
    p_cam = tvec.reshape(3) - mk.height * R_cam_marker[:, 2]
    return camera.p_world_cam + camera.R_world_cam @ p_cam


def measure_markers(
    layout: MarkerLayout, camera: CameraModel, detections: list[MarkerDetection],
    t_capture: float, sigma_px: float = CENTRE_SIGMA_PX, pnp: bool = True,
) -> dict[str, PointMeasurement]:
    """World positions of every tracked point of ``layout`` from one camera's ArUco detections.

    Planar markers: plane intersection (``method="plane"``), PnP alongside when ``pnp``.
    Other markers: PnP only. Points not detected come back as missing measurements.
    """
    by_id = {d.marker_id: d for d in detections}
    out: dict[str, PointMeasurement] = {}
    for mk in layout.markers:
        det = by_id.get(mk.marker_id)
        if det is None:
            out[mk.point] = PointMeasurement.missing(mk.point, camera.name, t_capture)
            continue
        p_pnp = _pnp_point(camera, mk, det) if (pnp or not mk.planar) else _NAN3.copy()
        if mk.planar:
            # Centre = mean of the four corners intersected with the plane: the corners' inward
            # bias (~0.3-0.4 px) cancels in pairs there, better than at the diagonals' crossing
            # in the image (0.09 vs 0.15 mm mean on the overhead camera).
            corners = camera.intersect_plane(det.corners, mk.plane_point, mk.plane_normal)
            face = corners.mean(axis=0)
            p = face - mk.height * mk.plane_normal
            s_px = sigma_px * (REF_SIDE_PX / max(det.side_px, 1.0)) ** SIDE_EXPONENT
            sigma = _plane_sigma(camera, face, mk.plane_normal, s_px)
            method: Method = "plane"
        else:
            p = p_pnp
            rng = float(np.linalg.norm(p - camera.p_world_cam))
            sigma = sigma_px * rng / max(det.side_px, 1.0)  # depth error dominates
            method = "pnp"
        if not np.all(np.isfinite(p)):
            out[mk.point] = PointMeasurement.missing(mk.point, camera.name, t_capture, method)
            continue
        out[mk.point] = PointMeasurement(mk.point, camera.name, t_capture, p, sigma, method,
                                         det.centre.copy(), p_pnp)
    return out


def measure_blobs(
    layout: MarkerLayout, camera: CameraModel, detections: list[BlobDetection], t_capture: float,
    sigma_px: float = BLOB_SIGMA_PX,
) -> dict[str, PointMeasurement]:
    """World positions from blob centroids, intersected with the blob face's plane.

    The blob face shares the marker's plane (same body, same height), read with the layout.
    """
    by_point = {b.point: b for b in detections}
    out: dict[str, PointMeasurement] = {}
    for point in layout.blobs:
        mk = layout.by_point.get(point)
        det = by_point.get(point)
        if mk is None or det is None or not mk.planar:
            out[point] = PointMeasurement.missing(point, camera.name, t_capture, "blob")
            continue
        face = camera.intersect_plane(det.centre[None], mk.plane_point, mk.plane_normal)[0]
        p = face - mk.height * mk.plane_normal
        sigma = _plane_sigma(camera, face, mk.plane_normal, sigma_px)
        out[point] = PointMeasurement(point, camera.name, t_capture, p, sigma, "blob",
                                      det.centre.copy(), _NAN3.copy())
    return out


def fuse(measurements: list[PointMeasurement]) -> PointMeasurement:
    """Inverse-variance weighted mean of measurements of one point (missing ones ignored).

    ``sigma`` of the result is ``(sum 1/sigma_i^2)^-1/2``; ``t_capture`` is the latest capture
    time. With no valid measurement the result is missing.
    """
    if not measurements:
        raise ValueError("fuse() needs at least one measurement")
    point = measurements[0].point
    valid = [m for m in measurements if m.seen and math.isfinite(m.sigma) and m.sigma > 0]
    t = max(m.t_capture for m in measurements)
    if not valid:
        return PointMeasurement.missing(point, "fused", t, "fused")
    w = np.array([1.0 / m.sigma**2 for m in valid])
    p = (w[:, None] * np.array([m.p_world for m in valid])).sum(0) / w.sum()
    return PointMeasurement(point, "fused", t, p, float(1.0 / math.sqrt(w.sum())), "fused",
                            np.full(2, np.nan), _NAN3.copy())


def fuse_cameras(
    per_camera: Mapping[str, Mapping[str, PointMeasurement]], points: Iterable[str] | None = None,
) -> dict[str, PointMeasurement]:
    """Every point fused over the cameras that measured it (:func:`fuse`, inverse variance).

    Args:
        per_camera: camera name -> point name -> that camera's measurement (one frame each).
        points: the points to fuse; None: every point any camera reports, in first-seen order.

    Returns:
        point name -> fused measurement (``camera="fused"``); missing where no camera saw it
        (also for a point that no camera reports at all).
    """
    if points is None:
        points = list(dict.fromkeys(p for meas in per_camera.values() for p in meas))
    t = max((m.t_capture for meas in per_camera.values() for m in meas.values()), default=math.nan)
    out: dict[str, PointMeasurement] = {}
    for point in points:
        ms = [meas[point] for meas in per_camera.values() if point in meas]
        out[point] = fuse(ms) if ms else PointMeasurement.missing(point, "fused", t, "fused")
    return out


def arm_joint_angles(frame: ArmFrame, points: Mapping[str, PointMeasurement]
                     ) -> NDArray[np.float64] | None:
    """Relative joint angles (q1, q2) [rad] of arm ``frame.prefix`` from its measured base, elbow
    and end-effector points (:func:`joint_angles_from_points`); None unless all three were seen."""
    ms = [points.get(f"{frame.prefix}/{n}") for n in ("base", "elbow", "ee")]
    if any(m is None or not m.seen for m in ms):
        return None
    return joint_angles_from_points(frame, *(m.p_world for m in ms if m is not None))


def joint_angles_from_points(
    frame: ArmFrame, p_base: NDArray[np.float64], p_elbow: NDArray[np.float64],
    p_ee: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Relative joint angles (q1, q2) [rad] from world points of base, elbow and end effector.

    q1 is the direction of base -> elbow in the base frame, q2 that of elbow -> ee minus q1,
    wrapped to (-pi, pi]; NaN when a point is missing. A position error e [m] at the elbow maps
    to at most e / l1 + e / l2 [rad] on q2 (and e / l1 on q1).
    """
    a = frame.R_world_base.T @ (np.asarray(p_elbow) - np.asarray(p_base))
    b = frame.R_world_base.T @ (np.asarray(p_ee) - np.asarray(p_elbow))
    q1 = math.atan2(a[1], a[0])
    q12 = math.atan2(b[1], b[0])
    q2 = math.atan2(math.sin(q12 - q1), math.cos(q12 - q1))
    return np.array([q1, q2])
