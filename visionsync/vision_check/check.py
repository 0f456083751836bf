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
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import CameraConfig, VisionConfig
from visionsync.errors import ConfigError
from visionsync.geometry.camera import CameraModel, camera_names
from visionsync.perception.detect import ArucoMarkerDetector, BlobDetector
from visionsync.perception.edges import corner_offsets, edge_offsets
from visionsync.perception.markers import ArmFrame, MarkerLayout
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


def run_vision_check(cfg: VisionConfig, video: Path | None = None, progress: bool = False
                     ) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
    """Run the check; returns (JSON-able report, arrays for the figure).

    Raises:
        SceneError / ConfigError / RenderError: unknown scene or camera, resolution above the
            offscreen buffer, no GL backend, duplicated marker id.
        CalibrationError: a chosen calibration file is missing, malformed or does not fit.
    """
    plant = Scene(cfg.scene, ())
    m, d = plant.model, plant.data
    layout = MarkerLayout(m, d)
    arms = layout.arms
    plant = Scene(cfg.scene, tuple(arms))
    m, d = plant.model, plant.data
    available = camera_names(m)
    cam_cfgs = list(cfg.cameras) or [CameraConfig(name=c) for c in available]
    names = [c.name for c in cam_cfgs]
    for c in names:
        if c not in available:
            raise ConfigError(f"unknown camera {c!r} in scene {cfg.scene!r}; available cameras: "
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
    renderers: dict[str, FrameRenderer] = {}
    blob_renderers: dict[str, FrameRenderer] = {}
    try:
        for cc in cam_cfgs:
            renderers[cc.name] = camera_renderer(
                m, cc, RenderSettings(width=cc.width, height=cc.height, shadows=cc.shadows))
            if cfg.blobs and layout.blobs:
                blob_renderers[cc.name] = camera_renderer(
                    m, cc, RenderSettings(width=cc.width, height=cc.height, shadows=cc.shadows,
                                          geom_groups=(0, 1, BLOB_GROUP)))
    except Exception:
        for r in list(renderers.values()) + list(blob_renderers.values()):
            r.close()
        raise
    blob_detector = BlobDetector({p: b.hue for p, b in layout.blobs.items()})
    frames = {p: layout.arm_frame(p) for p in arms}
    rng = np.random.default_rng(cfg.seed)
    poses = workspace_poses(plant, arms, list(cams.values()), layout, rng, cfg.poses)

    tally = VisionTally()
    writer: VideoFile | None = None
    cells = layout.square_cells

    try:
        iterator = enumerate(poses)
        if progress:
            from tqdm import tqdm

            iterator = tqdm(iterator, total=len(poses), desc="vision-check", unit="pose", leave=False)
        for k, pose in iterator:
            set_pose(plant, pose)
            t_capture = float(k)  # poses are set, not simulated: the index is the capture time
            truth = {mk.point: d.site_xpos[mk.point_site].copy() for mk in layout.markers}
            per_cam: dict[str, dict[str, PointMeasurement]] = {}
            drawn = []
            for c, r in renderers.items():
                cam, setup, pipe = cams[c], setups[c], chosen[c]
                frame = r.render(d)
                # One pipeline, run once per camera model on the same frame.
                obs: dict[str, FrameObservation] = {
                    lab: (pipes[c][lab].observe(frame, t_capture)) for lab in setup.models
                }
                own, ref = obs[setup.chosen], obs["truth"]
                view, dets, meas = own.camera, own.detections, own.measurements
                # Diagnostics of the rendering against the true model: the truth-rectified image.
                gray = cast(NDArray[np.uint8], cv2.cvtColor(ref.image, cv2.COLOR_RGB2GRAY))
                ref_by_id = {x.marker_id: x for x in ref.detections}
                seg = r.segmentation(d)
                counts = np.bincount(seg[seg >= 0].ravel(), minlength=m.ngeom)
                per_cam[c] = meas
                det_by_id = {x.marker_id: x for x in dets}
                fully_now: set[str] = set()
                for mk in layout.markers:
                    area, inside = plate_area_px(cam, m, d, mk.geom)
                    fully = inside and counts[mk.geom] >= FULL_VIEW_FRACTION * area
                    tally.full[c][mk.point] += int(fully)
                    if fully:
                        fully_now.add(mk.point)
                        tally.full_any[mk.point].add(k)
                        for lab, ob in obs.items():
                            om = ob.measurements[mk.point]
                            if om.seen:
                                tally.cmp_err[c][lab][mk.point].append(
                                    float(np.linalg.norm(om.p_world - truth[mk.point])))
                    mres = meas[mk.point]
                    det = det_by_id.get(mk.marker_id)
                    if det is not None:
                        centre_true = view.project(d.site_xpos[mk.site][None])[0]
                        if np.linalg.norm(det.centre - centre_true) > WRONG_ID_PX:
                            tally.wrong_ids += 1
                            continue
                        if fully:
                            tally.seen[c][mk.point] += 1
                            tally.seen_any[mk.point].add(k)
                            rdet = ref_by_id.get(mk.marker_id)
                            if rdet is not None:
                                true_uv = ref.camera.project(mk.corners_world(d))
                                nrm, off = corner_offsets(rdet.corners, true_uv)
                                tally.corner_fit[c].append(np.column_stack([nrm, off]))
                                es = edge_offsets(gray, true_uv, rdet.side_px / cells)
                                if len(es.offsets):
                                    tally.edge_fit[c].append(np.column_stack([es.normals, es.offsets]))
                    if fully and mres.seen:
                        e = float(np.linalg.norm(mres.p_world - truth[mk.point]))
                        tally.err[c][mk.point].append(e)
                        tally.err[c][mk.point + "#pnp"].append(
                            float(np.linalg.norm(mres.p_world_pnp - truth[mk.point])))
                        uv = pipe.rectifier.to_frame(mres.pixel[None])[0]
                        tally.fig_rows.append([list(cams).index(c), mk.marker_id,
                                               *truth[mk.point][:2], e, *uv])
                if c in blob_renderers:
                    bmeas = pipe.observe_blobs(blob_renderers[c].render(d), t_capture, blob_detector)
                    for p, bm in bmeas.items():
                        if p not in fully_now:
                            continue
                        if bm.seen:
                            tally.err[c][p + "#blob"].append(
                                float(np.linalg.norm(bm.p_world - truth[p])))
                        else:
                            tally.err[c][p + "#blob_missing"].append(1.0)
                for arm in arms:
                    dq_deg = _joint_error_deg(plant, frames[arm], arm, meas)
                    if dq_deg is not None:
                        tally.q_err_cam[arm][c].append(dq_deg)
                if video is not None:
                    in_frame = [replace(x, corners=pipe.rectifier.to_frame(x.corners),
                                        centre=pipe.rectifier.to_frame(x.centre[None])[0])
                                for x in dets]
                    drawn.append(draw_overlay(frame, cam, in_frame, truth, layout))
            fused = fuse_cameras(per_cam, [mk.point for mk in layout.markers])
            for mk in layout.markers:
                fm = fused[mk.point]
                if fm.seen:
                    tally.fused_err[mk.point].append(float(np.linalg.norm(fm.p_world - truth[mk.point])))
            for arm in arms:
                dq_deg = _joint_error_deg(plant, frames[arm], arm, fused)
                if dq_deg is not None:
                    tally.q_err[arm].append(dq_deg)
            if video is not None:
                tallest = max(x.shape[0] for x in drawn)
                drawn = [np.pad(x, ((0, tallest - x.shape[0]), (0, 0), (0, 0)), constant_values=255)
                         for x in drawn]
                frame_all = np.concatenate(drawn, axis=1)
                if writer is None:
                    writer = VideoFile(video, (frame_all.shape[1], frame_all.shape[0]), fps=4.0)
                writer.write(frame_all)
        times = render_timing(plant, poses, renderers, chosen, m, d)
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

    report = build_report(cfg, setups, names, layout, arms, len(poses), tally, times,
                          detector.rejected_ids, writer.codec if writer is not None else None)
    report["model_comparison"] = model_comparison(tally.cmp_err, setups, layout)
    arrays = {"rows": np.array(tally.fig_rows).reshape(-1, 7), "cameras": np.array(names)}
    return report, arrays
