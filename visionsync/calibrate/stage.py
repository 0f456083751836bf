"""The calibration stage: a scene with a ChArUco board (and a survey board) added as mocap
bodies, and the camera that renders them through its lens.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from visionsync.calibrate.settings import CalibrateConfig
from visionsync.calibration.board_views import BoardPose
from visionsync.calibration.charuco import CharucoSpec, CharucoTarget, add_board_body
from visionsync.errors import CalibrationError, SceneError
from visionsync.geometry.camera import CameraModel, camera_id
from visionsync.rendering.distorting import DistortingRenderer
from visionsync.rendering.render import RenderSettings
from visionsync.sim.scene import resolve_scene_path

__all__ = ["CalibrationStage", "build_board_scene", "survey_board", "BOARD_NAME", "SURVEY_NAME"]

BOARD_NAME = "calib_board"
SURVEY_NAME = "survey_board"


def build_board_scene(
    scene: str | Path, target: CharucoTarget, survey: CharucoTarget | None = None
) -> mujoco.MjModel:
    """The scene compiled with the calibration board added as mocap body ``calib_board`` (and
    the survey board as ``survey_board``)."""
    path = resolve_scene_path(scene)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        add_board_body(spec, target, name=BOARD_NAME)
        if survey is not None:
            add_board_body(spec, survey, name=SURVEY_NAME)
        return spec.compile()
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
        raise SceneError(f"scene {str(path)!r} with the calibration board does not compile: {first}") from exc


class CalibrationStage:
    """The scene, the board body and the distorted camera, wired for calibration."""

    def __init__(self, cfg: CalibrateConfig, target: CharucoTarget) -> None:
        plain = build_board_scene(cfg.scene, target)
        camera_id(plain, cfg.camera)  # ConfigError for an unknown camera, before any rendering
        d0 = mujoco.MjData(plain)
        mujoco.mj_kinematics(plain, d0)
        mujoco.mj_camlight(plain, d0)
        nominal = CameraModel.from_mujoco(plain, d0, cfg.camera, cfg.width, cfg.height)
        survey_spec, self.survey_pose = survey_board(plain, d0, nominal)
        self.survey = CharucoTarget(survey_spec)
        self.model = build_board_scene(cfg.scene, target, self.survey)
        self.data = mujoco.MjData(self.model)
        self.mocaps = {
            name: int(self.model.body_mocapid[
                mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)])
            for name in (BOARD_NAME, SURVEY_NAME)
        }
        self.park()
        self.renderer = DistortingRenderer(
            self.model, cfg.camera, cfg.dist, RenderSettings(width=cfg.width, height=cfg.height,
                                                             multisample=cfg.multisample, blur=cfg.blur)
        )
        self.truth = self.renderer.true_camera(self.model, self.data)

    def park(self) -> None:
        """Move the boards far out of every camera's view."""
        for k, mocap in enumerate(self.mocaps.values()):
            self.data.mocap_pos[mocap] = [10.0 * k, 0.0, -100.0]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def show(self, pose: BoardPose, board: str = BOARD_NAME) -> np.ndarray:
        """Render with ``board`` at ``pose`` (the other board parked)."""
        self.park()
        mocap = self.mocaps[board]
        self.data.mocap_pos[mocap] = pose.p_world_board
        self.data.mocap_quat[mocap] = pose.quat_wxyz()
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self.renderer.render(self.data)

    def close(self) -> None:
        self.renderer.close()


#: Height of the survey board above the task plane [m] (clear of the arms and their markers).
SURVEY_HEIGHT = 0.07


def survey_board(model: mujoco.MjModel, data: mujoco.MjData, camera: CameraModel
                 ) -> tuple[CharucoSpec, BoardPose]:
    """A large board laid over the working plane at a known pose (the board route's extrinsics).

    The board lies :data:`SURVEY_HEIGHT` above the plane of the scene's ``task`` site (the plane
    the tracked markers move in), centred where the optical axis meets that plane, its x axis
    along the image x axis, printed face towards the camera; 8 x 6 squares spanning 70 % of the
    image width. Estimating the pose at the working plane makes the residual focal-length error
    cancel in the plane intersections the vision pipeline does there.
    """
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "task")
    if site < 0:
        raise SceneError("the board route needs the scene's 'task' site (the working plane)")
    n = data.site_xmat[site].reshape(3, 3)[:, 2].copy()
    if n @ (camera.p_world_cam - data.site_xpos[site]) < 0:
        n = -n  # towards the camera
    origin = data.site_xpos[site] + SURVEY_HEIGHT * n
    axis = camera.R_world_cam[:, 2]
    denom = float(axis @ n)
    if abs(denom) < 0.2:
        raise CalibrationError(f"camera {camera.name!r} views the working plane too obliquely "
                               "for the board route")
    centre = camera.p_world_cam + float((origin - camera.p_world_cam) @ n) / denom * axis
    distance = float(np.linalg.norm(centre - camera.p_world_cam))
    square = 0.7 * camera.width * distance / camera.K[0, 0] / 8
    spec = CharucoSpec(squares_x=8, squares_y=6, square_length=round(square, 4),
                       marker_length=round(0.75 * square, 4), dictionary="DICT_5X5_100")
    x = camera.R_world_cam[:, 0] - (camera.R_world_cam[:, 0] @ n) * n
    x /= np.linalg.norm(x)
    z = -n
    R = np.column_stack([x, np.cross(z, x), z])
    half = np.array([4 * spec.square_length, 3 * spec.square_length, 0.0])
    return spec, BoardPose(R_world_board=R, p_world_board=centre - R @ half)
