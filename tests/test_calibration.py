"""Camera calibration: file I/O, lens model, degenerate inputs and errors (no rendering)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from visionsync.calibration.board_views import plan_views
from visionsync.calibration.charuco import BoardDetection, CharucoSpec, CharucoTarget
from visionsync.calibration.files import (
    CameraCalibration,
    load_camera_model,
    read_calibration,
    write_calibration,
)
from visionsync.calibration.intrinsics import calibrate_intrinsics, check_pose_diversity
from visionsync.errors import CalibrationError, ConfigError
from visionsync.geometry.camera import CameraModel
from visionsync.geometry.lens import DistortionRemap, LensDistortion, parse_distortion

W, H = 640, 480
K_TRUE = np.array([[579.41, 0.0, 319.5], [0.0, 579.41, 239.5], [0.0, 0.0, 1.0]])
R_DOWN = np.diag([1.0, -1.0, -1.0])  # camera looking straight down, image x = world x


def _camera(dist: tuple[float, ...] = (0.0,) * 5, size: tuple[int, int] = (W, H)) -> CameraModel:
    return CameraModel(name="overhead", width=size[0], height=size[1], K=K_TRUE,
                       dist=np.array(dist), R_world_cam=R_DOWN, p_world_cam=[0.0, 0.25, 1.3])


def _synthetic_detections(cam: CameraModel, max_tilt_deg: float, n: int = 12,
                          noise_px: float = 0.0) -> list[BoardDetection]:
    """Board corners projected exactly (no renderer) for planned poses."""
    target = CharucoTarget()
    rng = np.random.default_rng(3)
    out = []
    for pose in plan_views(cam, target.spec, n, rng, max_tilt_deg=max_tilt_deg):
        pts_b = target.corners_board
        uv = cam.project(pts_b @ pose.R_world_board.T + pose.p_world_board)
        keep = cam.in_image(uv)
        uv = uv[keep] + rng.normal(0.0, noise_px, size=(int(keep.sum()), 2))
        ids = np.flatnonzero(keep).astype(np.int32)
        out.append(BoardDetection(ids, uv, pts_b[keep], np.zeros(0, np.int32)))
    return out


# ----------------------------------------------------------------------------- lens model
def test_undistort_inverts_distort_over_the_image() -> None:
    lens = LensDistortion(np.array([-0.2, 0.05, 0.001, -0.0005, 0.0]))
    u, v = np.meshgrid(np.linspace(0, W - 1, 33), np.linspace(0, H - 1, 25))
    xn = (np.column_stack([u.ravel(), v.ravel()]) - K_TRUE[:2, 2]) / K_TRUE[0, 0]
    back = lens.distort(lens.undistort(xn))
    # OpenCV's iteration stops at a residual of 1e-14 (normalised) = 6e-12 px: measured 5.7e-12 px.
    assert np.max(np.abs(back - xn)) * K_TRUE[0, 0] < 1e-10  # px


def test_lens_matches_opencv_projection() -> None:
    import cv2

    dist = np.array([-0.2, 0.05, 0.001, -0.0005, 0.01])
    pts = np.random.default_rng(0).uniform([-0.5, -0.4, 1.0], [0.5, 0.4, 2.0], size=(50, 3))
    uv_cv = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K_TRUE, dist)[0].reshape(-1, 2)
    xd = LensDistortion(dist).distort(pts[:, :2] / pts[:, 2:])
    assert np.max(np.abs(xd * K_TRUE[0, 0] + K_TRUE[:2, 2] - uv_cv)) < 1e-9


def test_remap_samples_the_undistorted_point() -> None:
    """Every output pixel samples the canvas at the ideal image of its own ray."""
    lens = LensDistortion(np.array([-0.2, 0.05, 0.0, 0.0, 0.0]))
    remap = DistortionRemap(K_TRUE, lens, W, H)
    assert remap.pad[0] > 0 and remap.pad[1] > 0  # barrel: the canvas is larger
    assert remap.map_x.min() >= 0 and remap.map_x.max() <= remap.canvas_size[0] - 1
    assert remap.map_y.min() >= 0 and remap.map_y.max() <= remap.canvas_size[1] - 1
    j, i = 17, 600
    ideal = np.array([remap.map_x[j, i] - remap.pad[0], remap.map_y[j, i] - remap.pad[1]])
    xd = lens.distort(((ideal - K_TRUE[:2, 2]) / K_TRUE[0, 0])[None])[0]
    assert np.allclose(xd * K_TRUE[0, 0] + K_TRUE[:2, 2], [i, j], atol=1e-3)  # float32 maps


def test_folding_distortion_is_rejected() -> None:
    with pytest.raises(ConfigError, match="folds back"):
        DistortionRemap(K_TRUE, LensDistortion(np.array([-1.5, 0.0, 0.0, 0.0, 0.0])), W, H)


@pytest.mark.parametrize("margin", [1e-2, 1e-3, 1e-4])
def test_fold_check_finds_the_analytic_fold(margin: float) -> None:
    """A pure k1 < 0 gives f(r) = r + k1 r^3, which peaks at r = 1/sqrt(-3 k1) with
    f = (2/3)/sqrt(-3 k1): the frame's corner radius r_c is invertible iff k1 >= -4 / (27 r_c^2).
    Just inside, undistorting the whole frame converges; just outside, the check refuses."""
    r_c = math.hypot(W - 1 - K_TRUE[0, 2], H - 1 - K_TRUE[1, 2]) / K_TRUE[0, 0]
    k1_fold = -4.0 / (27.0 * r_c**2)
    inside = LensDistortion(np.array([k1_fold * (1 - margin), 0.0, 0.0, 0.0, 0.0]))
    inside.check_invertible(r_c)
    remap = DistortionRemap(K_TRUE, inside, W, H)
    assert np.all(np.isfinite(remap.map_x)) and remap.pad[0] > 0
    outside = LensDistortion(np.array([k1_fold * (1 + margin), 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ConfigError, match="folds back inside the field of view"):
        outside.check_invertible(r_c)


def test_fold_check_covers_k2_and_k3_and_leaves_small_radii_alone() -> None:
    # k2 < 0 folds where 1 + 5 k2 r^4 = 0 without k1 (r = 0.5 for k2 = -3.2, f = 0.4 there).
    lens = LensDistortion(np.array([0.0, -3.2, 0.0, 0.0, 0.0]))
    lens.check_invertible(0.39)
    with pytest.raises(ConfigError, match="folds back"):
        lens.check_invertible(0.41)
    with pytest.raises(ConfigError, match="folds back"):
        LensDistortion(np.array([0.0, 0.0, 0.0, 0.0, -2.0])).check_invertible(0.69)
    # p1 = 2 folds the y axis (y_d = y + 6 y^2 turns at y = -1/12): not radial, so the residual
    # check after OpenCV's iteration refuses it.
    with pytest.raises(ConfigError, match="cannot be inverted.*residual"):
        LensDistortion(np.array([0.0, 0.0, 2.0, 0.0, 0.0])).undistort([[0.0, 0.6]])


@pytest.mark.parametrize("text", ["a,b", "1,2,3,4,5,6", ""])
def test_bad_distortion_text(text: str) -> None:
    with pytest.raises(ConfigError, match="distortion"):
        parse_distortion(text)


def test_distortion_text_is_padded() -> None:
    assert parse_distortion("-0.2,0.05") == (-0.2, 0.05, 0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- solving
def test_exact_corners_recover_the_camera() -> None:
    """Noise-free synthetic corners: calibrateCamera returns the truth to numerical precision."""
    cam = _camera((-0.2, 0.05, 0.0, 0.0, 0.0))
    intr = calibrate_intrinsics(_synthetic_detections(cam, 30.0, n=15), (W, H))
    assert intr.rms_px < 1e-3
    assert np.allclose(intr.K, K_TRUE, atol=1e-3)
    assert np.allclose(intr.dist, cam.dist, atol=1e-5)


def test_outliers_that_persist_leave_a_solve_of_the_views_returned(monkeypatch: pytest.MonkeyPatch) -> None:
    """A view that stays an outlier after every round (here the newest usable view each time, its
    error set to 50 px): three rounds leave three out, the fourth solve is of the views returned
    (each view its own RMS error), not of the views before the last rejection."""
    from visionsync.calibration import intrinsics

    real, calls = intrinsics._solve, []

    def inflated(detections, usable, size):  # type: ignore[no-untyped-def]
        sol = real(detections, usable, size)
        calls.append(list(usable))
        per_view = sol.per_view.copy()
        per_view[-1] = 50.0  # px: above any outlier limit of the others
        return sol._replace(per_view=per_view)

    monkeypatch.setattr(intrinsics, "_solve", inflated)
    intr = calibrate_intrinsics(_synthetic_detections(_camera(), 30.0, n=15), (W, H))
    assert len(calls) == 4 and calls[-1] == list(intr.used)
    assert len(intr.used) == 12 and len(intr.per_view_rms_px) == 12
    assert sorted(intr.rejected) == [12, 13, 14]
    assert all(why.startswith("reprojection error") for why in intr.rejected.values())


def test_fronto_parallel_views_are_degenerate() -> None:
    dets = _synthetic_detections(_camera(), 0.0)
    with pytest.raises(CalibrationError, match="fronto-parallel.*focal length is unobservable"):
        check_pose_diversity(dets)
    with pytest.raises(CalibrationError, match="degenerate views"):
        calibrate_intrinsics(dets, (W, H))


def test_too_few_usable_views_says_why() -> None:
    dets = _synthetic_detections(_camera(), 30.0, n=10)
    empty = BoardDetection(np.zeros(0, np.int32), np.zeros((0, 2)), np.zeros((0, 3)),
                           np.zeros(0, np.int32))
    few = BoardDetection(dets[0].ids[:5], dets[0].pixels[:5], dets[0].points_board[:5],
                         np.zeros(0, np.int32))
    views = dets[:5] + [empty, empty, few]
    with pytest.raises(CalibrationError, match=r"5 of 8 usable, 8 needed; rejected: board not "
                       r"found: views 5, 6; too few corners: views 7"):
        calibrate_intrinsics(views, (W, H))


def test_board_never_visible() -> None:
    empty = BoardDetection(np.zeros(0, np.int32), np.zeros((0, 2)), np.zeros((0, 3)),
                           np.zeros(0, np.int32))
    with pytest.raises(CalibrationError, match="never visible.*12 views"):
        calibrate_intrinsics([empty] * 12, (W, H))


def test_board_spec_validation() -> None:
    with pytest.raises(ConfigError, match="available: DICT_4X4_50"):
        CharucoSpec(dictionary="DICT_NOPE")
    with pytest.raises(ConfigError, match="marker_length"):
        CharucoSpec(marker_length=0.05, square_length=0.04)
    with pytest.raises(ConfigError, match="needs 60 markers but DICT_4X4_50 holds 50"):
        CharucoSpec(squares_x=12, squares_y=10, dictionary="DICT_4X4_50")


# ----------------------------------------------------------------------------- files
def _calibration() -> CameraCalibration:
    rng = np.random.default_rng(1)
    K = K_TRUE + np.array([[rng.normal(), 0, rng.normal()], [0, rng.normal(), rng.normal()],
                           [0, 0, 0]]) / 3.0
    ang = rng.normal(size=3) * 0.01
    import cv2

    R = R_DOWN @ cv2.Rodrigues(ang)[0]
    cam = CameraModel("overhead", W, H, K, rng.normal(size=5) / 7, R,
                      [1 / 3, 0.25 + 1e-7, 1.3 - math.pi * 1e-5])
    meta = {"views_used": 29, "rms_px": 0.0612345678901234, "date": "2026-01-01T00:00:00+00:00",
            "board": CharucoSpec().to_dict(), "per_view_rms_px": [0.1 / 3, 0.2 / 7]}
    return CameraCalibration(cam, True, meta)


def test_calibration_file_round_trips_losslessly(tmp_path: Path) -> None:
    calib = _calibration()
    paths = write_calibration(calib, tmp_path / "cam.yaml", fmt="both")
    assert [p.name for p in paths] == ["cam.yaml", "cam.ros.yaml"]
    back = read_calibration(paths[0])
    c0, c1 = calib.camera, back.camera
    assert (c1.name, c1.width, c1.height) == (c0.name, c0.width, c0.height)
    for a in ("K", "dist", "R_world_cam", "p_world_cam"):
        assert np.array_equal(getattr(c1, a), getattr(c0, a)), a  # bit for bit
    assert back.meta["rms_px"] == calib.meta["rms_px"]
    assert back.meta["board"] == calib.meta["board"]
    assert back.meta["per_view_rms_px"] == calib.meta["per_view_rms_px"]
    ros = read_calibration(paths[1])
    assert not ros.has_pose
    assert np.array_equal(ros.camera.K, c0.K) and np.array_equal(ros.camera.dist, c0.dist)
    text = paths[1].read_text()
    assert "distortion_model: plumb_bob" in text and "projection_matrix:" in text


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="does not exist"):
        read_calibration(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("image_width: [1, 2\n  : : :\n")
    with pytest.raises(CalibrationError, match="bad.yaml"):
        read_calibration(bad)
    partial = tmp_path / "partial.yaml"
    partial.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n")
    with pytest.raises(CalibrationError, match="lacks 'camera_matrix'"):
        read_calibration(partial)
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n"
                     "  cols: 3\n  data: [1, 2, 3]\ndistortion_coefficients:\n  rows: 1\n"
                     "  cols: 5\n  data: [0, 0, 0, 0, 0]\n")
    with pytest.raises(CalibrationError, match=r"camera_matrix says 3x3 \(9 values\) but its data holds 3"):
        read_calibration(wrong)


def test_load_camera_model_sources(tmp_path: Path) -> None:
    truth = _camera()
    assert load_camera_model("truth", truth) is truth
    assert load_camera_model("auto", truth, calibration_dir=tmp_path, scene="s") is truth
    with pytest.raises(CalibrationError, match="does not exist"):
        load_camera_model("calibration", truth, calibration_dir=tmp_path, scene="s")
    calib = _calibration()
    write_calibration(calib, tmp_path / "s_overhead.yaml", fmt="both")
    cam = load_camera_model("auto", truth, calibration_dir=tmp_path, scene="s")
    assert np.array_equal(cam.K, calib.camera.K)
    with pytest.raises(CalibrationError, match="640x480 image but camera 'overhead' renders "
                       "320x240"):
        load_camera_model(tmp_path / "s_overhead.yaml", _camera(size=(320, 240)))
    with pytest.raises(CalibrationError, match="intrinsics only"):
        load_camera_model(tmp_path / "s_overhead.ros.yaml", truth)
