"""Headless rendering: backend choice, renderer contract, errors that name the fix."""

from __future__ import annotations

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from visionsync.errors import ConfigError, RenderError
from visionsync.rendering.render import (
    CameraRenderer,
    RenderSettings,
    ensure_gl_backend,
    gl_info,
    point_spread,
)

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
    with pytest.raises(ConfigError, match=r"multisample must be >= 0 samples per pixel, got -1"):
        RenderSettings(multisample=-1)
    with pytest.raises(ConfigError, match=r"blur must be a PSF 1-sigma >= 0 \[px\], got nan"):
        RenderSettings(blur=float("nan"))


def test_point_spread_is_a_gaussian_psf() -> None:
    # The PSF is the Gaussian of 1-sigma s sampled at the pixel offsets k (|k| <= 3 s) and
    # normalized: a step edge comes out as 255 times its cumulative sum, to the uint8 rounding
    # (0.5); the sampled kernel's own 1-sigma is within 8 % of s.
    img = np.zeros((21, 40, 3), np.uint8)
    img[:, 20:] = 255
    for sigma in (0.5, 1.0):
        out = point_spread(img.copy(), sigma)
        k = np.arange(-int(np.ceil(3 * sigma)), int(np.ceil(3 * sigma)) + 1)
        g = np.exp(-0.5 * (k / sigma) ** 2)
        g /= g.sum()
        assert abs(np.sqrt(g @ k**2) / sigma - 1.0) < 0.08
        expected = 255.0 * np.array([g[k <= x - 20].sum() for x in range(40)])
        assert np.abs(out[10, :, 1].astype(float) - expected).max() <= 0.51
        assert (out[:, :, 0] == out[:, :, 2]).all()  # every channel alike
    assert point_spread(img, 0.0) is img and (img[:, 19] == 0).all()  # sigma 0: untouched


@pytest.mark.render
def test_multisample_is_the_renderers_own(model_data) -> None:
    # MuJoCo makes the offscreen buffer with the context: 0 samples render hard edges (only the
    # two colours each side of an edge), the scene's 4 blend them; the model keeps its own value.
    model, data = model_data
    scene = int(model.vis.quality.offsamples)
    frames = {}
    for samples in (0, None):
        with CameraRenderer(model, "overhead", RenderSettings(320, 240, multisample=samples)) as r:
            frames[samples] = r.render(data).copy()
        assert model.vis.quality.offsamples == scene
    assert scene == 4
    differ = np.any(frames[0] != frames[None], axis=-1)
    assert 0.001 < differ.mean() < 0.1  # edges only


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
