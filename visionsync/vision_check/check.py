"""``vision-check``: render a scene over workspace poses, detect markers, score against MuJoCo.

This module wires the plant (``visionsync.sim``) to rendering and perception
(``visionsync.rendering``, ``visionsync.perception``); none of those imports another.

Each camera is configured by a :class:`~visionsync.config.CameraConfig` and resolved by
:func:`~visionsync.sensors.camera_setup.camera_setup`: its frames are rendered through its lens
distortion (``DistortingRenderer``), and the pipeline
(:class:`~visionsync.perception.pipeline.MarkerPipeline`: rectify, detect, measure) runs with the
camera model the config chooses (ground truth or calibration file). The same frames also go
through the pipeline with the other model, so the report
(:mod:`~visionsync.vision_check.report`) prices calibration error per point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import CameraConfig, VisionConfig
from visionsync.errors import ConfigError
from visionsync.geometry.camera import CameraModel, camera_names
from visionsync.perception.detect import ArucoMarkerDetector, BlobDetector, MarkerDetection
from visionsync.perception.edges import corner_offsets, edge_offsets
from visionsync.perception.markers import ArmFrame, MarkerLayout, MarkerSpec
from visionsync.perception.pipeline import FrameObservation, MarkerPipeline
from visionsync.perception.pose import PointMeasurement, arm_joint_angles, fuse_cameras
from visionsync.plots.overlay import draw_overlay
from visionsync.rendering.render import FrameRenderer, RenderSettings, check_offscreen_size
from visionsync.sensors.camera_setup import CameraSetup, camera_renderer, camera_setup
from visionsync.sim.markers import BLOB_GROUP
from visionsync.sim.scene import Scene
from visionsync.video import VideoFile
from visionsync.vision_check.poses import set_pose, workspace_poses
from visionsync.vision_check.report import VisionTally, build_report, model_comparison
from visionsync.vision_check.timing import render_timing

__all__ = ["run_vision_check", "plate_area_px", "WRONG_ID_PX", "FULL_VIEW_FRACTION"]

#: A detection farther than this from the true marker centre counts as a wrong id [px].
WRONG_ID_PX = 10.0
#: Fraction of a plate's projected area that must be visible for "fully in view".
FULL_VIEW_FRACTION = 0.97


def plate_area_px(cam: CameraModel, model: mujoco.MjModel, data: mujoco.MjData, geom: int
                   ) -> tuple[float, bool]:
    """Projected area of a plate geom's top face [px^2] and whether it lies inside the image."""
    hx, hy, hz = model.geom_size[geom]
    R = data.geom_xmat[geom].reshape(3, 3)
    local = np.array([[-hx, -hy, hz], [hx, -hy, hz], [hx, hy, hz], [-hx, hy, hz]])
    uv = cam.project(data.geom_xpos[geom] + local @ R.T)
    inside = bool(cam.in_image(uv).all())
    return float(abs(cv2.contourArea(uv.astype(np.float32)))), inside


def _joint_error_deg(plant: Scene, frame: ArmFrame, arm: str,
                     points: dict[str, PointMeasurement]) -> NDArray[np.float64] | None:
    """|q - q_true| (shoulder, elbow) of ``arm`` [deg], wrapped to +-180 deg, from its measured base,
    elbow and end-effector points; None unless all three were seen."""
    q = arm_joint_angles(frame, points)
    if q is None:
        return None
    q_true = np.array(plant.joint_state(arm)[:2])
    dq = (q - q_true + math.pi) % (2 * math.pi) - math.pi
    return np.degrees(np.abs(dq))


@dataclass(frozen=True)
class _Rig:
    """The check's plant and cameras, resolved and checked before anything is rendered.

    Attributes:
        plant: the scene with every arm that has markers.
        layout: its markers.
        arms: those arms.
        cam_cfgs: the cameras checked (every camera of the scene when the config names none).
        setups: per camera, its truth and the camera models its frames go through.
        cams: per camera, its true model.
        detector: the ArUco detector every pipeline shares.
        pipes: per camera, per camera model, the pipeline.
        chosen: per camera, the pipeline of the model its config chooses.
    """

    plant: Scene
    layout: MarkerLayout
    arms: list[str]
    cam_cfgs: list[CameraConfig]
    setups: dict[str, CameraSetup]
    cams: dict[str, CameraModel]
    detector: ArucoMarkerDetector
    pipes: dict[str, dict[str, MarkerPipeline]]
    chosen: dict[str, MarkerPipeline]


def _rig(cfg: VisionConfig) -> _Rig:
    """The scene with its marked arms, the cameras' setups and their pipelines.

    Raises:
        ConfigError: an unknown camera (the message lists the scene's cameras); and what the
            checks of the image size, the markers' pixel size and the calibration files raise.
    """
    plant = Scene(cfg.scene, ())
    layout = MarkerLayout(plant.model, plant.data)
    arms = layout.arms
    plant = Scene(cfg.scene, tuple(arms))
    m, d = plant.model, plant.data
    available = camera_names(m)
    cam_cfgs = list(cfg.cameras) or [CameraConfig(name=c) for c in available]
    for cc in cam_cfgs:
        if cc.name not in available:
            raise ConfigError(f"unknown camera {cc.name!r} in scene {cfg.scene!r}; available cameras: "
                              f"{', '.join(available)}")
    for cc in cam_cfgs:  # before any image-sized map or buffer is allocated
        check_offscreen_size(m, cc.width, cc.height)
    scene_name = Path(cfg.scene).stem
    setups: dict[str, CameraSetup] = {}
    for cc in cam_cfgs:
        ideal = CameraModel.from_mujoco(m, d, cc.name, cc.width, cc.height)
        setups[cc.name] = camera_setup(cc, replace(ideal, dist=np.asarray(cc.distortion)),
                                       scene_name)
    cams = {c: s.truth for c, s in setups.items()}
    for cam in cams.values():
        layout.check_pixel_size(cam, d)
    detector = ArucoMarkerDetector(layout.dictionary, set(layout.by_id))
    pipes = {c: {lab: MarkerPipeline(layout, model, detector) for lab, model in s.models.items()}
             for c, s in setups.items()}
    chosen = {c: pipes[c][s.chosen] for c, s in setups.items()}
    return _Rig(plant, layout, arms, cam_cfgs, setups, cams, detector, pipes, chosen)


def _open_renderers(m: mujoco.MjModel, cam_cfgs: list[CameraConfig], blobs: bool
                    ) -> tuple[dict[str, FrameRenderer], dict[str, FrameRenderer]]:
    """Per camera, its renderer and (``blobs``) its renderer of the colour blobs; every one
    opened is closed again if one fails."""
    renderers: dict[str, FrameRenderer] = {}
    blob_renderers: dict[str, FrameRenderer] = {}
    try:
        for cc in cam_cfgs:
            renderers[cc.name] = camera_renderer(
                m, cc, RenderSettings(width=cc.width, height=cc.height, shadows=cc.shadows))
            if blobs:
                blob_renderers[cc.name] = camera_renderer(
                    m, cc, RenderSettings(width=cc.width, height=cc.height, shadows=cc.shadows,
                                          geom_groups=(0, 1, BLOB_GROUP)))
    except Exception:
        for r in list(renderers.values()) + list(blob_renderers.values()):
            r.close()
        raise
    return renderers, blob_renderers


@dataclass(frozen=True)
class _Scoring:
    """What scores each pose: the rig, its renderers, the arms' frames, and the tally it adds to
    (``cells``: cells across a marker's black square)."""

    rig: _Rig
    renderers: dict[str, FrameRenderer]
    blob_renderers: dict[str, FrameRenderer]
    blob_detector: BlobDetector
    frames: dict[str, ArmFrame]
    tally: VisionTally
    cells: int


@dataclass(frozen=True)
class _CameraFrame:
    """One camera's frame of one pose, through the pipeline of each of its camera models.

    Attributes:
        camera: the camera's name.
        obs: per camera model, the frame's observation.
        own: the observation through the model the camera's config chooses.
        ref: the observation through the true model (the diagnostics of the rendering).
        gray: the truth-rectified image, gray.
        counts: per geom, its pixels in the frame (segmentation).
        det_by_id, ref_by_id: the detections of ``own`` and of ``ref`` by marker id.
    """

    camera: str
    obs: dict[str, FrameObservation]
    own: FrameObservation
    ref: FrameObservation
    gray: NDArray[np.uint8]
    counts: NDArray[np.int64]
    det_by_id: dict[int, MarkerDetection]
    ref_by_id: dict[int, MarkerDetection]


def _score_marker(s: _Scoring, f: _CameraFrame, k: int, mk: MarkerSpec,
                  truth: dict[str, NDArray[np.float64]]) -> bool:
    """Tally marker ``mk`` in camera frame ``f`` of pose ``k``: visibility, detection (a wrong id
    counted and nothing else), the corner and edge fits, the error; returns whether it was fully
    in view."""
    rig, tally, c = s.rig, s.tally, f.camera
    m, d = rig.plant.model, rig.plant.data
    area, inside = plate_area_px(rig.cams[c], m, d, mk.geom)
    fully = inside and f.counts[mk.geom] >= FULL_VIEW_FRACTION * area
    tally.full[c][mk.point] += int(fully)
    if fully:
        tally.full_any[mk.point].add(k)
        for lab, ob in f.obs.items():
            om = ob.measurements[mk.point]
            if om.seen:
                tally.cmp_err[c][lab][mk.point].append(float(np.linalg.norm(om.p_world - truth[mk.point])))
    mres = f.own.measurements[mk.point]
    det = f.det_by_id.get(mk.marker_id)
    if det is not None:
        centre_true = f.own.camera.project(d.site_xpos[mk.site][None])[0]
        if np.linalg.norm(det.centre - centre_true) > WRONG_ID_PX:
            tally.wrong_ids += 1
            return fully
        if fully:
            tally.seen[c][mk.point] += 1
            tally.seen_any[mk.point].add(k)
            _fit_corners(s, f, mk)
    if fully and mres.seen:
        e = float(np.linalg.norm(mres.p_world - truth[mk.point]))
        tally.err[c][mk.point].append(e)
        tally.err[c][mk.point + "#pnp"].append(float(np.linalg.norm(mres.p_world_pnp - truth[mk.point])))
        uv = rig.chosen[c].rectifier.to_frame(mres.pixel[None])[0]
        tally.fig_rows.append([list(rig.cams).index(c), mk.marker_id, *truth[mk.point][:2], e, *uv])
    return fully


def _fit_corners(s: _Scoring, f: _CameraFrame, mk: MarkerSpec) -> None:
    """Tally how the ArUco corners and the rendered edges of marker ``mk`` sit against its true
    image, in the truth-rectified frame (nothing where the true model did not detect it)."""
    rdet = f.ref_by_id.get(mk.marker_id)
    if rdet is None:
        return
    true_uv = f.ref.camera.project(mk.corners_world(s.rig.plant.data))
    nrm, off = corner_offsets(rdet.corners, true_uv)
    s.tally.corner_fit[f.camera].append(np.column_stack([nrm, off]))
    es = edge_offsets(f.gray, true_uv, rdet.side_px / s.cells)
    if len(es.offsets):
        s.tally.edge_fit[f.camera].append(np.column_stack([es.normals, es.offsets]))


def _camera_frame(s: _Scoring, c: str, k: int) -> tuple[NDArray[np.uint8], _CameraFrame]:
    """Render camera ``c`` at pose ``k`` (the index is the capture time: poses are set, not
    simulated) and run the frame through the pipeline of each of its camera models; returns the
    frame and what the pipelines made of it."""
    rig, d = s.rig, s.rig.plant.data
    setup, r = rig.setups[c], s.renderers[c]
    frame = r.render(d)
    # One pipeline, run once per camera model on the same frame.
    obs: dict[str, FrameObservation] = {
        lab: (rig.pipes[c][lab].observe(frame, float(k))) for lab in setup.models
    }
    own, ref = obs[setup.chosen], obs["truth"]
    # Diagnostics of the rendering against the true model: the truth-rectified image.
    gray = cast(NDArray[np.uint8], cv2.cvtColor(ref.image, cv2.COLOR_RGB2GRAY))
    ref_by_id = {x.marker_id: x for x in ref.detections}
    seg = r.segmentation(d)
    counts = np.bincount(seg[seg >= 0].ravel(), minlength=rig.plant.model.ngeom)
    return frame, _CameraFrame(c, obs, own, ref, gray, counts,
                               {x.marker_id: x for x in own.detections}, ref_by_id)


def _score_camera(s: _Scoring, c: str, k: int, truth: dict[str, NDArray[np.float64]], draw: bool
                  ) -> tuple[dict[str, PointMeasurement], NDArray[np.uint8] | None]:
    """Tally camera ``c``'s frame of pose ``k``: every marker, the colour blobs of the markers fully
    in view, the arms' joint angles; returns its measurements and (``draw``) its overlay."""
    rig, tally = s.rig, s.tally
    frame, f = _camera_frame(s, c, k)
    meas = f.own.measurements
    fully_now: set[str] = set()
    for mk in rig.layout.markers:
        if _score_marker(s, f, k, mk, truth):
            fully_now.add(mk.point)
    if c in s.blob_renderers:
        bmeas = rig.chosen[c].observe_blobs(s.blob_renderers[c].render(rig.plant.data), float(k),
                                            s.blob_detector)
        for p, bm in bmeas.items():
            if p not in fully_now:
                continue
            if bm.seen:
                tally.err[c][p + "#blob"].append(float(np.linalg.norm(bm.p_world - truth[p])))
            else:
                tally.err[c][p + "#blob_missing"].append(1.0)
    for arm in rig.arms:
        dq_deg = _joint_error_deg(rig.plant, s.frames[arm], arm, meas)
        if dq_deg is not None:
            tally.q_err_cam[arm][c].append(dq_deg)
    if not draw:
        return meas, None
    to_frame = rig.chosen[c].rectifier.to_frame
    in_frame = [replace(x, corners=to_frame(x.corners), centre=to_frame(x.centre[None])[0])
                for x in f.own.detections]
    return meas, draw_overlay(frame, rig.cams[c], in_frame, truth, rig.layout)


def _score_pose(s: _Scoring, k: int, draw: bool) -> list[NDArray[np.uint8]]:
    """Tally pose ``k`` (set on the plant) through each camera and fused over the cameras; returns
    the cameras' overlays (``draw``; else none)."""
    layout, d = s.rig.layout, s.rig.plant.data
    truth = {mk.point: d.site_xpos[mk.point_site].copy() for mk in layout.markers}
    per_cam: dict[str, dict[str, PointMeasurement]] = {}
    drawn = []
    for c in s.renderers:
        per_cam[c], overlay = _score_camera(s, c, k, truth, draw)
        if overlay is not None:
            drawn.append(overlay)
    fused = fuse_cameras(per_cam, [mk.point for mk in layout.markers])
    for mk in layout.markers:
        fm = fused[mk.point]
        if fm.seen:
            s.tally.fused_err[mk.point].append(float(np.linalg.norm(fm.p_world - truth[mk.point])))
    for arm in s.rig.arms:
        dq_deg = _joint_error_deg(s.rig.plant, s.frames[arm], arm, fused)
        if dq_deg is not None:
            s.tally.q_err[arm].append(dq_deg)
    return drawn


def _side_by_side(drawn: list[NDArray[np.uint8]]) -> NDArray[np.uint8]:
    """The cameras' overlays in one video frame, left to right, padded white to the tallest."""
    tallest = max(x.shape[0] for x in drawn)
    drawn = [np.pad(x, ((0, tallest - x.shape[0]), (0, 0), (0, 0)), constant_values=255) for x in drawn]
    return np.concatenate(drawn, axis=1)


def run_vision_check(cfg: VisionConfig, video: Path | None = None, progress: bool = False
                     ) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
    """Run the check; returns (JSON-able report, arrays for the figure).

    Raises:
        SceneError / ConfigError / RenderError: unknown scene or camera, resolution above the
            offscreen buffer, no GL backend, duplicated marker id.
        CalibrationError: a chosen calibration file is missing, malformed or does not fit.
    """
    rig = _rig(cfg)
    m, d, layout = rig.plant.model, rig.plant.data, rig.layout
    blob_detector = BlobDetector({p: b.hue for p, b in layout.blobs.items()})
    frames = {p: layout.arm_frame(p) for p in rig.arms}
    rng = np.random.default_rng(cfg.seed)
    poses = workspace_poses(rig.plant, rig.arms, list(rig.cams.values()), layout, rng, cfg.poses)
    # the renderers last: each one opened is closed below, whatever raises
    renderers, blob_renderers = _open_renderers(m, rig.cam_cfgs, bool(cfg.blobs and layout.blobs))
    s = _Scoring(rig, renderers, blob_renderers, blob_detector, frames, VisionTally(), layout.square_cells)
    writer: VideoFile | None = None
    try:
        iterator = enumerate(poses)
        if progress:
            from tqdm import tqdm

            iterator = tqdm(iterator, total=len(poses), desc="vision-check", unit="pose", leave=False)
        for k, pose in iterator:
            set_pose(rig.plant, pose)
            drawn = _score_pose(s, k, draw=video is not None)
            if video is not None:
                frame_all = _side_by_side(drawn)
                if writer is None:
                    writer = VideoFile(video, (frame_all.shape[1], frame_all.shape[0]), fps=4.0)
                writer.write(frame_all)
        times = render_timing(rig.plant, poses, renderers, rig.chosen, m, d)
    except BaseException:
        if writer is not None:
            writer.abort()  # no half-written video left behind
            writer = None
        raise
    finally:
        for r in list(renderers.values()) + list(blob_renderers.values()):
            r.close()
        if writer is not None:
            writer.close()

    names = [c.name for c in rig.cam_cfgs]
    report = build_report(cfg, rig.setups, names, layout, rig.arms, len(poses), s.tally, times,
                          rig.detector.rejected_ids, writer.codec if writer is not None else None)
    report["model_comparison"] = model_comparison(s.tally.cmp_err, rig.setups, layout)
    arrays = {"rows": np.array(s.tally.fig_rows).reshape(-1, 7), "cameras": np.array(names)}
    return report, arrays
