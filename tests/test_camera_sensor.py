"""The loop camera (``CameraSensor``), its start-up checks and base poses by vision, and the occluder.

Scene: the pot carry's vertical plane (``pot_carry_vertical``), cameras ``side`` (1.3 m in front of
the plane, 2.2 mm per pixel at it, 640x480) and ``side_high`` (35 deg above it). Poses: the arms
holding the pot's grasp points (eq. 5.2) with the pot's centre at five points of its path (eq. 5.1).

Budgets: the vision budget of ``tests/test_vision.py`` (end effector mean <= 0.3 mm, max <= 1 mm);
where a number is pinned, it is the value measured here (Mesa llvmpipe) with the margin stated.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray

from visionsync.calibration.files import CameraCalibration, write_calibration
from visionsync.config import LoopCameraConfig, OccluderConfig, subframe_offsets
from visionsync.dynamics.arm import PlanarKinematics
from visionsync.errors import CalibrationError, ConfigError, RenderError, SceneError
from visionsync.geometry.camera import CameraModel
from visionsync.sensors.camera import CameraSensor, tracked_points
from visionsync.sensors.startup import check_initial_visibility, startup_observations, vision_base_poses
from visionsync.sim.occluder import Occluder
from visionsync.sim.scene import Scene
from visionsync.sim.view import SimView

SCENE = "pot_carry_vertical"
EE_MEAN_MM, EE_MAX_MM = 0.3, 1.0  # the vision budget (tests/test_vision.py)
#: Object centre along its path (eq. 5.1: from (-0.05, 0.4) to (0.2, 0.4) in the task frame).
PATH_X = np.linspace(-0.05, 0.2, 5)
GRASP = {"left": -0.1, "right": 0.1}
EE = ("left/ee", "right/ee")


def _carry_pose(plant: Scene, x_obj: float) -> dict[str, NDArray[np.float64]]:
    """Arms on their grasp points (elbows up) with the pot's centre at (x_obj, 0.4); returns q."""
    q = {}
    for arm, dx in GRASP.items():
        h = plant.arms[arm]
        kin = PlanarKinematics(h.params.l1, h.params.l2)
        xb = h.from_task(np.array([x_obj + dx, 0.4]))
        q[arm] = kin.ik(xb, kin.elbow_sign(xb, "up"))
        plant.set_joint_state(arm, q[arm], np.zeros(2))
    plant.forward()
    plant.place_lumped_pot("left", "right")
    plant.forward()
    return q


def _truth(plant: Scene, point: str) -> NDArray[np.float64]:
    return plant.data.site_xpos[mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_SITE, point)].copy()


class Rig:
    def __init__(self) -> None:
        self.plant = Scene(SCENE, ("left", "right"))
        self.q0 = _carry_pose(self.plant, PATH_X[0])
        self.view = SimView(self.plant)


@pytest.fixture()
def rig() -> Rig:
    return Rig()


@pytest.fixture()
def cams(gl: str, rig: Rig) -> Iterator[list[CameraSensor]]:
    sensors = [CameraSensor(LoopCameraConfig(name=c), rig.view) for c in ("side", "side_high")]
    yield sensors
    for s in sensors:
        s.close()


# ------------------------------------------------------------------ construction (no rendering)
def test_missing_camera_names_it_and_lists_the_scene_cameras(rig: Rig) -> None:
    with pytest.raises(ConfigError, match=r"^sensors\[overhead\]: scene 'pot_carry_vertical' has no camera "
                                          r"'overhead'; its cameras: side, side_high$"):
        CameraSensor(LoopCameraConfig(name="overhead"), rig.view)


def test_resolution_above_the_offscreen_buffer(rig: Rig) -> None:
    with pytest.raises(RenderError, match=r"^sensors\[side\]: resolution 2000x1500 exceeds the scene's "
                                          r"offscreen buffer 1280x960"):
        CameraSensor(LoopCameraConfig(name="side", width=2000, height=1500), rig.view)


def test_calibration_file_for_another_image_size(rig: Rig, tmp_path: Path) -> None:
    d = rig.view.kinematics_copy()
    path = tmp_path / "side_640.yaml"
    write_calibration(CameraCalibration(CameraModel.from_mujoco(rig.plant.model, d, "side", 640, 480)),
                      path, fmt="opencv")
    cfg = LoopCameraConfig(name="side", width=320, height=240, model=str(path))
    with pytest.raises(CalibrationError) as info:
        CameraSensor(cfg, rig.view)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg == (f"sensors[side]: calibration file {str(path)!r} is for a 640x480 image but camera "
                   "'side' renders 320x240; recalibrate at that size")


def test_tracked_points_and_unknown_point(rig: Rig) -> None:
    from visionsync.perception.markers import MarkerLayout

    layout = MarkerLayout(rig.plant.model, rig.view.kinematics_copy())
    assert tracked_points(rig.view, layout) == ["left/ee", "left/elbow", "right/ee", "right/elbow", "pot"]
    with pytest.raises(ConfigError, match=r"no marker for tracked point 'left/wrist'; markers: left/base, "):
        CameraSensor(LoopCameraConfig(name="side"), rig.view, points=["left/wrist"])


def test_occluder_bad_input(rig: Rig) -> None:
    with pytest.raises(ConfigError, match=r"^occluder.camera: unknown camera 'top'; available cameras: side, "
                                          r"side_high$"):
        Occluder(rig.plant, OccluderConfig(camera="top"))
    with pytest.raises(ConfigError, match=r"occluder.blocks: no marker 'left/hand' in the scene; markers: "):
        Occluder(rig.plant, OccluderConfig(blocks=("left/hand",)))
    with pytest.raises(ConfigError, match=r"occluder.distance = 3 m is not in front of the blocked points"):
        Occluder(rig.plant, OccluderConfig(distance=3.0))


def test_occluder_follows_the_points_every_ms_and_parks_outside(rig: Rig) -> None:
    """On the line of sight from camera c to the points' centroid, ``distance`` from c; re-placed
    when the points have moved and 1 ms has passed; parked before and after the interval."""
    occ = Occluder(rig.plant, OccluderConfig(camera="side", start=1.0, duration=0.5, distance=0.4))
    d, mocap = rig.plant.data, occ._mocap
    np.testing.assert_array_equal(d.mocap_pos[mocap], occ.park_pos)
    occ.update(0.999)
    np.testing.assert_array_equal(d.mocap_pos[mocap], occ.park_pos)

    def on_line() -> float:
        """Distance [m] of the plate's centre from the camera -> centroid line."""
        c = d.cam_xpos[occ.camera]
        u = d.site_xpos[occ._faces].mean(axis=0) - c  # the marker faces' centroid
        u /= np.linalg.norm(u)
        w = d.mocap_pos[mocap] - c
        return float(np.linalg.norm(w - (w @ u) * u))

    occ.update(1.0)
    first = d.mocap_pos[mocap].copy()
    assert np.linalg.norm(first - d.cam_xpos[occ.camera]) == pytest.approx(0.4, abs=1e-9)
    assert on_line() < 1e-3
    _carry_pose(rig.plant, PATH_X[2])  # the points move 0.125 m
    occ.update(1.0005)
    np.testing.assert_array_equal(d.mocap_pos[mocap], first)  # within 1 ms: not re-placed
    occ.update(1.001)
    assert np.linalg.norm(d.mocap_pos[mocap] - first) > 0.03 and on_line() < 1e-3
    occ.update(1.5)
    np.testing.assert_array_equal(d.mocap_pos[mocap], occ.park_pos)


def test_scene_without_occluder(tmp_path: Path) -> None:
    shipped = Scene(SCENE, ()).path
    path = tmp_path / "bare.xml"
    path.write_text(re.sub(r'<body name="occluder".*?</body>', "", shipped.read_text(), flags=re.S))
    (tmp_path / "textures").symlink_to(shipped.parent / "textures")  # found next to the scene
    with pytest.raises(SceneError, match=r"scene 'bare.xml' has no occluder"):
        Occluder(Scene(path, ("left", "right")), OccluderConfig())


# ------------------------------------------------------------------ one frame
@pytest.mark.render
def test_frame_measures_end_effectors_within_vision_budget(rig: Rig, cams: list[CameraSensor]) -> None:
    """Measured (llvmpipe, 5 poses along the carry, both end effectors): side mean 0.097 mm, max
    0.165 mm; side_high mean 0.089 mm, max 0.239 mm; pinned at 1.5x the mean and ~1.7x the max.
    Every error within 3 sigma of the pipeline's expected error (measured: at most 0.83 sigma)."""
    errs: dict[str, list[float]] = {"side": [], "side_high": []}
    for x in PATH_X:
        _carry_pose(rig.plant, x)
        rig.view.refresh()
        for s in cams:
            meas = {m.point: m for m in s.sample(rig.view.t, rig.view)}
            assert [m.point for m in meas.values()] == s.points
            for p in EE:
                m = meas[p]
                assert m.p is not None and m.sensor == s.name and m.t == rig.view.t
                e = float(np.linalg.norm(np.array(m.p) - _truth(rig.plant, p)))
                assert e <= 3 * m.sigma, (s.name, p, e, m.sigma)
                errs[s.name].append(1e3 * e)
    for cam, (mean_pin, max_pin) in {"side": (0.15, 0.3), "side_high": (0.15, 0.4)}.items():
        mm = np.array(errs[cam])
        assert mm.mean() <= min(EE_MEAN_MM, mean_pin) and mm.max() <= min(EE_MAX_MM, max_pin), (cam, mm)


@pytest.mark.render
def test_pixel_noise_raises_the_error_in_proportion(rig: Rig, gl: str) -> None:
    """Per-pixel Gaussian noise of sigma_n grey levels moves the measured end effectors by an rms
    proportional to sigma_n (small-noise regime: a corner is a least-squares fit of noisy
    gradients). Measured on ``side`` (24 frames each): rms 0.039 mm at 4 and 0.081 mm at 8 grey
    levels, i.e. 0.010 mm per grey level (~0.004 px per axis); rms(8) / rms(4) = 2.05 (theory 2),
    pinned within 2 +- 0.3, and the slope within 0.006-0.02 mm per grey level."""
    pts = list(EE)
    with _sensor(rig, pts, 0.0) as s0:
        ref = np.array([m.p for m in s0.sample(0.0, rig.view)])
    rms = {}
    for sigma in (4.0, 8.0):
        s = _sensor(rig, pts, sigma)
        frames = np.array([[m.p for m in s.sample(0.0, rig.view)] for _ in range(24)])
        s.close()
        rms[sigma] = float(np.sqrt(((frames - ref) ** 2).sum(-1).mean())) * 1e3  # [mm]
    assert 1.7 <= rms[8.0] / rms[4.0] <= 2.3, rms
    per_grey = rms[8.0] / 8.0
    assert 0.006 <= per_grey <= 0.02, rms  # measured 0.010 mm per grey level


def _sensor(rig: Rig, points: list[str], noise: float, seed: int = 1) -> CameraSensor:
    return CameraSensor(LoopCameraConfig(name="side", pixel_noise=noise), rig.view, seed=seed,
                        points=points)


@pytest.mark.render
def test_same_seed_same_frames_other_seed_other_noise(rig: Rig, gl: str) -> None:
    runs = []
    for seed in (3, 3, 4):
        s = _sensor(rig, list(EE), 6.0, seed=seed)
        runs.append([m.p for _ in range(2) for m in s.sample(0.0, rig.view)])
        s.close()
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


@pytest.mark.render
def test_motion_blur_moves_the_point_to_the_mid_exposure_position(rig: Rig, gl: str) -> None:
    """A frame that averages its sub-frames shows the marker where it was at mid-exposure: the
    measured point lags the frame-time position by v T_e / 2 along the motion.

    Shoulder of the left arm at 1.5 rad/s (end effector 0.71 m/s), T_e = 8 ms, 4 sub-frames:
    v T_e / 2 = 2.83 mm; measured lag 2.90 mm (+2.5 %), 0.13 mm from the mid-exposure position
    (the sharp frame: 0.015 mm from the truth). Pinned: lag within 10 % of v T_e / 2, and within
    0.3 mm of the mid-exposure position.
    """
    q0 = rig.q0["left"]
    w = np.array([1.5, 0.0])

    def at(t: float) -> NDArray[np.float64]:
        rig.plant.set_joint_state("left", q0 + w * t, np.zeros(2))
        mujoco.mj_kinematics(rig.plant.model, rig.plant.data)
        return _truth(rig.plant, "left/ee")

    T_e, T = 0.008, 0.1
    cfg = LoopCameraConfig(name="side", rate=30.0, exposure=T_e, subframes=4)
    s = CameraSensor(cfg, rig.view, points=["left/ee"])
    for off in subframe_offsets(cfg):
        at(T - off)
        assert s.expose(T - off, rig.view) == ()
    p_end = at(T)
    (m,) = s.sample(T, rig.view)
    s.close()
    assert m.t == T  # stamped with the end of the exposure
    assert s.stats.frames == 1 and s.stats.subframes == 3
    v = (p_end - at(T - T_e)) / T_e
    speed = float(np.linalg.norm(v))
    lag = float((p_end - np.array(m.p)) @ v) / speed
    assert lag == pytest.approx(speed * T_e / 2, rel=0.10)
    assert np.linalg.norm(np.array(m.p) - at(T - T_e / 2)) <= 0.3e-3


@pytest.mark.render
def test_frame_log_rows_follow_frame_channels(rig: Rig, gl: str) -> None:
    s = CameraSensor(LoopCameraConfig(name="side"), rig.view, index=1)
    s.log = []
    occ = Occluder(rig.plant, OccluderConfig(camera="side", start=0.0, duration=0.5))
    seen_by_hook = []
    s.frame_hook = lambda t, img, cam, dets, meas: seen_by_hook.append((t, img.shape, len(dets), len(meas)))
    s.sample(0.0, rig.view)
    occ.update(0.1)
    s.sample(0.1, rig.view)
    s.close()
    channels = s.frame_channels()
    width = sum(math.prod(shape) for _, shape, _ in channels)
    assert width == 2 + 4 * len(s.points) + 1
    assert len(s.log) == 2 * width
    rows = np.array(s.log).reshape(2, width)
    names = [n for n, shape, _ in channels for _ in range(math.prod(shape))]
    col = {n: names.index(n) for n in names}
    assert rows[:, col["camera"]].tolist() == [1.0, 1.0]
    assert rows[:, col["t"]].tolist() == [0.0, 0.1]
    assert rows[:, col["n_seen"]].tolist() == [5.0, 2.0]  # the occluder hides both ee and the pot
    assert np.isnan(rows[1, col["left/ee/p"]: col["left/ee/p"] + 3]).all()
    assert np.isnan(rows[1, col["left/ee/sigma"]])
    assert np.isfinite(rows[1, col["left/elbow/p"]: col["left/elbow/p"] + 3]).all()
    assert seen_by_hook == [(0.0, (480, 640), 7, 5), (0.1, (480, 640), 4, 5)]


# ------------------------------------------------------------------ occlusion
@pytest.mark.render
def test_occluder_hides_the_end_effectors_from_side_and_side_high_sees_them(
        rig: Rig, cams: list[CameraSensor]) -> None:
    """Ground truth by segmentation, along the carry: while the occluder is on side's line of
    sight, no pixel of either end-effector plate shows it in side (visible fraction 0) while
    side_high sees all of each plate (fraction 1; budget >= 0.97, vision-check's full view);
    side loses both end effectors and side_high measures them within the vision budget; the elbows
    stay in side's view. Parked, it is seen by neither camera."""
    side, high = cams
    occ = Occluder(rig.plant, OccluderConfig(camera="side", start=1.0, duration=0.5, distance=0.4))
    occluder = occ.geom
    for k, x in enumerate(PATH_X):
        _carry_pose(rig.plant, x)
        t = 1.0 + 0.1 * k
        occ.update(t)
        assert occ.active(t) and occ.distance_used == pytest.approx(0.4)
        vis_side, vis_high = side.visibility(rig.view), high.visibility(rig.view)
        for p in EE:
            assert vis_side[p] == 0.0 and vis_high[p] >= 0.97, (x, p, vis_side[p], vis_high[p])
        assert vis_side["left/elbow"] >= 0.97 and vis_side["right/elbow"] >= 0.97
        m_side = {m.point: m for m in side.sample(t, rig.view)}
        m_high = {m.point: m for m in high.sample(t, rig.view)}
        for p in EE:
            assert m_side[p].p is None and m_side[p].sigma == math.inf
            assert m_high[p].p is not None
            assert np.linalg.norm(np.array(m_high[p].p) - _truth(rig.plant, p)) <= EE_MAX_MM * 1e-3
    occ.update(1.5)  # the interval is [start, start + duration)
    assert not occ.active(1.5)
    for s in cams:
        assert s.renderer is not None
        seg = rig.view.segment_into(s.renderer)
        assert not np.any(seg == occluder)
        assert all(v >= 0.97 for v in s.visibility(rig.view).values())


@pytest.mark.render
def test_initial_visibility(rig: Rig, cams: list[CameraSensor]) -> None:
    needed = ["left/base", "right/base", "left/ee", "right/ee", "left/elbow", "right/elbow"]
    both = check_initial_visibility(cams, rig.view, needed)
    assert both == {p: ["side", "side_high"] for p in needed}
    occ = Occluder(rig.plant, OccluderConfig(camera="side", start=0.0, duration=1.0))
    occ.update(0.0)
    assert check_initial_visibility(cams, rig.view, needed)["left/ee"] == ["side_high"]
    with pytest.raises(ConfigError, match=r"^marker 'left/ee' \(id 2\) is seen by no camera at t = 0 s; "
                                          r"cameras tried: side$"):
        check_initial_visibility(cams[:1], rig.view, needed)
    with pytest.raises(ConfigError, match=r"needs point 'left/hand', which has no marker"):
        check_initial_visibility(cams, rig.view, ["left/hand"])


# ------------------------------------------------------------------ base poses by vision
@pytest.mark.render
def test_base_poses_by_vision(rig: Rig, cams: list[CameraSensor]) -> None:
    """Base position from the base markers, heading from the elbow and end-effector markers at the
    known start-up angles, fused over side and side_high. Measured: position 0.030 mm (both arms),
    heading 0.0053 deg (left), 0.0017 deg (right); pinned at 0.1 mm and 0.02 deg. The hand-measured
    error the issue gives the encoder mode (5 mm) is 170x larger."""
    arms = ["left", "right"]
    kin = {a: (rig.plant.arms[a].params.l1, rig.plant.arms[a].params.l2) for a in arms}
    q0 = {a: (float(q[0]), float(q[1])) for a, q in rig.q0.items()}
    obs = startup_observations(cams, rig.view)
    poses = vision_base_poses(cams, rig.view, arms, q0, kin, observations=obs)
    for a in arms:
        h = rig.plant.arms[a]
        dp = float(np.linalg.norm(poses[a].p_world_base - h.p_world_base))
        dR = poses[a].R_world_base.T @ h.R_world_base
        dpsi = math.degrees(math.acos(min(1.0, (np.trace(dR) - 1.0) / 2.0)))
        assert dp <= 0.1e-3 and dpsi <= 0.02, (a, dp, dpsi)
    # The same frames give the same poses (the start-up noise stream is fresh on every call).
    again = vision_base_poses(cams, rig.view, arms, q0, kin)
    assert all(np.array_equal(again[a].R_world_base, poses[a].R_world_base) for a in arms)
    with pytest.raises(ConfigError, match="arm 'middle' needs its start-up angles"):
        vision_base_poses(cams, rig.view, ["middle"], q0, kin, observations=obs)


@pytest.mark.render
@pytest.mark.parametrize("cameras", [("side",), ("side", "side_high")])
def test_second_camera_takes_over_through_the_occlusion(rig: Rig, gl: str, cameras: tuple[str, ...]) -> None:
    """Frames at 25 Hz into the left arm's estimator (Kalman, max coast 0.1 s) while the occluder
    hides the end effectors from ``side`` during [0.1, 0.35) s: with ``side`` alone the point is
    lost once it has coasted 0.1 s and tracked again at the first frame after the occlusion; with
    ``side_high`` as well every frame still measures it, so it never even coasts."""
    from visionsync.estimation.arm import CameraArmEstimator
    from visionsync.estimation.kalman import PointKalman
    from visionsync.geometry.base_pose import BasePose
    from visionsync.measurements import JointMeasurement

    h = rig.plant.arms["left"]
    est = CameraArmEstimator("left", BasePose(h.R_world_base, h.p_world_base),
                             lambda: PointKalman("cv", q=1.0, max_coast=0.1), fallback="hold")
    est.update(JointMeasurement(0.0, "encoder", "left", tuple(rig.q0["left"].tolist())))
    sensors = [CameraSensor(LoopCameraConfig(name=c, rate=25.0), rig.view, points=["left/ee"])
               for c in cameras]
    occ = Occluder(rig.plant, OccluderConfig(camera="side", start=0.1, duration=0.25))
    status = {}
    try:
        for k in range(12):
            t = k * 0.04
            occ.update(t)
            for s in sensors:
                for m in s.sample(t, rig.view):
                    est.update(m)
            status[round(t, 2)] = est.status(t)
    finally:
        for s in sensors:
            s.close()
    if len(cameras) == 2:
        assert set(status.values()) == {"tracking"}
    else:
        # last seen at 0.08 s: coasting from the next frame, lost beyond 0.18 s, back at 0.36 s
        assert [status[t] for t in (0.08, 0.12, 0.16, 0.2, 0.32, 0.36)] == [
            "tracking", "coasting", "coasting", "lost", "lost", "tracking"]
