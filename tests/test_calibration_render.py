"""Calibration on rendered ChArUco views against MuJoCo's ground truth (targets of issue 4).

Full-size runs (640x480, 30 views) take a few seconds each on a 2-core CPU, so the targets are
tested at the size they are stated for.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from visionsync.cli import main
from visionsync.errors import CalibrationError

BARREL = (-0.2, 0.05, 0.0, 0.0, 0.0)


def _run(dist: tuple[float, ...], tmp: Path, check_poses: int = 0) -> Any:
    from visionsync.calibrate.driver import CalibrateConfig, run_calibration

    cfg = CalibrateConfig("pot_carry", "overhead", views=30, dist=dist, out=tmp / "c.yaml",
                          check_poses=check_poses, figure=False)
    return run_calibration(cfg, progress=False)


def _assert_targets(report: dict[str, Any], rms_px: float) -> None:
    e = report["errors"]
    assert report["rms_px"] <= rms_px
    assert abs(e["fx_pct"]) <= 0.2 and abs(e["fy_pct"]) <= 0.2
    assert abs(e["cx_px"]) <= 0.5 and abs(e["cy_px"]) <= 0.5
    board = report["extrinsics"]["board"]
    assert board["camera_position_error_mm"] <= 2.0
    assert board["camera_orientation_error_deg"] <= 0.1


@pytest.mark.slow
@pytest.mark.render
def test_calibration_without_distortion_meets_targets(gl: str, tmp_path: Path) -> None:
    run = _run((0.0,) * 5, tmp_path)
    _assert_targets(run.report, rms_px=0.1)
    # An ideal pinhole: every estimated coefficient stays near zero; radial terms move a pixel
    # at the image corner (r^2 ~ 0.5) by fx * k r^3 ~ 200 k px.
    assert np.max(np.abs(run.report["estimated"]["dist"][:2])) < 5e-3
    assert run.report["views_used"] == 30


@pytest.mark.slow
@pytest.mark.render
def test_calibration_recovers_barrel_distortion(gl: str, tmp_path: Path) -> None:
    run = _run(BARREL, tmp_path, check_poses=20)
    r = run.report
    _assert_targets(r, rms_px=0.12)
    # k1 to 2 %; k2 and k3 trade off against each other, so compare the radial profile: the
    # estimated model moves no image point by more than 0.3 px from where the truth puts it.
    assert abs(r["errors"]["dist"][0]) < 0.004
    from visionsync.geometry.lens import LensDistortion

    fx = r["truth"]["fx"]
    u, v = np.meshgrid(np.linspace(0, 639, 17), np.linspace(0, 479, 13))
    xn = (np.column_stack([u.ravel(), v.ravel()]) - [319.5, 239.5]) / fx
    d_est = LensDistortion(np.array(r["estimated"]["dist"])).distort(xn)
    d_true = LensDistortion(np.array(BARREL)).distort(xn)
    assert np.max(np.linalg.norm(d_est - d_true, axis=1)) * fx < 0.3
    # What calibration error costs: end-effector world error within 1.5x of the true model's.
    ee = r["world_error_mm"]["end_effector"]
    assert ee["calibrated"]["n"] == ee["truth"]["n"] > 0
    assert ee["calibrated"]["mean"] <= 1.5 * ee["truth"]["mean"]


@pytest.mark.slow
@pytest.mark.render
def test_undistorting_rendered_corners_with_the_true_lens(gl: str) -> None:
    """Corners detected in a distorted frame, undistorted with the true coefficients, land where
    the same corners fall in the ideal frame: no systematic shift (mean offset <= 0.05 px)."""
    from visionsync.calibrate.stage import BOARD_NAME, build_board_scene
    from visionsync.calibration.board_views import plan_views
    from visionsync.calibration.charuco import CharucoTarget
    from visionsync.rendering.distorting import DistortingRenderer
    from visionsync.rendering.render import RenderSettings

    target = CharucoTarget()
    model = build_board_scene("pot_carry", target)
    data = mujoco.MjData(model)
    mocap = model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BOARD_NAME)]
    settings = RenderSettings(640, 480)
    with DistortingRenderer(model, "overhead", BARREL, settings) as bent, \
            DistortingRenderer(model, "overhead", (0.0,) * 5, settings) as ideal:
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        cam = bent.true_camera(model, data)
        offsets = []
        for pose in plan_views(cam, target.spec, 6, np.random.default_rng(5)):
            data.mocap_pos[mocap] = pose.p_world_board
            data.mocap_quat[mocap] = pose.quat_wxyz()
            mujoco.mj_kinematics(model, data)
            a, b = target.detect(bent.render(data)), target.detect(ideal.render(data))
            common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
            und = bent.lens.undistort((a.pixels[ia] - cam.K[:2, 2]) / np.diag(cam.K)[:2])
            offsets.append(und * np.diag(cam.K)[:2] + cam.K[:2, 2] - b.pixels[ib])
    off = np.vstack(offsets)
    assert off.shape[0] > 200
    assert np.linalg.norm(off.mean(axis=0)) <= 0.05
    assert np.sqrt(np.mean(np.sum(off**2, axis=1))) <= 0.15


@pytest.mark.slow
@pytest.mark.render
def test_cli_json_report_and_file(gl: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                  ) -> None:
    out = tmp_path / "cal.yaml"
    rc = main(["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--views", "30",
               "--out", str(out), "--json", "--quiet", "--check-poses", "0"])
    assert rc == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("fx", "fy", "cx", "cy", "dist"):
        assert key in r["estimated"] and key in r["truth"]
    assert set(r["camera_position_error_mm"]) >= {"board", "base_markers"}
    assert set(r["camera_orientation_error_deg"]) >= {"board", "base_markers"}
    assert r["file"] == str(out) and out.is_file()
    assert (tmp_path / "cal_coverage.png").is_file()
    from visionsync.calibration.files import read_calibration

    back = read_calibration(out)
    assert back.camera.K[0, 0] == r["estimated"]["fx"]
    assert back.meta["views_used"] == r["views_used"]


@pytest.mark.slow
@pytest.mark.render
def test_cli_errors_are_one_line(gl: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--max-tilt", "0",
               "--no-write", "--quiet", "--check-poses", "0"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2
    assert "degenerate views" in err and "focal length is unobservable" in err
    rc = main(["calibrate", "--scene", "pot_carry", "--camera", "nope", "--no-write"])
    assert rc == 2
    assert "available cameras: overhead" in capsys.readouterr().err


@pytest.mark.render
def test_board_never_visible_from_the_camera(gl: str) -> None:
    """Views planned for one camera, seen by another that looks elsewhere: a clear error."""
    from visionsync.calibrate.driver import CalibrateConfig
    from visionsync.calibrate.stage import CalibrationStage
    from visionsync.calibration.board_views import BoardPose, plan_views
    from visionsync.calibration.charuco import CharucoTarget
    from visionsync.calibration.intrinsics import calibrate_intrinsics

    cfg = CalibrateConfig("pot_carry", "overhead")
    target = CharucoTarget(cfg.board)
    stage = CalibrationStage(cfg, target)
    try:
        behind = stage.truth
        lift = np.array([0.0, 0.0, behind.p_world_cam[2] + 0.5])  # above the downward camera
        poses = [BoardPose(p.R_world_board, p.p_world_board + lift)
                 for p in plan_views(behind, cfg.board, 8, np.random.default_rng(0))]
        dets = [target.detect(stage.show(p)) for p in poses]
    finally:
        stage.close()
    with pytest.raises(CalibrationError, match="never visible.*8 views"):
        calibrate_intrinsics(dets, (cfg.width, cfg.height))
