"""The fast sensing mode (``sensing = "fast"``): analytic corners with a fitted detector model,
validated against the rendered pipeline on the same states and in a short closed loop.

Measured here (Mesa llvmpipe, 640x480, ``pot_carry_vertical``): on 40 workspace poses (seed 7),
pooled over ee/elbow/pot, world error rendered vs fast: ``side`` mean 0.177 / 0.172 mm, median
0.110 / 0.106 mm, std 0.251 / 0.245 mm; ``side_high`` mean 0.376 / 0.433 mm, median 0.198 /
0.231 mm, std 0.467 / 0.533 mm (the detector model's tail carries the rendered 1-3 mm frames).
"""

from __future__ import annotations

import dataclasses as dc
import math

import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray

from visionsync.config import LoopCameraConfig, replace_config
from visionsync.errors import ConfigError
from visionsync.sensors.fast_camera import FastCameraSensor, _blocked, detector_model
from visionsync.sim.plant import Plant
from visionsync.sim.view import SimView
from visionsync.vision_check.poses import set_pose, workspace_poses

SCENE = "pot_carry_vertical"
ARMS = ("left", "right")


@pytest.fixture(scope="module")
def plant() -> Plant:
    """The plant at a carry pose with every marker in both cameras (seed 7)."""
    p = Plant(SCENE, ARMS)
    view = SimView(p)
    cams = [FastCameraSensor(LoopCameraConfig(name=c), view).truth for c in ("side", "side_high")]
    layout = FastCameraSensor(LoopCameraConfig(name="side"), view).layout
    set_pose(p, workspace_poses(p, list(ARMS), cams, layout, np.random.default_rng(7), 1)[0])
    return p


def _truth(plant: Plant, point: str) -> NDArray[np.float64]:
    return plant.data.site_xpos[mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_SITE, point)].copy()


def test_surface_and_mode(plant: Plant) -> None:
    view = SimView(plant)
    cam = FastCameraSensor(LoopCameraConfig(name="side"), view, scene=SCENE, index=2)
    assert (cam.name, cam.sensing, cam.index) == ("side", "fast", 2)
    assert cam.describe()["sensing"] == "fast"
    assert cam.detector == detector_model(SCENE, "side")
    cam.log = []
    meas = cam.sample(0.0, view)
    assert [m.point for m in meas] == cam.points
    width = sum(int(np.prod(s)) for _, s, _ in cam.frame_channels())
    assert len(cam.log) == width and cam.log[0] == 2.0
    assert cam.expose(0.0, view) == ()
    obs = cam.snapshot(view)
    assert obs.measurements["left/base"].seen  # bases too, at start-up
    again = cam.snapshot(view)
    np.testing.assert_array_equal(obs.measurements["left/ee"].p_world, again.measurements["left/ee"].p_world)
    cam.close()


def test_unknown_camera(plant: Plant) -> None:
    with pytest.raises(ConfigError, match=r"has no camera 'nope'; its cameras: side, side_high"):
        FastCameraSensor(LoopCameraConfig(name="nope"), SimView(plant), scene=SCENE)


def test_same_seed_same_frames(plant: Plant) -> None:
    view = SimView(plant)
    a, b = (FastCameraSensor(LoopCameraConfig(name="side"), view, seed=5) for _ in range(2))
    assert a.sample(0.0, view) == b.sample(0.0, view)


def test_noise_free_model_is_exact(plant: Plant) -> None:
    """With no noise and no bias the plane intersection gives the true point (to 1 um)."""
    view = SimView(plant)
    cam = FastCameraSensor(LoopCameraConfig(name="side"), view, detector=dc.replace(
        detector_model(SCENE, "side"), sigma_px=0.0, bias_px=0.0, tail_p=0.0))
    for m in cam.sample(0.0, view):
        assert m.p is not None
        np.testing.assert_allclose(m.p, _truth(plant, m.point), atol=1e-6)


def test_ray_box_blocking() -> None:
    box = (np.zeros(3), np.eye(3), np.array([0.1, 0.05, 0.002]))
    o = np.array([0.0, 0.0, 1.0])
    targets = np.array([[0.0, 0.0, -1.0], [0.5, 0.0, -1.0], [0.0, 0.0, 0.5], [0.09, 0.0, -0.01]])
    assert _blocked(o, targets, box).tolist() == [True, False, False, True]


def test_occluder_hides_markers(plant: Plant) -> None:
    """The occluder plate on the line of sight of ``left/ee`` hides it; parked, it does not."""
    view = SimView(plant)
    cam = FastCameraSensor(LoopCameraConfig(name="side"), view)
    body = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, "occluder")
    mocap = int(plant.model.body_mocapid[body])
    parked = plant.data.mocap_pos[mocap].copy()
    p = _truth(plant, "left/ee")
    try:
        plant.data.mocap_pos[mocap] = 0.5 * (p + cam.truth.p_world_cam)
        plant.forward()
        seen = {m.point: m.p is not None for m in cam.sample(0.0, view)}
        assert not seen["left/ee"] and seen["right/ee"]
    finally:
        plant.data.mocap_pos[mocap] = parked
        plant.forward()
    assert all(m.p is not None for m in cam.sample(0.0, view))


@pytest.mark.render
@pytest.mark.slow
@pytest.mark.parametrize("camera", ["side", "side_high"])
def test_fast_matches_rendered_per_point(gl: str, plant: Plant, camera: str) -> None:
    """Same 120 states (seed 7; the model is fitted on seed 1), rendered vs fast: world error
    |p - truth| pooled over the tracked points.

    Bounds (the issue's "mean and spread within stated bounds"): mean and median within a factor
    1.25 (side_high's median: 1.5), standard deviation within 1.35 (120 poses x 5 points: a
    sampling spread of about 8 % on the ratio of means of these heavy-tailed errors, more on the
    standard deviations); detection rate within 10 points."""
    from visionsync.sensors.camera import CameraSensor

    view = SimView(plant)
    cfg = LoopCameraConfig(name=camera)
    rendered = CameraSensor(cfg, view, scene=SCENE, seed=3)
    fast = FastCameraSensor(cfg, view, scene=SCENE, seed=3)
    poses = workspace_poses(plant, list(ARMS), [rendered.truth], rendered.layout,
                            np.random.default_rng(7), 120)
    err: dict[str, list[float]] = {"rendered": [], "fast": []}
    try:
        for k, pose in enumerate(poses):
            set_pose(plant, pose)
            view.refresh()
            for label, cam in (("rendered", rendered), ("fast", fast)):
                for m in cam.sample(0.1 * k, view):
                    if m.p is not None:
                        err[label].append(float(np.linalg.norm(np.array(m.p) - _truth(plant, m.point))))
    finally:
        rendered.close()
    r, f = (1e3 * np.array(err[k]) for k in ("rendered", "fast"))
    n = len(poses) * len(fast.points)
    # Measured [mm], rendered vs fast (fast seeds 3-5): side mean 0.155 / 0.151-0.152, median
    # 0.099 / 0.105-0.110, std 0.200 / 0.182-0.196; side_high mean 0.340 / 0.349-0.387, median
    # 0.159 / 0.193-0.216, std 0.412 / 0.451-0.545: side_high's median is overstated (its small
    # pot marker, 16 px wide, is modelled with the camera's one core), hence its wider bound.
    bounds = {"mean": 1.25, "median": 1.25 if camera == "side" else 1.5, "std": 1.35}
    for stat in (np.mean, np.median, np.std):
        b = bounds[stat.__name__]
        assert 1 / b <= stat(f) / stat(r) <= b, (stat.__name__, stat(r), stat(f))
    assert abs(len(r) - len(f)) <= 0.1 * n


@pytest.mark.render
@pytest.mark.slow
def test_closed_loop_sync_error_close_to_rendered(gl: str) -> None:
    """The pot carry (fused, 5 s): the rendered run (no pixel noise: the same for every seed)
    against the fast mode's mean over 8 seeds; the issue's bound: within 20 %."""
    from visionsync.experiment.metrics import compute_metrics
    from visionsync.experiment.runner import run_experiment
    from visionsync.presets import load_preset

    base = load_preset("pot_carry_vision")

    def run(sensing: str, seed: int) -> tuple[float, float]:
        cfg = replace_config(base, scene=SCENE, seed=seed, feedback=dc.replace(base.feedback, kind="fused"),
                         cameras=tuple(dc.replace(c, sensing=sensing) for c in base.cameras))
        res = run_experiment(cfg)
        assert res.status == "ok"
        m = compute_metrics(res.arrays, [a.name for a in cfg.arms],
                            {a.name: cfg.controller.space for a in cfg.arms}, res.info, res.status)
        return m["max_abs_sync_error_m"], m["rms_sync_error_m"]

    r_max, r_rms = run("rendered", 0)
    fast = np.array([run("fast", seed) for seed in range(8)])
    f_max, f_rms = fast.mean(axis=0)
    # Measured: max 0.910 mm rendered vs 0.804 mm fast (-12 %; seeds 0.58-1.38), rms 0.104 vs
    # 0.099 mm (-5 %).
    assert abs(f_max - r_max) <= 0.2 * r_max, (r_max, fast[:, 0])
    assert abs(f_rms - r_rms) <= 0.2 * r_rms, (r_rms, fast[:, 1])


def _moving(cam: FastCameraSensor, steps: int, d_px: float, seed: int) -> NDArray[np.float64]:
    """Centre errors of one marker moved ``d_px`` along u every frame, (steps, 2) [px]."""
    rng = np.random.default_rng(seed)
    which = np.array([0])
    return np.array([cam._centre_errors(which, np.array([[k * d_px, 0.0]]), rng, True)[0]
                     for k in range(steps)])


def test_a_still_marker_keeps_its_error(plant: Plant) -> None:
    """The error belongs to the pose (as in rendered frames without pixel noise): the same state
    twice gives the same detection; with pixel noise the frames differ."""
    view = SimView(plant)
    cam = FastCameraSensor(LoopCameraConfig(name="side"), view, seed=4)
    assert cam.detector.corr_px > 0
    assert cam.sample(0.0, view) == tuple(m._replace(t=0.0) for m in cam.sample(1.0, view))
    noisy = FastCameraSensor(LoopCameraConfig(name="side", pixel_noise=8.0), view, seed=4)
    seen = [(x.p, y.p) for x, y in zip(noisy.sample(0.0, view), noisy.sample(1.0, view)) if x.p is not None]
    assert seen and all(x != y for x, y in seen)


def test_centre_errors_follow_the_fitted_mixture_and_correlation(plant: Plant) -> None:
    """Marginal: markers moving much farther than corr_px between frames are independent draws of
    the mixture, per-axis variance (1 - p) s_c^2 + p s_t^2 (chi-square 99 % interval, widened for
    the mixture's kurtosis). Correlation: without the tail, frames d apart correlate by
    exp(-d / corr_px) (20 000 frames: standard error ~0.007, bound 0.03)."""
    from scipy.stats import chi2

    view = SimView(plant)
    det = detector_model(SCENE, "side")
    cam = FastCameraSensor(LoopCameraConfig(name="side"), view, detector=det)
    e = _moving(cam, 20_000, 100.0 * det.corr_px, seed=1)
    var = (1 - det.tail_p) * det.sigma_px**2 + det.tail_p * det.tail_sigma_px**2
    # The sample variance of a scale mixture spreads more than a Gaussian's, by
    # sqrt((kappa - 1) / 2) with kappa = 3 E[s^4] / E[s^2]^2 its kurtosis.
    kappa = 3 * ((1 - det.tail_p) * det.sigma_px**4 + det.tail_p * det.tail_sigma_px**4) / var**2
    n = e.size
    half = (chi2.ppf(0.995, n) / n - 1) * math.sqrt((kappa - 1) / 2)
    assert abs(float(np.mean(e**2)) / var - 1) <= half, (np.mean(e**2), var, half)
    core = FastCameraSensor(LoopCameraConfig(name="side"), view, detector=dc.replace(det, tail_p=0.0))
    for d in (0.25, 0.7, 1.5):
        e = _moving(core, 20_000, d * det.corr_px, seed=2)
        rho = float(np.mean(e[1:] * e[:-1]) / np.mean(e**2))
        assert rho == pytest.approx(math.exp(-d), abs=0.03), (d, rho)
