"""Headless offscreen rendering of MuJoCo cameras.

Backend
-------
MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported.
:func:`ensure_gl_backend` makes that choice explicit: it keeps a ``MUJOCO_GL`` the user set, and
otherwise probes EGL, then OSMesa, each in a short child process (a failed EGL import would leave
PyOpenGL bound to the wrong platform in this one), exports the first that renders, and re-selects
MuJoCo's context class if ``mujoco`` was imported before the choice. When none works it raises one
:class:`~visionsync.errors.RenderError` that names both, says what each attempt reported, and
which Debian packages provide them. The ``GL_RENDERER`` string of the first context is logged, so
a software rasteriser (Mesa llvmpipe) never poses as a GPU.

Never create a renderer in a process that will later fork workers (the child hangs); create
renderers inside each worker instead.
"""

from __future__ import annotations

import importlib
import logging
import math
import os
import subprocess
import sys
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TypeVar

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.environment import HEADLESS_BACKENDS, installed_gl_backends, rejected_mujoco_gl
from visionsync.errors import ConfigError, RenderError

__all__ = [
    "BACKENDS",
    "DEBIAN_PACKAGES",
    "RenderSettings",
    "FrameRenderer",
    "CameraRenderer",
    "ensure_gl_backend",
    "check_offscreen_size",
    "gl_info",
    "point_spread",
]

log = logging.getLogger(__name__)

#: Headless backends tried in order when ``MUJOCO_GL`` is not set.
BACKENDS = ("egl", "osmesa")
#: Debian packages that provide each backend.
DEBIAN_PACKAGES = {"egl": "libegl1 libgl1-mesa-dri", "osmesa": "libosmesa6"}
_VALID_ENV = HEADLESS_BACKENDS
_SOFTWARE = ("llvmpipe", "softpipe", "swrast", "software")

_PROBE = """
import mujoco
from OpenGL import GL
m = mujoco.MjModel.from_xml_string("<mujoco/>")
r = mujoco.Renderer(m, 8, 8)
r.render()
print("GL_RENDERER=" + GL.glGetString(GL.GL_RENDERER).decode())
r.close()
"""

_state: dict[str, str] = {}


def _probe(backend: str, timeout: float = 60.0) -> tuple[bool, str]:
    """Try ``backend`` in a child process; returns (works, GL renderer string or error line)."""
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return False, f"no answer within {timeout:.0f} s"
    for line in proc.stdout.splitlines():
        if line.startswith("GL_RENDERER="):
            return True, line.split("=", 1)[1]
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    return False, lines[-1] if lines else f"exit status {proc.returncode}"


def _select_mujoco_context(backend: str) -> None:
    """Make MuJoCo's renderer use ``backend`` even if ``mujoco`` was imported before the choice."""
    from mujoco.rendering.classic import gl_context

    if getattr(gl_context, "_MUJOCO_GL", None) == backend:
        return
    platform = os.environ.get("PYOPENGL_PLATFORM")
    if "OpenGL" in sys.modules and platform and platform != backend:
        raise RenderError(
            f"PyOpenGL is already bound to platform {platform!r}; cannot switch to {backend!r}. "
            f"Set MUJOCO_GL={backend} before starting Python"
        )
    importlib.reload(gl_context)


def ensure_gl_backend() -> str:
    """Choose the offscreen OpenGL backend (once per process) and return its name.

    Keeps ``MUJOCO_GL`` when set; otherwise probes :data:`BACKENDS` in order and exports the first
    that renders as ``MUJOCO_GL`` (child processes inherit it).

    Raises:
        RenderError: ``MUJOCO_GL`` holds an unusable value, or no backend works (the message
            lists what was tried and the Debian packages to install).
    """
    if "backend" in _state:
        return _state["backend"]
    rejected = rejected_mujoco_gl()
    if rejected is not None:
        raise RenderError(f"MUJOCO_GL={rejected!r} is not a valid value; {_valid_backends_text()}")
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    if env:
        if env not in _VALID_ENV:
            raise RenderError(f"MUJOCO_GL={env!r} is not a headless backend; {_valid_backends_text()}")
        backend = env
        log.debug("GL backend %s from MUJOCO_GL", backend)
    else:
        tried = []
        for candidate in BACKENDS:
            ok, info = _probe(candidate)
            if ok:
                backend = candidate
                _state["probe_renderer"] = info
                break
            tried.append(f"{candidate} ({info})")
        else:
            raise RenderError(
                "no OpenGL backend can render offscreen: tried EGL and OSMesa: "
                + "; ".join(tried)
                + f". Install EGL (Debian: {DEBIAN_PACKAGES['egl']}) or OSMesa "
                f"(Debian: {DEBIAN_PACKAGES['osmesa']}), or set MUJOCO_GL"
            )
        os.environ["MUJOCO_GL"] = backend
    _select_mujoco_context(backend)
    _state["backend"] = backend
    return backend


def _valid_backends_text() -> str:
    found = installed_gl_backends()
    have = [f"{b} ({lib})" for b, lib in found.items() if lib]
    missing = [b for b, lib in found.items() if not lib]
    return (f"use one of {', '.join(_VALID_ENV)}, or unset it to try egl, then osmesa; installed "
            f"here: {', '.join(have) or 'none'}" + (f"; not found: {', '.join(missing)}" if missing else ""))


def check_offscreen_size(model: mujoco.MjModel, width: int, height: int) -> None:
    """RenderError unless ``width`` x ``height`` fits the scene's offscreen buffer (and is >= 1)."""
    off_w, off_h = model.vis.global_.offwidth, model.vis.global_.offheight
    if width < 1 or height < 1:
        raise RenderError(f"resolution {width}x{height} must be at least 1x1")
    if width > off_w or height > off_h:
        raise RenderError(
            f"resolution {width}x{height} exceeds the scene's offscreen buffer "
            f"{off_w}x{off_h}; raise <visual><global offwidth=\"{max(width, off_w)}\" "
            f"offheight=\"{max(height, off_h)}\"/> in the scene XML"
        )


def gl_info() -> dict[str, str]:
    """The chosen backend and the ``GL_RENDERER`` string (empty before the first renderer)."""
    return {"backend": _state.get("backend", ""), "gl_renderer": _state.get("gl_renderer", "")}


def _log_gl_renderer() -> None:
    if "gl_renderer" in _state:
        return
    try:
        from OpenGL import GL

        name = GL.glGetString(GL.GL_RENDERER).decode()
    except Exception as exc:  # noqa: BLE001 - informative only; rendering already works
        name = f"unknown ({type(exc).__name__})"
    _state["gl_renderer"] = name
    kind = "software" if any(s in name.lower() for s in _SOFTWARE) else "hardware"
    log.info("OpenGL backend %s, GL_RENDERER %r (%s renderer)", _state["backend"], name, kind)


@dataclass(frozen=True)
class RenderSettings:
    """How one camera renders.

    Attributes:
        width: image width [px].
        height: image height [px].
        shadows: render shadow maps (about 3x the cost on a CPU rasteriser).
        headlight: keep MuJoCo's camera headlight.
        light_scale: multiplier on every light's diffuse and specular term.
        geom_groups: geom groups drawn (MuJoCo's default is 0, 1, 2).
        multisample: samples per pixel of the offscreen buffer (None: the scene's
            ``<quality offsamples>``, MuJoCo's default 4; 0: none).
        blur: 1-sigma of a Gaussian point-spread function applied to every RGB frame [px] (0: none;
            segmentation renders are never blurred).
    """

    width: int = 640
    height: int = 480
    shadows: bool = False
    headlight: bool = True
    light_scale: float = 1.0
    geom_groups: tuple[int, ...] = (0, 1, 2)
    multisample: int | None = None
    blur: float = 0.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"render size must be positive, got {self.width}x{self.height}")
        if self.multisample is not None and self.multisample < 0:
            raise ConfigError(f"multisample must be >= 0 samples per pixel, got {self.multisample}")
        if not (math.isfinite(self.blur) and self.blur >= 0):
            raise ConfigError(f"blur must be a PSF 1-sigma >= 0 [px], got {self.blur!r}")
        if not self.light_scale >= 0:
            raise ConfigError(f"light_scale must be >= 0, got {self.light_scale}")
        bad = [g for g in self.geom_groups if not 0 <= g < mujoco.mjNGROUP]
        if bad:
            raise ConfigError(f"geom groups must be in 0..{mujoco.mjNGROUP - 1}, got {bad}")


def point_spread(image: NDArray[np.uint8], sigma: float) -> NDArray[np.uint8]:
    """``image`` through a Gaussian point-spread function of 1-sigma ``sigma`` [px], in place
    (kernel out to 3 sigma, borders reflected); unchanged for ``sigma`` 0."""
    if sigma <= 0.0:
        return image
    k = 2 * math.ceil(3.0 * sigma) + 1
    cv2.GaussianBlur(image, (k, k), sigma, dst=image, borderType=cv2.BORDER_REFLECT_101)
    return image


_R = TypeVar("_R", bound="FrameRenderer")


class FrameRenderer(ABC):
    """A camera that renders frames of ``settings``' size: what the renderers share.

    Subclasses set :attr:`settings` and :attr:`camera` and implement :meth:`render`,
    :meth:`segmentation` and :meth:`close`; a renderer is a context manager that closes itself.
    """

    settings: RenderSettings
    camera: str

    @property
    def width(self) -> int:
        """Width of the frames :meth:`render` returns [px]."""
        return self.settings.width

    @property
    def height(self) -> int:
        """Height of the frames :meth:`render` returns [px]."""
        return self.settings.height

    @abstractmethod
    def render(self, data: mujoco.MjData) -> NDArray[np.uint8]:
        """RGB frame of the camera, shape (H, W, 3), uint8."""

    @abstractmethod
    def segmentation(self, data: mujoco.MjData) -> NDArray[np.int32]:
        """Geom id seen at each pixel, shape (H, W), int32; -1 where no geom is seen."""

    @abstractmethod
    def close(self) -> None:
        """Free the GL context; the renderer cannot be used afterwards."""

    def __enter__(self: _R) -> _R:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CameraRenderer(FrameRenderer):
    """One offscreen ``mujoco.Renderer`` for one camera, reused across frames.

    Args:
        model: the compiled scene.
        camera: camera name.
        settings: render settings; the size must fit ``<visual><global offwidth offheight>``.

    Raises:
        ConfigError: unknown camera (lists the available ones).
        RenderError: size above the offscreen buffer, or no GL backend.
    """

    def __init__(
        self, model: mujoco.MjModel, camera: str, settings: RenderSettings | None = None
    ) -> None:
        self.settings = settings or RenderSettings()
        self.model = model
        self.camera = camera
        from visionsync.geometry.camera import camera_id

        self.camera_id = camera_id(model, camera)
        s = self.settings
        check_offscreen_size(model, s.width, s.height)
        backend = ensure_gl_backend()
        quality = model.vis.quality
        scene_samples = int(quality.offsamples)
        if s.multisample is not None:  # the buffer is made with the context: set it for this one only
            quality.offsamples = s.multisample
        try:
            self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, height=s.height, width=s.width)
        except Exception as exc:
            raise RenderError(
                f"could not create an offscreen {backend!r} context ({type(exc).__name__}: {exc}); "
                f"EGL needs the Debian packages {DEBIAN_PACKAGES['egl']}, OSMesa needs "
                f"{DEBIAN_PACKAGES['osmesa']}"
            ) from exc
        finally:
            quality.offsamples = scene_samples
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = 0
        for g in s.geom_groups:
            self._option.geomgroup[g] = 1
        self._mjv_camera = mujoco.MjvCamera()
        self._mjv_camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._mjv_camera.fixedcamid = self.camera_id
        self._rgb = np.empty((s.height, s.width, 3), dtype=np.uint8)
        self._seg = np.empty((s.height, s.width, 2), dtype=np.int32)
        self._segmenting = False
        self._renderer.render(out=self._rgb)  # makes the context current once
        _log_gl_renderer()

    def _open(self) -> mujoco.Renderer:
        """The live ``mujoco.Renderer``; RenderError once closed."""
        if self._renderer is None:
            raise RenderError(f"renderer of camera {self.camera!r} is closed")
        return self._renderer

    def _update(self, r: mujoco.Renderer, data: mujoco.MjData) -> None:
        r.update_scene(data, camera=self._mjv_camera, scene_option=self._option)
        scene = r.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.settings.shadows
        if not self.settings.headlight or self.settings.light_scale != 1.0:
            for i in range(scene.nlight):
                light = scene.lights[i]
                if light.headlight and not self.settings.headlight:
                    light.diffuse[:] = 0
                    light.ambient[:] = 0
                    light.specular[:] = 0
                else:
                    light.diffuse[:] = np.asarray(light.diffuse) * self.settings.light_scale
                    light.specular[:] = np.asarray(light.specular) * self.settings.light_scale

    def render(
        self, data: mujoco.MjData, out: NDArray[np.uint8] | None = None
    ) -> NDArray[np.uint8]:
        """RGB image of the camera, shape (H, W, 3), uint8, rows top first.

        The returned array is a buffer reused by the next call unless ``out`` is given.
        """
        r = self._open()
        if self._segmenting:
            r.disable_segmentation_rendering()
            self._segmenting = False
        self._update(r, data)
        buf = self._rgb if out is None else out
        return point_spread(r.render(out=buf), self.settings.blur)

    def segmentation(self, data: mujoco.MjData) -> NDArray[np.int32]:
        """Geom id seen at each pixel, shape (H, W), int32; -1 where no geom is seen."""
        r = self._open()
        if not self._segmenting:
            r.enable_segmentation_rendering()
            self._segmenting = True
        self._update(r, data)
        seg = r.render(out=self._seg)
        ids = seg[..., 0].copy()
        ids[seg[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1
        return ids

    def close(self) -> None:
        """Free the GL context; the renderer cannot be used afterwards."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
