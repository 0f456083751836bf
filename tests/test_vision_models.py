"""Camera models in the vision pipeline (issue 4, "Use"): config, true vs calibrated model in
vision-check, lens distortion carried by the camera's config, and the marker-route extrinsics.

Budgets: the issue's targets (calibrated world error within 1.5x the true model's; camera pose
within 2 mm and 0.1 deg), the vision budget (end effector mean <= 0.3 mm, max <= 1 mm), and for
the pose covariance the sampling error of a Monte-Carlo standard deviation.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from visionsync.calibration.extrinsics import pose_from_points, pose_uncertainty
from visionsync.calibration.files import CALIBRATION_DIR
from visionsync.cli import build_parser, main
from visionsync.config import CameraConfig, VisionConfig, load_vision_config, loads_vision_config
from visionsync.errors import ConfigError
from visionsync.geometry.camera import CameraModel
from visionsync.geometry.lens import Rectifier

BARREL = (-0.2, 0.05, 0.0, 0.0, 0.0)
K_TRUE = np.array([[579.41, 0.0, 319.5], [0.0, 579.41, 239.5], [0.0, 0.0, 1.0]])
R_DOWN = np.diag([1.0, -1.0, -1.0])
EE_MEAN_MM, EE_MAX_MM = 0.3, 1.0


def _camera(dist: tuple[float, ...] = (0.0,) * 5) -> CameraModel:
    return CameraModel(name="overhead", width=640, height=480, K=K_TRUE, dist=np.array(dist),
                       R_world_cam=R_DOWN, p_world_cam=[0.0, 0.25, 1.3])


# --------------------------------------------------------------------------- config (no GL)
def test_vision_config_loads_cameras_with_distortion_and_model(tmp_path: Path) -> None:
    path = tmp_path / "v.toml"
    path.write_text(
        'scene = "pot_carry"\nposes = 6\nseed = 3\nblobs = false\n'
        '[[cameras]]\nname = "overhead"\ndistortion = [-0.2, 0.05, 0, 0, 0]\nmodel = "truth"\n'
        '[[cameras]]\nname = "oblique"\nwidth = 320\nheight = 240\nshadows = true\n'
    )
    cfg = load_vision_config(path)
    assert cfg.poses == 6 and cfg.seed == 3 and not cfg.blobs
    over, obl = cfg.cameras
    assert over.distortion == BARREL and over.model == "truth" and over.distorted
    assert (obl.width, obl.height, obl.shadows, obl.model) == (320, 240, True, "auto")
    assert not obl.distorted and obl.distortion == (0.0,) * 5
    assert VisionConfig().cameras == () and CameraConfig().model == "auto"


@pytest.mark.parametrize(("text", "match"), [
    ("colour = 1", r"unknown key 'colour'; valid keys: blobs, cameras, poses, scene, seed"),
    ('[[cameras]]\nname = "o"\nlens = 1',
     r"unknown key 'lens' in \[cameras\[o\]\]; valid keys: blur, distortion, height, model, "
     r"multisample, name, shadows, width"),
    ('[[cameras]]\nname = "o"\ndistortion = [0.1, 0.2]',
     r"cameras\[o\]\.distortion must have 5 entries k1, k2, p1, p2, k3; got 2"),
    ('[[cameras]]\nname = "o"\ndistortion = ["a", 0, 0, 0, 0]',
     r"cameras\[o\]\.distortion\[0\] must be a number, got 'a'"),
    ('[[cameras]]\nname = "o"\nwidth = 0', r"cameras\[o\]\.width must be > 0, got 0"),
    ('[[cameras]]\nname = "o"\nshadows = 1', r"cameras\[o\]\.shadows must be true or false"),
    ('[[cameras]]\nname = "o"\nmodel = ""', r"model must be one of auto, truth, pinhole, calibration or"),
    ('[[cameras]]\nname = "a"\n[[cameras]]\nname = "a"', r"names must be unique"),
    ("poses = 0", r"poses must be > 0, got 0"),
    ("poses = 1.5", r"poses must be an integer"),
    ("scene = ", r"not valid TOML"),
])
def test_vision_config_errors(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        loads_vision_config(text)


def test_flags_override_the_config_file(tmp_path: Path) -> None:
    from visionsync.commands.vision_check import _vision_config

    path = tmp_path / "v.toml"
    path.write_text('poses = 9\n[[cameras]]\nname = "overhead"\nmodel = "truth"\n'
                    'distortion = [-0.1, 0, 0, 0, 0]\n')
    parse = build_parser().parse_args
    cfg = _vision_config(parse(["vision-check", "--config", str(path)]))
    assert cfg.poses == 9 and [c.name for c in cfg.cameras] == ["overhead"]
    assert cfg.cameras[0].distortion[0] == -0.1
    cfg = _vision_config(parse(["vision-check", "--config", str(path), "--poses", "4",
                                "--camera-model", "auto", "--distortion=-0.2,0.05",
                                "--resolution", "320x240"]))
    c = cfg.cameras[0]
    assert cfg.poses == 4 and c.model == "auto" and c.distortion == BARREL
    assert (c.width, c.height) == (320, 240)
    # Flags alone still work, and a camera-level flag reaches every camera of the scene.
    cfg = _vision_config(parse(["vision-check", "--camera-model", "truth"]))
    assert [c.name for c in cfg.cameras] == ["overhead", "oblique"]
    assert all(c.model == "truth" for c in cfg.cameras)
    assert _vision_config(parse(["vision-check"])) == VisionConfig()


def test_missing_calibration_file_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    # The oblique camera has no calibration file; "calibration" requires it (checked before any
    # rendering), "auto" would fall back to the truth.
    assert not (CALIBRATION_DIR / "pot_carry_oblique.yaml").exists()
    assert main(["vision-check", "--camera", "oblique", "--camera-model", "calibration"]) == 2
    err = capsys.readouterr().err
    assert "pot_carry_oblique.yaml' does not exist; files in" in err
    assert "pot_carry_overhead.yaml" in err


# --------------------------------------------------------------------------- geometry (no GL)
def test_rectifier_canvas_holds_the_whole_frame_and_maps_back() -> None:
    cam = _camera(BARREL)
    rect = Rectifier(cam)
    assert rect.pad[0] > 0 and rect.pad[1] > 0  # barrel: the ideal image is larger
    pts = np.random.default_rng(0).uniform([-0.6, -0.2, 0.0], [0.6, 0.7, 0.05], (60, 3))
    back = rect.to_frame(rect.pinhole.project(pts))
    assert np.max(np.abs(back - cam.project(pts))) < 1e-9
    # Every frame corner lands inside the canvas.
    corners = np.array([[-0.5, -0.5], [639.5, -0.5], [639.5, 479.5], [-0.5, 479.5]])
    f, c = np.diag(cam.K)[:2], cam.K[:2, 2]
    ideal = rect.lens.undistort((corners - c) / f) * f + rect.pinhole.K[:2, 2]
    assert rect.pinhole.in_image(ideal).all()
    assert Rectifier(_camera()).is_identity and Rectifier(_camera()).pinhole is not None


def _base_corners() -> np.ndarray:
    """Corners of pot_carry's two base markers (0.07 m, at x = +-0.4 m, 0.03 m up)."""
    h = 0.035
    sq = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    return np.vstack([sq + [x, 0.0, 0.03] for x in (-0.4, 0.4)])


def test_pose_covariance_matches_monte_carlo_and_names_the_weak_axis() -> None:
    """PnP on the two base markers: the Jacobian covariance equals the scatter of solutions
    under Gaussian pixel noise, and the worst rotation is about the line joining the bases.

    400 trials: the sample standard deviation has ~3.5 % relative error; 15 % allowed (the
    covariance is first order).
    """
    cam = _camera()
    P = _base_corners()
    uv = cam.project(P)
    sigma = 0.05
    unc = pose_uncertainty(P, uv, cam.K, cam.R_world_cam, cam.p_world_cam, sigma_px=sigma)
    rng = np.random.default_rng(11)
    rot, pos = [], []
    for _ in range(400):
        R, p = pose_from_points(P, uv + rng.normal(0, sigma, uv.shape), cam.K, np.zeros(5))
        w, _ = cv2.Rodrigues(cam.R_world_cam.T @ R)
        rot.append(w.reshape(3))
        pos.append(p - cam.p_world_cam)
    rot_sd = np.degrees(np.std(rot, axis=0))
    pos_sd = 1e3 * np.std(pos, axis=0)
    np.testing.assert_allclose(rot_sd, unc.sigma_orientation_deg, rtol=0.15)
    np.testing.assert_allclose(pos_sd[:2], unc.sigma_position_mm[:2], rtol=0.15)
    assert abs(unc.weakest_axis_world[0]) > 0.99  # world x: the line joining the bases
    # Geometry: the tilt about that line shows only as foreshortening inside each marker, so
    # 0.05 px of corner noise already leaves more than the 0.1 deg target.
    assert unc.sigma_weakest_deg > 0.1
    # The rotation in the image plane is pinned by the 0.8 m baseline (~365 px): ~10x better.
    assert unc.sigma_orientation_deg[2] < 0.2 * unc.sigma_weakest_deg
    # Without noise argument, the residuals of an exact projection give ~zero.
    assert pose_uncertainty(P, uv, cam.K, cam.R_world_cam, cam.p_world_cam).sigma_px < 1e-6


# --------------------------------------------------------------------------- rendered
def _vision_check(args: list[str], tmp: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    assert main(["vision-check", "--no-blobs", "--json", "--out", str(tmp / "check"), *args]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
@pytest.mark.render
def test_vision_check_reports_truth_and_calibrated_errors(
    gl: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Default model source (auto) picks the committed calibration; the cost of calibration
    error is within the issue's 1.5x for every point, pooled and per point."""
    r = _vision_check(["--camera", "overhead", "--poses", "8"], tmp_path, capsys)
    setup = r["camera_setup"]["overhead"]
    assert setup["model_source"] == "auto" and setup["pipeline_model"] == "calibrated"
    assert setup["calibration_file"] == str(CALIBRATION_DIR / "pot_carry_overhead.yaml")
    cmp = r["model_comparison"]["overhead"]
    assert cmp["models"] == ["truth", "calibrated"]
    for point, e in cmp["points"].items():
        assert e["truth"]["n"] > 0 and e["calibrated"]["n"] == e["truth"]["n"], point
        assert e["ratio_mean"] <= 1.5, (point, e)
    for group in ("all_points", "end_effector"):
        assert cmp[group]["calibrated"]["mean"] <= 1.5 * cmp[group]["truth"]["mean"]
    # The pipeline's own table is the calibrated column.
    assert math.isclose(r["points"]["left/ee"]["per_camera"]["overhead"]["error_mm_mean"],
                        cmp["points"]["left/ee"]["calibrated"]["mean"])


@pytest.mark.slow
@pytest.mark.render
def test_distortion_travels_with_the_camera_config(
    gl: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """Frames rendered through k1 = -0.2 and measured with the true lens stay within the vision
    budget (had the frames not been distorted, or the pipeline not undone the lens, a marker at
    the image edge would be off by ~10 px, tens of mm). The committed calibration describes an
    ideal lens: it is flagged, and its errors show what a wrong lens model costs."""
    path = tmp_path / "v.toml"
    path.write_text('poses = 6\n[[cameras]]\nname = "overhead"\nmodel = "truth"\n'
                    "distortion = [-0.2, 0.05, 0, 0, 0]\n")
    with caplog.at_level(logging.WARNING):
        r = _vision_check(["--config", str(path)], tmp_path, capsys)
    assert "describes another lens" in caplog.text
    setup = r["camera_setup"]["overhead"]
    assert setup["distortion"] == list(BARREL) and setup["pipeline_model"] == "truth"
    ee = r["model_comparison"]["overhead"]["end_effector"]
    assert ee["truth"]["n"] >= 12
    assert ee["truth"]["mean"] <= EE_MEAN_MM and ee["truth"]["max"] <= EE_MAX_MM
    assert ee["calibrated"]["mean"] > 10 * ee["truth"]["mean"]


@pytest.fixture(scope="module")
def extrinsics(gl: str) -> dict[str, dict[str, Any]]:
    from visionsync.calibrate.driver import CalibrateConfig, run_calibration

    out = {}
    for label, dist in (("ideal", (0.0,) * 5), ("barrel", BARREL)):
        cfg = CalibrateConfig("pot_carry", "overhead", views=30, dist=dist, write=False,
                              check_poses=0)
        out[label] = run_calibration(cfg, progress=False).report["extrinsics"]
    return out


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.parametrize("lens", ["ideal", "barrel"])
def test_camera_pose_from_base_and_arm_markers(extrinsics: dict[str, Any], lens: str) -> None:
    """Targets: camera position within 2 mm and orientation within 0.1 deg.

    * Base + arm markers at the four known start-up configurations: within the targets with a
      margin (measured 0.40 mm / 0.015 deg ideal, 0.55 mm / 0.027 deg barrel).
    * Base markers alone: two 0.07 m squares 0.8 m apart, 1.3 m below the camera. The rotation
      about the line joining them is seen only through the foreshortening inside each 31 px
      marker, so the edge-refined corners' ~0.05 px error leaves a 1-sigma of ~0.17 deg about
      that axis (more than the target; see the Monte-Carlo test above). Measured: 1.79 mm /
      0.095 deg ideal, 1.98 mm / 0.097 deg barrel (before this route rectified the frames and
      refined the corners: 9.5 mm / 0.41 deg and 78 mm / 3.5 deg). Pinned: within 2.5 mm and
      0.12 deg, inside 2 sigma of its own covariance at that corner noise, and with the weak
      axis named.
    """
    arm, base = extrinsics[lens]["arm_markers"], extrinsics[lens]["base_markers"]
    assert arm["points"] >= 48  # 4 corners x (2 bases + >= 10 arm markers in view)
    assert arm["camera_position_error_mm"] <= 1.0
    assert arm["camera_orientation_error_deg"] <= 0.05
    assert arm["uncertainty_at_corner_sigma"]["sigma_weakest_rotation_deg"] < 0.03

    assert base["points"] == 8 and base["frames"] == 5 and base["frames_per_marker"] == [5, 5]
    assert base["corner_scatter_px"] < 0.01  # static bases, deterministic renderer
    assert base["camera_position_error_mm"] <= 2.5
    assert base["camera_orientation_error_deg"] <= 0.12
    u = base["uncertainty_at_corner_sigma"]
    assert abs(u["weakest_rotation_axis_world"][0]) > 0.99
    assert u["sigma_weakest_rotation_deg"] > 0.1  # the two bases cannot promise 0.1 deg
    assert base["camera_orientation_error_deg"] <= 2 * u["sigma_weakest_rotation_deg"]
    assert base["camera_position_error_mm"] <= 2 * u["sigma_position_mm_norm"]
