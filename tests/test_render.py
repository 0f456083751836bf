"""Headless rendering: backend choice, renderer contract, errors that name the fix."""

from __future__ import annotations

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from visionsync.errors import ConfigError, RenderError
from visionsync.rendering.render import CameraRenderer, RenderSettings, ensure_gl_backend, gl_info

SCENE = "scenes/pot_carry.xml"


@pytest.fixture(scope="module")
def model_data() -> tuple[mujoco.MjModel, mujoco.MjData]:
    try:
        ensure_gl_backend()
    except RenderError as exc:
        pytest.skip(f"no OpenGL backend on this machine: {exc}")
    model = mujoco.MjModel.from_xml_path(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.mark.render
def test_render_shape_rows_top_first_and_gl_logged(model_data) -> None:
    model, data = model_data
    with CameraRenderer(model, "overhead", RenderSettings(320, 240)) as r:
        img = r.render(data)
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8
        # The arms' bases sit at y = 0, below the image centre (y = 0.25 m) of an overhead
        # camera whose image "up" is world +y: their dark plates must be in the lower half.
        from visionsync.geometry.camera import CameraModel

        cam = CameraModel.from_mujoco(model, data, "overhead", 320, 240)
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "aruco/left/base")
        u, v = cam.project(data.site_xpos[sid][None])[0]
        assert v > 120
        # The marker centre (white or black cells) differs from the plain table around it.
        patch = img[int(v) - 6:int(v) + 7, int(u) - 6:int(u) + 7].astype(int)
        assert patch.min() < 60
    info = gl_info()
    assert info["backend"] in ("egl", "osmesa", "glfw") and info["gl_renderer"]


@pytest.mark.render
def test_renderer_is_reused_across_frames(model_data) -> None:
    model, data = model_data
    r = CameraRenderer(model, "overhead", RenderSettings(160, 120))
    try:
        a = r.render(data).copy()
        data.qpos[0] += 0.5
        mujoco.mj_forward(model, data)
        b = r.render(data).copy()
        assert np.any(a != b)
        data.qpos[0] -= 0.5
        mujoco.mj_forward(model, data)
        np.testing.assert_array_equal(r.render(data), a)  # deterministic, same context
    finally:
        r.close()
    with pytest.raises(RenderError, match="closed"):
        r.render(data)


@pytest.mark.render
def test_segmentation_sees_marker_plates(model_data) -> None:
    model, data = model_data
    with CameraRenderer(model, "overhead", RenderSettings(320, 240)) as r:
        seg = r.segmentation(data)
    assert seg.shape == (240, 320)
    plate = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "aruco/left/ee")
    blob = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "blob/left/ee")
    assert (seg == plate).sum() > 50
    assert (seg == blob).sum() == 0  # blob group hidden in the ArUco render


@pytest.mark.render
def test_resolution_above_buffer_names_attribute(model_data) -> None:
    model, _ = model_data
    with pytest.raises(RenderError, match=r"offwidth=\"2000\""):
        CameraRenderer(model, "overhead", RenderSettings(2000, 480))


def test_unknown_camera_lists_available() -> None:
    model = mujoco.MjModel.from_xml_path(SCENE)
    with pytest.raises(ConfigError, match="available cameras: overhead, oblique"):
        CameraRenderer(model, "top", RenderSettings(64, 48))


def test_bad_render_settings() -> None:
    with pytest.raises(ConfigError, match="positive"):
        RenderSettings(0, 10)
    with pytest.raises(ConfigError, match="geom groups"):
        RenderSettings(geom_groups=(7,))


@pytest.mark.slow
def test_no_backend_error_names_both_and_packages() -> None:
    """With EGL made to fail (a device id that does not exist) and no OSMesa, one clear error."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["MUJOCO_EGL_DEVICE_ID"] = "99"
    code = "from visionsync.rendering.render import ensure_gl_backend; print(ensure_gl_backend())"
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=120)
    if proc.returncode == 0:
        pytest.skip(f"a backend still works here ({proc.stdout.strip()}): nothing to provoke")
    err = proc.stderr
    assert "tried EGL and OSMesa" in err
    assert "libegl1 libgl1-mesa-dri" in err and "libosmesa6" in err


def test_invalid_mujoco_gl_value() -> None:
    env = dict(os.environ, MUJOCO_GL="vulkan")
    code = ("import os; os.environ['MUJOCO_GL']='vulkan'\n"
            "from visionsync.rendering import render\n"
            "render._state.clear()\n"
            "try:\n    render.ensure_gl_backend()\nexcept Exception as e:\n    print(type(e).__name__, e)")
    # mujoco itself rejects unknown values at import; either way the message names the value.
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=120)
    assert "vulkan" in proc.stdout + proc.stderr
