"""``vision-check``: render a scene over workspace poses, detect markers, score against MuJoCo.

This module wires the plant (``visionsync.sim``) to the sensors (``visionsync.sensing``); neither
of those imports the other.

Each camera is configured by a :class:`~visionsync.config.CameraConfig`: its frames are rendered
through its lens distortion (``DistortingRenderer``), and the pipeline
(:class:`~visionsync.sensing.pipeline.MarkerPipeline`: rectify, detect, measure) runs with the
camera model the config chooses (ground truth or calibration file). The same frames also go
through the pipeline with the other model, so the report prices calibration error per point.
"""

from __future__ import annotations

import logging
import math
import time
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, TypedDict, cast

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import CameraConfig, VisionConfig
from visionsync.dynamics.arm import PlanarKinematics
from visionsync.errors import CalibrationError, ConfigError, TrajectoryError
from visionsync.sensing.calibration import CALIBRATION_DIR, default_calibration_name, load_camera_model
from visionsync.sensing.camera import CameraModel, camera_names
from visionsync.sensing.detect import ArucoMarkerDetector, BlobDetector, MarkerDetection
from visionsync.sensing.distortion import DistortingRenderer, LensDistortion
from visionsync.sensing.edges import corner_offsets, edge_offsets, fit_shift_inset
from visionsync.sensing.markers import MarkerLayout
from visionsync.sensing.pipeline import MarkerPipeline, Observation
from visionsync.sensing.pose import (
    ArmFrame,
    PointMeasurement,
    fuse,
    joint_angles_from_points,
    measure_blobs,
)
from visionsync.sensing.render import CameraRenderer, RenderSettings, gl_info
from visionsync.sim.markers import BLOB_GROUP
from visionsync.sim.plant import Plant

__all__ = ["CameraSetup", "camera_setup", "parse_resolution", "workspace_poses", "set_pose",
           "plate_area_px", "run_vision_check", "bare_render_ms"]

log = logging.getLogger(__name__)

#: A detection farther than this from the true marker centre counts as a wrong id [px].
WRONG_ID_PX = 10.0
#: Fraction of a plate's projected area that must be visible for "fully in view".
FULL_VIEW_FRACTION = 0.97


#: Lens models that move an image point by more than this [px] count as different lenses.
LENS_MISMATCH_PX = 1.0


@dataclass(frozen=True)
class CameraSetup:
    """One camera of the check: its configuration and the models its frames are measured with.

    Attributes:
        cfg: the camera's configuration.
        truth: ground-truth model (MuJoCo's camera with ``cfg.distortion``).
        models: label -> model the frames are measured with: ``"truth"`` always, ``"calibrated"``
            when a calibration file is chosen or (for ``truth``/``auto``) exists.
        chosen: label of the pipeline's own model (``"truth"`` or ``"calibrated"``).
        calibration_file: the file behind ``"calibrated"``, if any.
    """

    cfg: CameraConfig
    truth: CameraModel
    models: dict[str, CameraModel]
    chosen: str
    calibration_file: Path | None


def _lens_mismatch_px(a: CameraModel, b: CameraModel) -> float:
    """Largest distance [px] between where two lens models put points of ``b``'s image."""
    u, v = np.meshgrid(np.linspace(0, b.width - 1, 9), np.linspace(0, b.height - 1, 7))
    xn = (np.column_stack([u.ravel(), v.ravel()]) - b.K[:2, 2]) / np.diag(b.K)[:2]
    da = LensDistortion(np.asarray(a.dist)).distort(xn)
    db = LensDistortion(np.asarray(b.dist)).distort(xn)
    return float(np.max(np.linalg.norm(da - db, axis=1)) * b.K[0, 0])


def camera_setup(cfg: CameraConfig, truth: CameraModel, scene: str) -> CameraSetup:
    """Resolve ``cfg.model`` into the pipeline's model and the models compared.

    ``"auto"`` uses ``calibration/<scene>_<camera>.yaml`` when it exists and fits the camera; a
    file that does not fit (other image size or camera) is logged and the truth used. An explicit
    ``"calibration"`` or path must load.

    Raises:
        CalibrationError: the chosen calibration file is missing, malformed or for another
            camera or image size.
    """
    src = cfg.model
    default = CALIBRATION_DIR / default_calibration_name(scene, cfg.name)
    models: dict[str, CameraModel] = {"truth": truth}
    file: Path | None = None
    chosen = "truth"
    if src == "truth" or src == "auto":
        if default.is_file():
            try:
                models["calibrated"] = load_camera_model(default, truth=truth, scene=scene)
                file = default
            except CalibrationError as exc:
                log.warning("camera %r: calibration file not usable, using the ground truth (%s)",
                            cfg.name, exc)
        if src == "auto" and "calibrated" in models:
            chosen = "calibrated"
    else:
        file = default if src == "calibration" else Path(src)
        models["calibrated"] = load_camera_model(file, truth=truth, scene=scene)
        chosen = "calibrated"
    if "calibrated" in models:
        mismatch = _lens_mismatch_px(models["calibrated"], truth)
        if mismatch > LENS_MISMATCH_PX:
            log.warning(
                "camera %r: the calibration %s describes another lens than the frames are rendered "
                "with (distortion %s vs %s moves points by up to %.1f px); recalibrate with "
                "`visionsync calibrate --distortion`", cfg.name, file,
                np.round(models["calibrated"].dist, 4).tolist(), list(cfg.distortion), mismatch)
    log.info("camera %r: pipeline uses the %s model%s", cfg.name, chosen,
             f" ({file})" if chosen == "calibrated" else "")
    return CameraSetup(cfg, truth, models, chosen, file)


def _renderer(model: mujoco.MjModel, cfg: CameraConfig, settings: RenderSettings
              ) -> CameraRenderer | DistortingRenderer:
    """A plain renderer for an ideal lens, a distorting one otherwise."""
    if cfg.distorted:
        return DistortingRenderer(model, cfg.name, cfg.distortion, settings)
    return CameraRenderer(model, cfg.name, settings)


def parse_resolution(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); ConfigError otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"resolution must look like 640x480, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise ConfigError(f"resolution must be positive, got {text!r}")
    return w, h


# --------------------------------------------------------------------------- poses
def _place_pot(plant: Plant, arms: list[str]) -> None:
    """Put the pot midway between the first two end effectors (lumped: mocap; coupled: joints)."""
    if not plant.has_pot or len(arms) < 2:
        return
    if plant.pot_mocap >= 0:
        plant.place_lumped_pot(arms[0], arms[1])
        return
    m, d = plant.model, plant.data
    a = plant.site_in_task(plant.arms[arms[0]].sites["ee"])
    b = plant.site_in_task(plant.arms[arms[1]].sites["ee"])
    anchor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pot_anchor")
    o = plant.world_to_task(d.xpos[anchor]) if anchor >= 0 else np.zeros(2)
    mid = 0.5 * (a + b) - o
    yaw = math.atan2(b[1] - a[1], b[0] - a[0])
    for name, value in (("pot_x", mid[0]), ("pot_y", mid[1]), ("pot_yaw", yaw)):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j >= 0:
            d.qpos[m.jnt_qposadr[j]] = value


def set_pose(plant: Plant, pose: dict[str, NDArray[np.float64]]) -> None:
    """Set each arm's joint angles, place the pot, recompute kinematics."""
    for prefix, q in pose.items():
        plant.set_joint_state(prefix, q, np.zeros(2))
    plant.forward()
    _place_pot(plant, list(pose))
    plant.forward()


def workspace_poses(
    plant: Plant, arms: list[str], cameras: list[CameraModel], layout: MarkerLayout,
    rng: np.random.Generator, n: int,
) -> list[dict[str, NDArray[np.float64]]]:
    """``n`` poses: half with the pot on its task path (IK), half random with markers in view.

    Every pose keeps every marker inside every camera's image (10 px margin) so that the
    detection rate measures the detector, not the framing; occlusion is scored separately.
    """
    poses: list[dict[str, NDArray[np.float64]]] = []
    kin = {p: PlanarKinematics(plant.arms[p].params.l1, plant.arms[p].params.l2) for p in arms}
    n_task = n // 2 if plant.has_pot and len(arms) == 2 else 0
    tries = 0
    while len(poses) < n and tries < 200 * n:
        tries += 1
        pose: dict[str, NDArray[np.float64]] = {}
        if len(poses) < n_task:
            # Pot path of sec. 5.2: y0 = 0.4 m, x0 from -0.05 to 0.2 m, grasps at +-0.1 m in x0.
            centre = np.array([rng.uniform(-0.05, 0.2), 0.4 + rng.uniform(-0.03, 0.03)])
            yaw = rng.uniform(-0.15, 0.15)
            offs = {arms[0]: -0.1, arms[1]: 0.1}
            try:
                for p in arms:
                    target = centre + offs[p] * np.array([math.cos(yaw), math.sin(yaw)])
                    x_base = plant.arms[p].from_task(target)
                    elbow: Literal["up", "down"] = "up" if rng.random() < 0.7 else "down"
                    sign = kin[p].elbow_sign(x_base, elbow)
                    pose[p] = kin[p].ik(x_base, sign)
            except TrajectoryError:
                continue
        else:
            for p in arms:
                pose[p] = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-2.6, 2.6)])
        set_pose(plant, pose)
        if all(
            cam.in_image(cam.project(np.vstack([mk.corners_world(plant.data)
                                                for mk in layout.markers])), margin=10).all()
            for cam in cameras
        ):
            poses.append(pose)
    if len(poses) < n:
        raise ConfigError(f"found only {len(poses)} of {n} poses with every marker in view")
    return poses


# --------------------------------------------------------------------------- timing
def bare_render_ms(model: mujoco.MjModel, data: mujoco.MjData, camera: str, width: int,
                   height: int, frames: int = 60) -> float:
    """Median time of a bare ``Renderer.update_scene`` + ``render()`` of ``camera`` [ms]."""
    r = mujoco.Renderer(model, height=height, width=width)
    try:
        r.update_scene(data, camera=camera)
        r.render()
        times = []
        for _ in range(frames):
            t0 = time.perf_counter()
            r.update_scene(data, camera=camera)
            r.render()
            times.append(time.perf_counter() - t0)
    finally:
        r.close()
    return 1e3 * float(np.median(times))


def _timing(plant: Plant, poses: list[dict[str, NDArray[np.float64]]],
            renderers: dict[str, CameraRenderer | DistortingRenderer],
            pipes: dict[str, MarkerPipeline], model: mujoco.MjModel, data: mujoco.MjData,
            rounds: int = 2) -> tuple[dict[str, list[float]], dict[str, list[float]],
                                      dict[str, float]]:
    """Render+detect and bare-render times [ms], in alternating blocks over the same poses.

    "Detect" includes rectifying the frame with the pipeline's model (a remap when it has lens
    distortion); "render" includes the distortion remap of a distorted camera.

    Timed apart from the scoring loop, whose segmentation and blob renders switch GL contexts
    between frames (a context switch costs as much as a frame on a software rasteriser).
    """
    render_ms: dict[str, list[float]] = defaultdict(list)
    detect_ms: dict[str, list[float]] = defaultdict(list)
    bare_ms: dict[str, list[float]] = defaultdict(list)
    for c, r in renderers.items():
        bare = mujoco.Renderer(model, height=r.height, width=r.width)
        try:
            for _ in range(rounds):
                for pose in poses:
                    set_pose(plant, pose)
                    t0 = time.perf_counter()
                    img = r.render(data)
                    t1 = time.perf_counter()
                    pipes[c].detector.detect(pipes[c].rectifier.rectify(img))
                    t2 = time.perf_counter()
                    render_ms[c].append(1e3 * (t1 - t0))
                    detect_ms[c].append(1e3 * (t2 - t1))
                for pose in poses:
                    set_pose(plant, pose)
                    t0 = time.perf_counter()
                    bare.update_scene(data, camera=c)
                    bare.render()
                    bare_ms[c].append(1e3 * (time.perf_counter() - t0))
        finally:
            bare.close()
    return render_ms, detect_ms, {c: float(np.median(v)) for c, v in bare_ms.items()}


# --------------------------------------------------------------------------- scoring helpers
class ErrorStats(TypedDict):
    """Statistics of position errors [mm] (``None`` without samples); ``n`` samples."""

    mean: float | None
    p95: float | None
    max: float | None
    n: int


def _stats_mm(errors_m: list[float]) -> ErrorStats:
    e = np.asarray([x for x in errors_m if np.isfinite(x)]) * 1e3
    if e.size == 0:
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {"mean": float(e.mean()), "p95": float(np.percentile(e, 95)), "max": float(e.max()),
            "n": int(e.size)}


def plate_area_px(cam: CameraModel, model: mujoco.MjModel, data: mujoco.MjData, geom: int
                   ) -> tuple[float, bool]:
    """Projected area of a plate geom's top face [px^2] and whether it lies inside the image."""
    hx, hy, hz = model.geom_size[geom]
    R = data.geom_xmat[geom].reshape(3, 3)
    local = np.array([[-hx, -hy, hz], [hx, -hy, hz], [hx, hy, hz], [-hx, hy, hz]])
    uv = cam.project(data.geom_xpos[geom] + local @ R.T)
    inside = bool(cam.in_image(uv).all())
    return float(abs(cv2.contourArea(uv.astype(np.float32)))), inside


def _draw(img: NDArray[np.uint8], cam: CameraModel, dets: list[MarkerDetection],
          truth: dict[str, NDArray[np.float64]], layout: MarkerLayout) -> NDArray[np.uint8]:
    out = np.ascontiguousarray(img[:, :, ::-1])  # BGR for cv2 drawing
    for d in dets:
        cv2.polylines(out, [np.round(d.corners * 4).astype(np.int32)], True, (0, 200, 0), 1,
                      cv2.LINE_AA, shift=2)
        mk = layout.by_id.get(d.marker_id)
        label = mk.point if mk else f"?{d.marker_id}"
        c = d.centre
        cv2.putText(out, label, (int(c[0]) + 12, int(c[1]) - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (0, 120, 0), 1, cv2.LINE_AA)
    for p in truth.values():
        uv = cam.project(p[None])[0]
        if np.all(np.isfinite(uv)):
            x, y = int(round(uv[0])), int(round(uv[1]))
            cv2.drawMarker(out, (x, y), (0, 0, 255), cv2.MARKER_CROSS, 8, 1)
    cv2.putText(out, cam.name, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (40, 40, 40), 1,
                cv2.LINE_AA)
    return out[:, :, ::-1]


class _Video:
    """H.264 MP4 through imageio-ffmpeg (plays in browsers); mp4v through OpenCV otherwise."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float) -> None:
        self.path, self.size = path, size
        self.codec = "h264"
        try:
            import imageio_ffmpeg

            self._gen = imageio_ffmpeg.write_frames(
                str(path), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                macro_block_size=8, ffmpeg_log_level="error",
            )
            self._gen.send(None)
            self._cv: cv2.VideoWriter | None = None
        except Exception as exc:  # noqa: BLE001 - fall back, and say so
            log.warning("H.264 unavailable (%s); writing mp4v, which few browsers play", exc)
            self.codec = "mp4v"
            self._gen = None
            self._cv = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, size)

    def write(self, rgb: NDArray[np.uint8]) -> None:
        if self._gen is not None:
            self._gen.send(np.ascontiguousarray(rgb))
        elif self._cv is not None:
            self._cv.write(np.ascontiguousarray(rgb[:, :, ::-1]))

    def close(self) -> None:
        if self._gen is not None:
            self._gen.close()
        elif self._cv is not None:
            self._cv.release()


# --------------------------------------------------------------------------- the check
def _compare(cmp_err: dict[str, dict[str, dict[str, list[float]]]], setups: dict[str, CameraSetup],
             layout: MarkerLayout) -> dict[str, Any]:
    """The ``model_comparison`` section: per camera and point, error stats through each model."""
    out: dict[str, Any] = {}
    for c, s in setups.items():
        labels = list(s.models)
        points = {}
        for mk in sorted(layout.markers, key=lambda x: x.marker_id):
            entry: dict[str, Any] = {lab: _stats_mm(cmp_err[c][lab][mk.point]) for lab in labels}
            entry["ratio_mean"] = _ratio(entry, labels)
            points[mk.point] = entry
        pooled: dict[str, Any] = {}
        for group, keep in (("all_points", lambda p: True), ("end_effector", lambda p: p.endswith("/ee"))):
            g: dict[str, Any] = {
                lab: _stats_mm([e for p, v in cmp_err[c][lab].items() if keep(p) for e in v])
                for lab in labels
            }
            g["ratio_mean"] = _ratio(g, labels)
            pooled[group] = g
        out[c] = {
            "models": labels,
            "pipeline_model": s.chosen,
            "calibration_file": str(s.calibration_file) if s.calibration_file else None,
            "points": points,
            **pooled,
        }
    return out


def _ratio(entry: dict[str, Any], labels: list[str]) -> float | None:
    """Mean error through the calibrated model over that through the truth (None if absent)."""
    if "calibrated" not in labels:
        return None
    a, b = entry["calibrated"]["mean"], entry["truth"]["mean"]
    return float(a / b) if a is not None and b else None


def run_vision_check(cfg: VisionConfig, video: Path | None = None
                     ) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
    """Run the check; returns (JSON-able report, arrays for the figure).

    Raises:
        SceneError / ConfigError / RenderError: unknown scene or camera, resolution above the
            offscreen buffer, no GL backend, duplicated marker id.
        CalibrationError: a chosen calibration file is missing, malformed or does not fit.
    """
    plant = Plant(cfg.scene, ())
    m, d = plant.model, plant.data
    layout = MarkerLayout(m, d)
    arms = layout.arms
    plant = Plant(cfg.scene, tuple(arms))
    m, d = plant.model, plant.data
    available = camera_names(m)
    cam_cfgs = list(cfg.cameras) or [CameraConfig(name=c) for c in available]
    names = [c.name for c in cam_cfgs]
    for c in names:
        if c not in available:
            raise ConfigError(f"unknown camera {c!r} in scene {cfg.scene!r}; available cameras: "
                              f"{', '.join(available)}")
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
    renderers: dict[str, CameraRenderer | DistortingRenderer] = {}
    blob_renderers: dict[str, CameraRenderer | DistortingRenderer] = {}
    try:
        for cc in cam_cfgs:
            renderers[cc.name] = _renderer(
                m, cc, RenderSettings(width=cc.width, height=cc.height, shadows=cc.shadows))
            if cfg.blobs and layout.blobs:
                blob_renderers[cc.name] = _renderer(
                    m, cc, RenderSettings(width=cc.width, height=cc.height, shadows=cc.shadows,
                                          geom_groups=(0, 1, BLOB_GROUP)))
    except Exception:
        for r in list(renderers.values()) + list(blob_renderers.values()):
            r.close()
        raise
    blob_detector = BlobDetector({p: b.hue for p, b in layout.blobs.items()})
    frames = {p: ArmFrame.from_model(m, d, p) for p in arms}
    rng = np.random.default_rng(cfg.seed)
    poses = workspace_poses(plant, arms, list(cams.values()), layout, rng, cfg.poses)

    err: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    cmp_err: dict[str, dict[str, dict[str, list[float]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list)))
    seen: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    full: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    full_any: dict[str, set[int]] = defaultdict(set)
    seen_any: dict[str, set[int]] = defaultdict(set)
    fused_err: dict[str, list[float]] = defaultdict(list)
    q_err: dict[str, list[NDArray[np.float64]]] = defaultdict(list)
    q_err_cam: dict[str, dict[str, list[NDArray[np.float64]]]] = defaultdict(lambda: defaultdict(list))
    corner_fit: dict[str, list[NDArray[np.float64]]] = defaultdict(list)
    edge_fit: dict[str, list[NDArray[np.float64]]] = defaultdict(list)
    wrong_ids = 0
    fig_rows: list[list[float]] = []
    writer = None
    # Cells across the black square: data bits + 2 border cells (6 for 4x4 dictionaries).
    cells = int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, layout.dictionary)).markerSize) + 2

    try:
        for k, pose in enumerate(poses):
            set_pose(plant, pose)
            t_capture = float(k)  # poses are set, not simulated: the index is the capture time
            truth = {mk.point: d.site_xpos[mk.point_site].copy() for mk in layout.markers}
            per_cam: dict[str, dict[str, PointMeasurement]] = {}
            drawn = []
            for c, r in renderers.items():
                cam, setup, pipe = cams[c], setups[c], chosen[c]
                frame = r.render(d)
                # One pipeline, run once per camera model on the same frame.
                obs: dict[str, Observation] = {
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
                    full[c][mk.point] += int(fully)
                    if fully:
                        fully_now.add(mk.point)
                        full_any[mk.point].add(k)
                        for lab, ob in obs.items():
                            om = ob.measurements[mk.point]
                            if om.seen:
                                cmp_err[c][lab][mk.point].append(
                                    float(np.linalg.norm(om.p_world - truth[mk.point])))
                    mres = meas[mk.point]
                    det = det_by_id.get(mk.marker_id)
                    if det is not None:
                        centre_true = view.project(d.site_xpos[mk.site][None])[0]
                        if np.linalg.norm(det.centre - centre_true) > WRONG_ID_PX:
                            wrong_ids += 1
                            continue
                        if fully:
                            seen[c][mk.point] += 1
                            seen_any[mk.point].add(k)
                            rdet = ref_by_id.get(mk.marker_id)
                            if rdet is not None:
                                true_uv = ref.camera.project(mk.corners_world(d))
                                nrm, off = corner_offsets(rdet.corners, true_uv)
                                corner_fit[c].append(np.column_stack([nrm, off]))
                                es = edge_offsets(gray, true_uv, rdet.side_px / cells)
                                if len(es.offsets):
                                    edge_fit[c].append(np.column_stack([es.normals, es.offsets]))
                    if fully and mres.seen:
                        e = float(np.linalg.norm(mres.p_world - truth[mk.point]))
                        err[c][mk.point].append(e)
                        err[c][mk.point + "#pnp"].append(
                            float(np.linalg.norm(mres.p_world_pnp - truth[mk.point])))
                        uv = pipe.rectifier.to_frame(mres.pixel[None])[0]
                        fig_rows.append([list(cams).index(c), mk.marker_id,
                                         *truth[mk.point][:2], e, *uv])
                if c in blob_renderers:
                    bimg = pipe.rectifier.rectify(blob_renderers[c].render(d))
                    bmeas = measure_blobs(layout, view, blob_detector.detect(bimg), t_capture, d)
                    for p, bm in bmeas.items():
                        if p not in fully_now:
                            continue
                        if bm.seen:
                            err[c][p + "#blob"].append(
                                float(np.linalg.norm(bm.p_world - truth[p])))
                        else:
                            err[c][p + "#blob_missing"].append(1.0)
                for arm in arms:
                    pts = [meas[f"{arm}/{n}"].p_world for n in ("base", "elbow", "ee")]
                    if all(np.all(np.isfinite(p)) for p in pts):
                        q = joint_angles_from_points(frames[arm], *pts)
                        q_true = np.array(plant.joint_state(arm)[:2])
                        dq = (q - q_true + math.pi) % (2 * math.pi) - math.pi
                        q_err_cam[arm][c].append(np.degrees(np.abs(dq)))
                if video is not None:
                    in_frame = [replace(x, corners=pipe.rectifier.to_frame(x.corners),
                                        centre=pipe.rectifier.to_frame(x.centre[None])[0])
                                for x in dets]
                    drawn.append(_draw(frame, cam, in_frame, truth, layout))
            fused = {}
            for mk in layout.markers:
                fm = fuse([per_cam[c][mk.point] for c in names])
                fused[mk.point] = fm
                if fm.seen:
                    fused_err[mk.point].append(float(np.linalg.norm(fm.p_world - truth[mk.point])))
            for arm in arms:
                pts = [fused[f"{arm}/{n}"].p_world for n in ("base", "elbow", "ee")]
                if all(np.all(np.isfinite(p)) for p in pts):
                    q = joint_angles_from_points(frames[arm], *pts)
                    q_true = np.array(plant.joint_state(arm)[:2])
                    dq = (q - q_true + math.pi) % (2 * math.pi) - math.pi
                    q_err[arm].append(np.degrees(np.abs(dq)))
            if video is not None:
                tallest = max(x.shape[0] for x in drawn)
                drawn = [np.pad(x, ((0, tallest - x.shape[0]), (0, 0), (0, 0)), constant_values=255)
                         for x in drawn]
                frame_all = np.concatenate(drawn, axis=1)
                if writer is None:
                    writer = _Video(video, (frame_all.shape[1], frame_all.shape[0]), fps=4.0)
                writer.write(frame_all)
        render_ms, detect_ms, bare = _timing(plant, poses, renderers, chosen, m, d)
    finally:
        for r in list(renderers.values()) + list(blob_renderers.values()):
            r.close()
        if writer is not None:
            writer.close()

    any_rate = {p: (len(seen_any[p] & full_any[p]) / len(full_any[p])) if full_any[p] else None
                for p in layout.by_point}
    report = _report(cfg, setups, names, cams, layout, arms, poses, err, seen, full, fused_err,
                     any_rate, q_err, q_err_cam, render_ms, detect_ms, bare, corner_fit, edge_fit,
                     wrong_ids, detector.rejected_ids, writer)
    report["model_comparison"] = _compare(cmp_err, setups, layout)
    arrays = {"rows": np.array(fig_rows).reshape(-1, 7), "cameras": np.array(names)}
    return report, arrays


def _rate(hits: int, misses: int) -> float | None:
    return hits / (hits + misses) if hits + misses else None


def _fit(chunks: list[NDArray[np.float64]]) -> dict[str, Any]:
    if not chunks:
        return {"shift_px": None, "inset_px": None, "rms_px": None, "n": 0}
    a = np.vstack(chunks)
    s, i, rms = fit_shift_inset(a[:, :2], a[:, 2])
    return {"shift_px": [float(s[0]), float(s[1])], "inset_px": i, "rms_px": rms,
            "n": int(len(a))}


def _report(cfg, setups, names, cams, layout, arms, poses, err, seen, full, fused_err, any_rate,
            q_err, q_err_cam, render_ms, detect_ms, bare, corner_fit, edge_fit, wrong_ids,
            rejected, writer) -> dict[str, Any]:
    n = len(poses)
    points: dict[str, Any] = {}
    for mk in sorted(layout.markers, key=lambda x: x.marker_id):
        p = mk.point
        per_camera = {}
        for c in names:
            st = _stats_mm(err[c][p])
            pnp = _stats_mm(err[c][p + "#pnp"])
            blob = _stats_mm(err[c][p + "#blob"])
            per_camera[c] = {
                "detection_rate": (seen[c][p] / full[c][p]) if full[c][p] else None,
                "fully_visible_frames": full[c][p],
                "error_mm_mean": st["mean"], "error_mm_p95": st["p95"], "error_mm_max": st["max"],
                "pnp_error_mm_mean": pnp["mean"], "pnp_error_mm_max": pnp["max"],
                "blob_error_mm_mean": blob["mean"], "blob_error_mm_max": blob["max"],
                "blob_detection_rate": _rate(blob["n"], len(err[c][p + "#blob_missing"])),
            }
        fz = _stats_mm(fused_err[p])
        any_full = max(full[c][p] for c in names)
        best = min((per_camera[c]["error_mm_mean"] for c in names
                    if per_camera[c]["error_mm_mean"] is not None), default=None)
        points[p] = {
            "detection_rate": any_rate[p],
            "error_mm_mean": fz["mean"], "error_mm_p95": fz["p95"], "error_mm_max": fz["max"],
            "best_single_camera_error_mm_mean": best,
            "frames_fully_visible_in_some_camera": any_full,
            "marker_side_m": mk.side,
            "per_camera": per_camera,
        }
    render = {c: float(np.median(render_ms[c])) for c in names}
    detect = {c: float(np.median(detect_ms[c])) for c in names}
    first = names[0]
    joint = {}
    for arm in arms:
        qe = np.array(q_err[arm]).reshape(-1, 2)
        entry: dict[str, Any] = {"q1_deg_mean": float(qe[:, 0].mean()) if len(qe) else None,
                 "q1_deg_max": float(qe[:, 0].max()) if len(qe) else None,
                 "q2_deg_mean": float(qe[:, 1].mean()) if len(qe) else None,
                 "q2_deg_max": float(qe[:, 1].max()) if len(qe) else None,
                 "frames": int(len(qe)), "per_camera": {}}
        for c in names:
            qc = np.array(q_err_cam[arm][c]).reshape(-1, 2)
            if len(qc):
                entry["per_camera"][c] = {"q1_deg_max": float(qc[:, 0].max()),
                                          "q2_deg_max": float(qc[:, 1].max()),
                                          "frames": int(len(qc))}
        joint[arm] = entry
    return {
        "scene": cfg.scene,
        "resolution": [cams[names[0]].width, cams[names[0]].height],
        "cameras": names,
        "frames": n,
        "shadows": any(s.cfg.shadows for s in setups.values()),
        "camera_setup": {
            c: {"resolution": [s.cfg.width, s.cfg.height], "shadows": s.cfg.shadows,
                "distortion": list(s.cfg.distortion), "model_source": s.cfg.model,
                "pipeline_model": s.chosen,
                "calibration_file": str(s.calibration_file) if s.calibration_file else None}
            for c, s in setups.items()
        },
        "gl": gl_info(),
        "points": points,
        "render_ms": render[first],
        "detect_ms": detect[first],
        "bare_render_ms": bare[first],
        "render_detect_ms": render[first] + detect[first],
        "ratio_render_detect_to_bare": (render[first] + detect[first]) / bare[first],
        "ratio_render_to_bare": render[first] / bare[first],
        "timing_camera": first,
        "per_camera_timing_ms": {c: {"render": render[c], "detect": detect[c], "bare": bare[c]}
                                 for c in names},
        "wrong_ids": int(wrong_ids) + len(rejected),
        "corner_fit": {c: _fit(corner_fit[c]) for c in names},
        "edge_fit": {c: _fit(edge_fit[c]) for c in names},
        "joint_angle_error_deg": joint,
        "video_codec": writer.codec if writer is not None else None,
    }
