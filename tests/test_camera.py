"""Camera model: projection against MuJoCo's own camprojection sensor, rays, conventions."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from visionsync.errors import ConfigError
from visionsync.geometry.camera import CameraModel

SCENE = "scenes/pot_carry.xml"


def _model_with_probes(
    width: int, height: int, points: np.ndarray, camera: str, sensorsize: bool = False
) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The pot scene with one camprojection sensor per world point (camera resolution W x H)."""
    spec = mujoco.MjSpec.from_file(SCENE)
    cam = spec.camera(camera)
    cam.resolution = [width, height]
    if sensorsize:
        cam.sensor_size = [0.0064, 0.0048]
        cam.focal_length = [0.005, 0.0052]  # non-square pixels on purpose
    for i, p in enumerate(points):
        spec.worldbody.add_site(name=f"probe{i}", pos=p.tolist(), group=4)
        spec.add_sensor(
            name=f"proj{i}", type=mujoco.mjtSensor.mjSENS_CAMPROJECTION,
            objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"probe{i}",
            reftype=mujoco.mjtObj.mjOBJ_CAMERA, refname=camera,
        )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _random_points(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-0.4, 0.9, n),
                            rng.uniform(-0.1, 0.3, n)])


@pytest.mark.parametrize("camera", ["overhead", "oblique"])
@pytest.mark.parametrize("size", [(640, 480), (320, 240), (1280, 720)])
def test_projection_matches_camprojection(camera: str, size: tuple[int, int]) -> None:
    """project() + 0.5 px equals camprojection (pixel-edge convention) to float round-off."""
    rng = np.random.default_rng(3)
    points = _random_points(rng, 40)
    model, data = _model_with_probes(*size, points, camera)
    cam = CameraModel.from_mujoco(model, data, camera, *size)
    expected = data.sensordata.reshape(-1, 2)
    uv = cam.project(points)
    # Budget: 1e-6 px, i.e. double round-off on ~1e3 px values; the target is << 0.1 px.
    np.testing.assert_allclose(uv + 0.5, expected, atol=1e-6)


def test_projection_with_sensorsize_matches_camprojection() -> None:
    rng = np.random.default_rng(4)
    points = _random_points(rng, 20)
    model, data = _model_with_probes(640, 480, points, "overhead", sensorsize=True)
    cam = CameraModel.from_mujoco(model, data, "overhead", 640, 480)
    assert cam.K[0, 0] != pytest.approx(cam.K[1, 1])
    np.testing.assert_allclose(cam.project(points) + 0.5, data.sensordata.reshape(-1, 2), atol=1e-6)


def test_rays_invert_projection_and_plane_intersection() -> None:
    rng = np.random.default_rng(5)
    model = mujoco.MjModel.from_xml_path(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = CameraModel.from_mujoco(model, data, "oblique", 640, 480)
    points = _random_points(rng, 30)
    points[:, 2] = 0.03
    uv = cam.project(points)
    rays = cam.pixel_rays(uv)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    back = cam.intersect_plane(uv, [0, 0, 0.03], [0, 0, 1])
    np.testing.assert_allclose(back, points, atol=1e-9)


def test_rvec_tvec_agrees_with_opencv_projection() -> None:
    import cv2

    rng = np.random.default_rng(6)
    model = mujoco.MjModel.from_xml_path(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = CameraModel.from_mujoco(model, data, "oblique", 640, 480)
    points = _random_points(rng, 25)
    rvec, tvec = cam.rvec_tvec()
    uv_cv, _ = cv2.projectPoints(points, rvec, tvec, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(points), uv_cv.reshape(-1, 2), atol=1e-9)


def test_opencv_frame_looks_forward() -> None:
    """The optical axis (+z of the OpenCV frame) points from the camera towards the table."""
    model = mujoco.MjModel.from_xml_path(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = CameraModel.from_mujoco(model, data, "overhead", 640, 480)
    np.testing.assert_allclose(cam.R_world_cam[:, 2], [0, 0, -1], atol=1e-12)
    centre = cam.intersect_plane([[319.5, 239.5]], [0, 0, 0], [0, 0, 1])[0]
    np.testing.assert_allclose(centre[:2], cam.p_world_cam[:2], atol=1e-12)


def test_unknown_camera_lists_available() -> None:
    model = mujoco.MjModel.from_xml_path(SCENE)
    data = mujoco.MjData(model)
    with pytest.raises(ConfigError, match="available cameras: overhead, oblique"):
        CameraModel.from_mujoco(model, data, "nope", 640, 480)


def test_arrays_are_read_only() -> None:
    model = mujoco.MjModel.from_xml_path(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = CameraModel.from_mujoco(model, data, "overhead", 640, 480)
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0
