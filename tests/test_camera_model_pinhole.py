"""The ``pinhole`` camera model: an uncalibrated camera that ignores its lens.

Measured here (fast sensing, ``pot_carry_vertical`` / ``side`` at start-up, lens k1 = -0.2,
k2 = 0.05, the lens's measured error model): through the true lens every seen point lies within
its measured error of its site (0.06-0.15 mm, the pot's marker 0.7 mm); with the lens ignored the
points are 0.5-13 mm off (the bases, near the image's edge, by ~13 mm).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from visionsync.calibration.error_model import find_error_model, setup_of
from visionsync.calibration.files import load_camera_model, pinhole_model
from visionsync.config import LoopCameraConfig
from visionsync.sensors.camera_setup import camera_setup
from visionsync.sensors.fast_camera import FastCameraSensor
from visionsync.sim.scene import Scene, resolve_scene_path
from visionsync.sim.view import SimView

SCENE = "pot_carry_vertical"
LENS = (-0.2, 0.05, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def plant() -> Scene:
    return Scene(SCENE, ("left", "right"))


@pytest.fixture(scope="module")
def view(plant: Scene) -> SimView:
    return SimView(plant)


def _fast(view: SimView, model: str) -> FastCameraSensor:
    """The fast ``side`` camera through the lens, its errors drawn from the lens's measured model."""
    cfg = LoopCameraConfig(name="side", distortion=LENS, model=model)
    errors = find_error_model(resolve_scene_path(SCENE), "side", setup_of(cfg), required=True)
    assert errors is not None
    return FastCameraSensor(cfg, view, errors, scene=SCENE)


def _truth(view: SimView) -> FastCameraSensor:
    return _fast(view, "truth")


def test_pinhole_is_the_truth_without_its_lens(view: SimView) -> None:
    truth = _truth(view).truth
    assert np.allclose(truth.dist, LENS)
    for cam in (pinhole_model(truth), load_camera_model("pinhole", truth)):
        assert np.array_equal(cam.dist, np.zeros(5))
        assert np.array_equal(cam.K, truth.K)
        assert np.array_equal(cam.R_world_cam, truth.R_world_cam)
        assert np.array_equal(cam.p_world_cam, truth.p_world_cam)
        assert (cam.name, cam.width, cam.height) == (truth.name, truth.width, truth.height)
    assert np.allclose(truth.dist, LENS)  # the truth is left as it was


def test_camera_setup_chooses_pinhole_and_reads_no_calibration_file(view: SimView) -> None:
    truth = _truth(view).truth
    cfg = LoopCameraConfig(name="side", distortion=LENS, model="pinhole")
    setup = camera_setup(cfg, truth, SCENE)
    assert setup.chosen == "pinhole" and setup.calibration_file is None
    assert set(setup.models) == {"truth", "pinhole"}
    assert setup.models["truth"] is truth
    assert np.array_equal(setup.models["pinhole"].dist, np.zeros(5))


def _errors_mm(plant: Scene, view: SimView, model: str) -> dict[str, float]:
    cam = _fast(view, model)
    assert cam.model_source == model
    obs = cam.snapshot(view)
    data, m = plant.data, plant.model
    out = {}
    for point, meas in obs.measurements.items():
        if meas.seen:
            site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, point)
            out[point] = float(np.linalg.norm(np.asarray(meas.p_world) - data.site_xpos[site]) * 1e3)
    return out


def test_a_pipeline_that_ignores_the_lens_measures_the_points_off(plant: Scene, view: SimView) -> None:
    truth, pinhole = _errors_mm(plant, view, "truth"), _errors_mm(plant, view, "pinhole")
    assert truth and pinhole
    model = _truth(view).draws
    for point, e in truth.items():  # the measured model's draws: within 5x its noise-free RMS per axis
        assert e < 5 * 1e3 * model.points[point].levels[0].rms * 2**0.5, (point, e)
    assert min(pinhole.values()) > 0.4  # measured 0.49 mm (the pot, near the image centre)
    assert max(pinhole.values()) > 10.0  # measured 12.9 mm (the bases, near the edge)
