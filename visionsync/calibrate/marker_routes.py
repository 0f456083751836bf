"""The camera's pose from scene markers at known world positions (the marker routes).

Frames are rectified with the calibrated lens before detection (ArUco corners found in a
barrel-distorted frame and undistorted afterwards were 1.0 px rms off, 0.3 px after rectifying),
ArUco's corners are replaced by intersections of lines fitted to the rendered edges (0.27 ->
0.05 px rms; ArUco's sit ~0.3 px inside the square), every corner enters ``solvePnP`` at its
known world position (site pose and marker size), and each pose comes with its covariance.
Measured on pot_carry's overhead camera, 640 x 480, 1.3 m above the table: two bases 0.8 m apart
are a weak target for the rotation about the line joining them: only the foreshortening inside
each 31 px marker tells that tilt from a sideways shift, so 0.05 px of corner error leaves
~0.1 deg and ~2 mm there (``sigma_weakest_rotation_deg``). Adding the arm markers with the arms
parked at known joint angles (what a real cell does at start-up) spreads the points over the
image and brings it to ~0.02 deg and ~0.4 mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, cast

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.calibrate.stage import CalibrationStage
from visionsync.calibration.extrinsics import pose_from_points, pose_uncertainty
from visionsync.errors import CalibrationError
from visionsync.geometry.camera import CameraModel
from visionsync.geometry.lens import Rectifier
from visionsync.perception.detect import ArucoMarkerDetector
from visionsync.perception.edges import refine_square_corners
from visionsync.perception.markers import MarkerLayout, MarkerSpec

__all__ = ["marker_routes", "PARK_Q", "CORNER_SIGMA_PX"]

#: Joint angles (shoulder, elbow) [rad] at which the arms are parked, in turn, for the
#: arm-marker route: known configurations (encoders read them exactly), chosen so that the
#: markers do not lie on one line and spread over the image.
PARK_Q = ((0.9, -1.6), (2.3, 1.5), (0.3, 1.3), (1.6, -0.6))


def _marker_corners(
    frame: NDArray[np.uint8], rectifier: Rectifier, detector: ArucoMarkerDetector,
    layout: MarkerLayout, cells: int,
) -> dict[int, NDArray[np.float64]]:
    """Edge-refined corners (4, 2) of every marker seen, in the rectified canvas [px], by id."""
    image = rectifier.rectify(frame)
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    out = {}
    for det in detector.detect(image):
        if det.marker_id not in layout.by_id:
            continue
        c = refine_square_corners(cast(NDArray[np.uint8], gray), det.corners, det.side_px / cells)
        if c is not None:
            out[det.marker_id] = c
    return out


#: Corner accuracy of edge-refined marker corners [px rms per corner], measured against their true
#: projection in frames rectified with the true lens (pot_carry overhead, 640 x 480: 0.03-0.05 px
#: on the base markers, 0.045-0.07 px over all markers, with and without k1 = -0.2). The
#: residuals of a route underestimate it where the pose absorbs part of the error (the weak
#: rotation of the base route), so each route is also reported at this noise.
CORNER_SIGMA_PX = 0.05


def _solve_route(points: list[NDArray[np.float64]], pixels: list[NDArray[np.float64]],
                 camera: CameraModel) -> dict[str, Any]:
    """Camera pose and its covariance from corners at known world positions (pinhole canvas).

    ``uncertainty`` scales the covariance with the residuals' own noise estimate (what a real
    cell can compute); ``uncertainty_at_corner_sigma`` with :data:`CORNER_SIGMA_PX`.
    """
    P, uv = np.vstack(points), np.vstack(pixels)
    if P.shape[0] < 4:
        raise CalibrationError(f"the camera pose needs 4 or more points; got {P.shape[0]}")
    R, p = pose_from_points(P, uv, camera.K, np.zeros(5))
    return {
        "R_world_cam": R, "p_world_cam": p, "points": int(P.shape[0]),
        "uncertainty": pose_uncertainty(P, uv, camera.K, R, p).as_dict(),
        "uncertainty_at_corner_sigma": pose_uncertainty(P, uv, camera.K, R, p,
                                                        sigma_px=CORNER_SIGMA_PX).as_dict(),
    }


@dataclass
class _Sightings:
    """What the frames of the start-up sequence showed of the markers.

    Attributes:
        base: per base marker (by id), its corners (4, 2) in each frame where it was found [px].
        arm_points, arm_pixels: the corners of every arm marker seen with the arms parked at a
            :data:`PARK_Q` configuration, one (4, 3) world [m] and one (4, 2) image [px] per sighting.
        frames: frames rendered.
    """

    base: dict[int, list[NDArray[np.float64]]]
    arm_points: list[NDArray[np.float64]] = field(default_factory=list)
    arm_pixels: list[NDArray[np.float64]] = field(default_factory=list)
    frames: int = 0


def _park(m: mujoco.MjModel, d: mujoco.MjData, arms: list[str], q: tuple[float, float]) -> None:
    """Set every arm's (shoulder, elbow) joint angles to ``q`` [rad] (kinematics not updated)."""
    for arm in arms:
        for joint, qj in zip(("shoulder", "elbow"), q, strict=True):
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{arm}/{joint}")
            d.qpos[m.jnt_qposadr[j]] = qj


def _watch_startup(stage: CalibrationStage, layout: MarkerLayout, rectifier: Rectifier,
                   detector: ArucoMarkerDetector, base: list[MarkerSpec],
                   moving: list[MarkerSpec]) -> _Sightings:
    """The markers' corners (rectified canvas) in the frames of the start-up sequence: the arms as
    the scene parks them, then at each :data:`PARK_Q` in turn (the joint angles restored after)."""
    m, d = stage.model, stage.data
    cells = layout.square_cells
    sightings = _Sightings(base={mk.marker_id: [] for mk in base})
    qpos0 = d.qpos.copy()
    try:
        for park in (None, *PARK_Q):
            if park is not None:
                _park(m, d, layout.arms, park)
            mujoco.mj_kinematics(m, d)
            seen = _marker_corners(stage.renderer.render(d), rectifier, detector, layout, cells)
            sightings.frames += 1
            for mk in base:
                if mk.marker_id in seen:
                    sightings.base[mk.marker_id].append(seen[mk.marker_id])
            if park is None:
                continue
            for mk in moving:
                if mk.marker_id in seen:
                    sightings.arm_points.append(mk.corners_world(d))
                    sightings.arm_pixels.append(seen[mk.marker_id])
    finally:
        d.qpos[:] = qpos0
        mujoco.mj_kinematics(m, d)
    return sightings


def _accumulated_base_corners(
    base: list[MarkerSpec], seen: dict[int, list[NDArray[np.float64]]], d: mujoco.MjData,
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]], float]:
    """Per base marker seen, its corners' world positions and their median image over the frames;
    and the largest deviation of a frame from that median (``corner_scatter_px``)."""
    base_pts, base_pix, scatter = [], [], 0.0
    for mk in base:
        obs = seen[mk.marker_id]
        if obs:
            med = np.median(np.array(obs), axis=0)
            scatter = max(scatter, float(np.max(np.linalg.norm(np.array(obs) - med, axis=2))))
            base_pts.append(mk.corners_world(d))
            base_pix.append(med)
    return base_pts, base_pix, scatter


def marker_routes(
    stage: CalibrationStage, K: NDArray[np.float64], dist: NDArray[np.float64]
) -> dict[str, dict[str, Any]]:
    """Camera pose from scene markers at known world positions (two routes).

    Every frame is rectified with the calibrated lens (``K``, ``dist``) onto an ideal pinhole
    canvas, markers are detected there and their corners refined on the rendered edges
    (:func:`~visionsync.perception.edges.refine_square_corners`); each corner's world position
    follows from the marker's site pose and side.

    * ``base_markers``: the corners of the arm-base markers (fixed to the world), accumulated
      over the frames of the start-up sequence (parked arms, then each :data:`PARK_Q`
      configuration): per corner the median over the frames where the marker was found, so a
      frame where a moving arm covers a base does not spoil it. ``corner_scatter_px`` is the
      largest deviation of a frame from that median (zero for an unoccluded base in a
      deterministic renderer: accumulating removes noise, not the corners' bias).
    * ``arm_markers``: the base corners plus the corners of every arm marker, with the arms
      parked in turn at the known joint configurations :data:`PARK_Q`.

    Each route reports the PnP covariance (``uncertainty``), scaled by the a-posteriori pixel
    noise of its own residuals.
    """
    m, d = stage.model, stage.data
    layout = MarkerLayout(m, d)
    if not layout.markers:
        raise CalibrationError("the scene has no ArUco markers for the marker routes")
    detector = ArucoMarkerDetector(layout.dictionary, ids=set(layout.by_id))
    calibrated = CameraModel(stage.truth.name, stage.truth.width, stage.truth.height, K, dist,
                             np.eye(3), np.zeros(3))
    rectifier = Rectifier(calibrated)
    canvas = rectifier.pinhole
    base = [mk for mk in layout.markers if mk.point.endswith("/base")]
    on_arm = [mk for mk in layout.markers if any(mk.point.startswith(f"{a}/") for a in layout.arms)]
    moving = [mk for mk in on_arm if mk not in base]
    seen = _watch_startup(stage, layout, rectifier, detector, base, moving)
    base_pts, base_pix, scatter = _accumulated_base_corners(base, seen.base, d)
    out: dict[str, dict[str, Any]] = {}
    try:
        out["base_markers"] = _solve_route(base_pts, base_pix, canvas) if base_pts else {
            "error": f"no base marker seen by camera {stage.truth.name!r}"}
        if base_pts:
            out["base_markers"].update(
                frames=seen.frames, markers=len(base_pts), corner_scatter_px=scatter,
                frames_per_marker=[len(seen.base[mk.marker_id]) for mk in base])
    except CalibrationError as exc:
        out["base_markers"] = {"error": str(exc)}
    try:
        out["arm_markers"] = _solve_route(base_pts + seen.arm_points, base_pix + seen.arm_pixels, canvas)
        out["arm_markers"]["configurations"] = len(PARK_Q)
    except (CalibrationError, ValueError) as exc:
        out["arm_markers"] = {"error": str(exc)}
    return out
