"""The fast sensing mode (``sensing = "fast"``): analytic corners, the geometry exact, the detector's
error drawn from the camera's measured error model; checked against the model's own statistics and
against the rendered pipeline on the loop's trajectory and in a closed loop."""

from __future__ import annotations

import dataclasses as dc
import math

import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray

from visionsync.calibration.error_model import (
    CameraErrorModel,
    NoiseLevel,
    PointErrorModel,
    find_error_model,
    setup_of,
)
from visionsync.config import LoopCameraConfig, config_feedback, replace_config
from visionsync.errors import CalibrationError, ConfigError
from visionsync.sensors.fast_camera import FastCameraSensor, _blocked
from visionsync.sim.scene import Scene, resolve_scene_path
from visionsync.sim.view import SimView
from visionsync.vision_check.poses import set_pose, workspace_poses

SCENE = "pot_carry_vertical"
ARMS = ("left", "right")
POINTS = ("left/ee", "left/elbow", "right/ee", "right/elbow", "pot", "left/base", "right/base")


def synthetic(camera: str = "side", *, core: float = 0.0, tail_p: float = 0.0, tail: float = 0.0,
              corr_px: float = 0.0, bias: tuple[float, float] = (0.0, 0.0), noise: float = 0.0,
              cfg: LoopCameraConfig | None = None) -> CameraErrorModel:
    """An error model of every point with the given pose part, a constant bias and one noise level
    (a core of ``noise`` [m] at 10 grey levels, nothing at 0)."""
    levels = (NoiseLevel(0.0, 0.0, 0.0, 0.0, core, 1.0), NoiseLevel(10.0, noise, 0.0, 0.0, core, 1.0))
    points = {p: PointErrorModel(p, 100, (bias, (0.0, 0.0), (0.0, 0.0)), core, tail_p, tail, corr_px,
                                 levels, (320.0, 240.0, 600.0), (0.0, 640.0, 0.0, 480.0)) for p in POINTS}
    setup = setup_of(cfg or LoopCameraConfig(name=camera))
    return CameraErrorModel(SCENE, camera, setup, "0" * 64, points)


def shipped(cfg: LoopCameraConfig) -> CameraErrorModel:
    model = find_error_model(resolve_scene_path(SCENE), cfg.name, setup_of(cfg), required=True)
    assert model is not None
    return model


@pytest.fixture(scope="module")
def plant() -> Scene:
    """The plant at a carry pose with every marker in both cameras (seed 7)."""
    p = Scene(SCENE, ARMS)
    view = SimView(p)
    cams = [FastCameraSensor(LoopCameraConfig(name=c), view, synthetic(c)).truth
            for c in ("side", "side_high")]
    layout = FastCameraSensor(LoopCameraConfig(name="side"), view, synthetic()).layout
    set_pose(p, workspace_poses(p, list(ARMS), cams, layout, np.random.default_rng(7), 1)[0])
    return p


def _truth(plant: Scene, point: str) -> NDArray[np.float64]:
    return plant.data.site_xpos[mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_SITE, point)].copy()


def test_surface_and_mode(plant: Scene) -> None:
    view = SimView(plant)
    cfg = LoopCameraConfig(name="side")
    cam = FastCameraSensor(cfg, view, shipped(cfg), scene=SCENE, index=2)
    assert (cam.name, cam.sensing, cam.index) == ("side", "fast", 2)
    assert cam.describe()["sensing"] == "fast" and cam.describe()["error_model"] == cam.draws.id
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
    other = cam.snapshot(view, index=1)  # another frame of a survey: another draw
    assert not np.array_equal(obs.measurements["left/ee"].p_world, other.measurements["left/ee"].p_world)
    cam.close()


def test_unknown_camera(plant: Scene) -> None:
    with pytest.raises(ConfigError, match=r"has no camera 'nope'; its cameras: side, side_high"):
        FastCameraSensor(LoopCameraConfig(name="nope"), SimView(plant), synthetic("nope"), scene=SCENE)


def test_an_error_model_of_another_setup_or_short_of_a_point_is_refused(plant: Scene) -> None:
    view = SimView(plant)
    with pytest.raises(CalibrationError, match=r"sensors\[side\]: the error model of camera 'side' "
                       r"\(640x480, multisample 0, blur 0.5 px, .*\) is not this camera's \(320x240, "):
        FastCameraSensor(LoopCameraConfig(name="side", width=320, height=240), view, synthetic())
    short = synthetic()
    short = dc.replace(short, points={k: v for k, v in short.points.items() if k != "left/elbow"})
    with pytest.raises(CalibrationError, match=r"its error model has no point 'left/elbow'"):
        FastCameraSensor(LoopCameraConfig(name="side"), view, short)
    with pytest.raises(CalibrationError,
                       match=r"pixel_noise = 12 is beyond its error model's levels \(up to 10 "):
        FastCameraSensor(LoopCameraConfig(name="side", pixel_noise=12.0), view, synthetic())


def test_same_seed_same_frames(plant: Scene) -> None:
    view = SimView(plant)
    model = synthetic(core=1e-4, corr_px=1.0)
    a, b = (FastCameraSensor(LoopCameraConfig(name="side"), view, model, seed=5) for _ in range(2))
    assert a.sample(0.0, view) == b.sample(0.0, view)


def test_a_zero_error_model_is_exact(plant: Scene) -> None:
    """With no error the plane intersection of the exact corners gives the true point (1 um); a
    constant bias moves every point by it, in the task frame's x, y (the plane of the markers)."""
    view = SimView(plant)
    cam = FastCameraSensor(LoopCameraConfig(name="side"), view, synthetic())
    for m in cam.sample(0.0, view):
        assert m.p is not None
        np.testing.assert_allclose(m.p, _truth(plant, m.point), atol=1e-6)
    moved = FastCameraSensor(LoopCameraConfig(name="side"), view, synthetic(bias=(1e-3, -2e-3)))
    R = plant.R_world_task
    for m in moved.sample(0.0, view):
        assert m.p is not None
        d = R.T @ (np.array(m.p) - _truth(plant, m.point))
        np.testing.assert_allclose(d, [1e-3, -2e-3, 0.0], atol=1e-6)


def test_ray_box_blocking() -> None:
    box = (np.zeros(3), np.eye(3), np.array([0.1, 0.05, 0.002]))
    o = np.array([0.0, 0.0, 1.0])
    targets = np.array([[0.0, 0.0, -1.0], [0.5, 0.0, -1.0], [0.0, 0.0, 0.5], [0.09, 0.0, -0.01]])
    assert _blocked(o, targets, box).tolist() == [True, False, False, True]


def test_occluder_hides_markers(plant: Scene) -> None:
    """The occluder plate on the line of sight of ``left/ee`` hides it; parked, it does not."""
    view = SimView(plant)
    cam = FastCameraSensor(LoopCameraConfig(name="side"), view, synthetic())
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


def test_a_still_marker_keeps_its_error(plant: Scene) -> None:
    """The pose part belongs to the pose (as in rendered frames without pixel noise): the same state
    twice gives the same detection; with pixel noise (the white part) the frames differ."""
    view = SimView(plant)
    cfg = LoopCameraConfig(name="side")
    cam = FastCameraSensor(cfg, view, synthetic(core=1e-4, corr_px=0.5), seed=4)
    assert cam.sample(0.0, view) == tuple(m._replace(t=0.0) for m in cam.sample(1.0, view))
    noisy_cfg = LoopCameraConfig(name="side", pixel_noise=10.0)
    noisy = FastCameraSensor(noisy_cfg, view, synthetic(core=1e-4, corr_px=0.5, noise=1e-4), seed=4)
    seen = [(x.p, y.p) for x, y in zip(noisy.sample(0.0, view), noisy.sample(1.0, view)) if x.p is not None]
    assert seen and all(x != y for x, y in seen)


def _walk(cam: FastCameraSensor, steps: int, d_px: float, seed: int) -> NDArray[np.float64]:
    """One point's errors with its marker moved ``d_px`` along u every frame, (steps, 2) [m]."""
    rng = np.random.default_rng(seed)
    return np.array([cam.point_errors(["left/ee"], np.array([[k * d_px, 0.0]]), rng)[0]
                     for k in range(steps)])


def test_draws_follow_the_measured_mixture_and_correlation(plant: Scene) -> None:
    """Marginal: a point moving much farther than corr_px between frames draws independently from
    the mixture, per-axis variance (1 - p) s_c^2 + p s_t^2 plus the noise part's (chi-square 99 %
    interval widened for the mixture's kurtosis). Correlation: without the tail, frames d apart
    correlate by exp(-(d / corr_px)^2) (20 000 frames: standard error ~0.007, bound 0.03); the noise
    part is white."""
    from scipy.stats import chi2

    view = SimView(plant)
    core, tail_p, tail, corr = 6e-5, 0.05, 3e-4, 0.5
    model = synthetic(core=core, tail_p=tail_p, tail=tail, corr_px=corr)
    cam = FastCameraSensor(LoopCameraConfig(name="side"), view, model)
    e = _walk(cam, 20_000, 100.0 * corr, seed=1)
    var = (1 - tail_p) * core**2 + tail_p * tail**2
    kappa = 3 * ((1 - tail_p) * core**4 + tail_p * tail**4) / var**2
    n = e.size
    half = (chi2.ppf(0.995, n) / n - 1) * math.sqrt((kappa - 1) / 2)
    assert abs(float(np.mean(e**2)) / var - 1) <= half, (np.mean(e**2), var, half)
    plain = FastCameraSensor(LoopCameraConfig(name="side"), view, synthetic(core=core, corr_px=corr))
    for d in (0.25, 0.7, 1.5):
        e = _walk(plain, 20_000, d * corr, seed=2)
        rho = float(np.mean(e[1:] * e[:-1]) / np.mean(e**2))
        assert rho == pytest.approx(math.exp(-d * d), abs=0.03), (d, rho)
    white = FastCameraSensor(LoopCameraConfig(name="side", pixel_noise=10.0), view,
                             synthetic(corr_px=corr, noise=core))
    e = _walk(white, 20_000, 0.0, seed=3)  # a still marker: only the noise part changes
    assert float(np.mean(e**2)) / core**2 == pytest.approx(1.0, abs=0.03)
    assert abs(float(np.mean(e[1:] * e[:-1]) / np.mean(e**2))) < 0.03


@pytest.mark.render
@pytest.mark.slow
@pytest.mark.parametrize("camera", ["side", "side_high"])
def test_fast_frames_match_rendered_ones_on_the_loop_trajectory(gl: str, camera: str) -> None:
    """The rendered and the fast camera on the same trajectory states, on two other paths than the
    model was measured on (true-state carries of the object from (-0.02, 0.38) to (0.18, 0.42) and
    from (0.15, 0.44) to (-0.05, 0.39), where no body hides a marker: the fast mode models the
    occluder plate only): per point, the RMS error per axis of both paths pooled within 25 %, the
    detection rate within 5 points. One path's rendered RMS is a few draws of the pose part (the
    quintic's slow ends hold a marker on a few sub-pixel phases, and the part's amplitude changes
    along a path): 0.052-0.091 mm on four paths, the spread the pooled budget of 25 % covers."""
    from visionsync.presets import load_preset
    from visionsync.vision_check.camera_error import camera_of, loop_frames

    base = load_preset("pot_carry_vision")
    sums: dict[str, list[float]] = {}
    for start, end in (((-0.02, 0.38), (0.18, 0.42)), ((0.15, 0.44), (-0.05, 0.39))):
        cfg = dc.replace(base, scene=SCENE, object=dc.replace(base.object, start=start, end=end))
        cam_cfg = camera_of(cfg, camera)
        rendered = loop_frames(cfg, cam_cfg, 0.0)
        fast = loop_frames(cfg, dc.replace(cam_cfg, sensing="fast"), 0.0, sensing="fast")
        for p in ("left/ee", "left/elbow", "right/ee", "right/elbow"):
            er, ef = rendered.plane_error(p), fast.plane_error(p)
            sr, sf = np.all(np.isfinite(er), axis=1), np.all(np.isfinite(ef), axis=1)
            assert abs(sr.mean() - sf.mean()) <= 0.05, (p, start, sr.mean(), sf.mean())
            acc = sums.setdefault(p, [0.0, 0.0, 0.0, 0.0])
            acc[0] += float(np.sum(er[sr] ** 2))
            acc[1] += er[sr].size
            acc[2] += float(np.sum(ef[sf] ** 2))
            acc[3] += ef[sf].size
    for p, (ssr, nr, ssf, nf) in sums.items():
        rms_r, rms_f = math.sqrt(ssr / nr), math.sqrt(ssf / nf)
        assert 1 / 1.25 <= rms_f / rms_r <= 1.25, (p, rms_r, rms_f)


@pytest.mark.render
@pytest.mark.slow
def test_closed_loop_sync_error_close_to_rendered(gl: str) -> None:
    """The pot carry (fused, 5 s): the rendered run (no pixel noise: the same for every seed)
    against the fast mode over 8 seeds. The RMS sync error, a time average over the run, within
    the issue's 20 % of the fast mean; the max, set by the start-up transient and so by the error
    of the few frames at the start pose (one draw of the pose part in the rendered run, one per
    seed in the fast runs), inside the fast runs' 3-sigma spread about their mean: the rendered
    run is a draw the fast mode could have made."""
    from visionsync.experiment.metrics import compute_metrics
    from visionsync.experiment.runner import run_experiment
    from visionsync.presets import load_preset

    base = load_preset("pot_carry_vision")

    def run(sensing: str, seed: int) -> tuple[float, float]:
        fused = dc.replace(config_feedback(base), kind="fused")
        cfg = replace_config(base, scene=SCENE, seed=seed, feedback=fused,
                             cameras=tuple(dc.replace(c, sensing=sensing) for c in base.cameras))
        res = run_experiment(cfg)
        assert res.status == "ok"
        m = compute_metrics(res.arrays, [a.name for a in cfg.arms],
                            {a.name: cfg.controller.space for a in cfg.arms}, res.info, res.status)
        return m["max_abs_sync_error_m"], m["rms_sync_error_m"]

    r_max, r_rms = run("rendered", 0)
    fast = np.array([run("fast", seed) for seed in range(8)])
    f_max, f_rms = fast.mean(axis=0)
    assert abs(f_max - r_max) <= 3.0 * float(np.std(fast[:, 0], ddof=1)), (r_max, fast[:, 0])
    assert abs(f_rms - r_rms) <= 0.2 * r_rms, (r_rms, fast[:, 1])
