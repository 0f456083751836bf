"""What calibration error costs: marker world positions through the true vs a calibrated model.

The scene is rendered through the camera's (distorted) lens over workspace poses; the same
frames go through the marker pipeline (rectify, detect, measure) once with the ground-truth camera
model (MuJoCo's pinhole plus the applied lens distortion) and once with the calibrated one, and
both are scored against MuJoCo's true site positions.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from visionsync.geometry.camera import CameraModel
from visionsync.inputs import CAMERA_BLUR_PX, CAMERA_MULTISAMPLE
from visionsync.perception.detect import ArucoMarkerDetector
from visionsync.perception.markers import MarkerLayout
from visionsync.perception.pipeline import MarkerPipeline
from visionsync.rendering.distorting import DistortingRenderer
from visionsync.rendering.render import RenderSettings
from visionsync.sim.scene import Scene
from visionsync.vision_check.poses import set_pose, workspace_poses

__all__ = ["compare_camera_models"]


def _stats_mm(errors_m: list[float]) -> dict[str, float | int | None]:
    if not errors_m:
        return {"n": 0, "mean": None, "p95": None, "max": None}
    e = 1e3 * np.asarray(errors_m)
    return {"n": int(e.size), "mean": float(e.mean()), "p95": float(np.percentile(e, 95)),
            "max": float(e.max())}


def compare_camera_models(
    scene: str,
    camera: str,
    models: dict[str, CameraModel],
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0),
    n_poses: int = 20,
    seed: int = 0,
    settings: RenderSettings | None = None,
) -> dict[str, Any]:
    """World-position error of the markers through each camera model in ``models``.

    Args:
        scene: scene name or MJCF path.
        camera: the camera rendered.
        models: label -> camera model used to turn pixels into world points; ``"truth"`` is
            added (MuJoCo's camera with the lens ``dist``) when missing.
        dist: lens distortion the frames are rendered with.
        settings: the camera's optics (multisample, blur); its size is the models' (None: the
            camera defaults of :class:`~visionsync.config.CameraConfig`).
        n_poses: workspace poses rendered.
        seed: seed of the pose sampler.

    Returns:
        ``{"poses", "end_effector": {label: stats}, "all_points": {label: stats},
        "ratio_ee_mean": {label: mean / truth mean}}`` with stats ``n``, ``mean``, ``p95``,
        ``max`` [mm].
    """
    plant = Scene(scene, ())
    layout = MarkerLayout(plant.model, plant.data)
    plant = Scene(scene, tuple(layout.arms))
    m, d = plant.model, plant.data
    first = next(iter(models.values()))
    settings = replace(settings or RenderSettings(multisample=CAMERA_MULTISAMPLE, blur=CAMERA_BLUR_PX),
                       width=first.width, height=first.height)
    renderer = DistortingRenderer(m, camera, dist, settings)
    try:
        truth = renderer.true_camera(m, d)
        models = {"truth": truth, **models}
        detector = ArucoMarkerDetector(layout.dictionary, set(layout.by_id))
        pipes = {label: MarkerPipeline(layout, cam, detector, pnp=False)
                 for label, cam in models.items()}
        rng = np.random.default_rng(seed)
        poses = workspace_poses(plant, layout.arms, [truth], layout, rng, n_poses)
        ee: dict[str, list[float]] = {k: [] for k in models}
        every: dict[str, list[float]] = {k: [] for k in models}
        for k, pose in enumerate(poses):
            set_pose(plant, pose)
            frame = renderer.render(d)
            for label, pipe in pipes.items():
                meas = pipe.observe(frame, float(k)).measurements
                for mk in layout.markers:
                    mres = meas[mk.point]
                    if not mres.seen:
                        continue
                    e = float(np.linalg.norm(mres.p_world - d.site_xpos[mk.point_site]))
                    every[label].append(e)
                    if mk.point.endswith("/ee"):
                        ee[label].append(e)
    finally:
        renderer.close()
    ee_stats = {k: _stats_mm(v) for k, v in ee.items()}
    base = ee_stats["truth"]["mean"]
    return {
        "poses": len(poses),
        "end_effector": ee_stats,
        "all_points": {k: _stats_mm(v) for k, v in every.items()},
        "ratio_ee_mean": {
            k: (float(s["mean"]) / float(base) if s["mean"] is not None and base else None)
            for k, s in ee_stats.items()
        },
    }
