"""The camera's measured error model (visionsync.calibration.error_model): its fit recovers the parts
it models from synthetic errors, its file reads back and refuses what is wrong in one line, and
the shipped models are this scene's and of this camera setup."""

from __future__ import annotations

import dataclasses as dc
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from visionsync.calibration.error_model import (
    MIN_SLOPE_SPAN_PX,
    TAIL_RADIUS,
    CameraErrorModel,
    ErrorModelFile,
    correlation_by_motion,
    find_error_model,
    fit_correlation_length,
    fit_point,
    mixture,
    read_error_models,
    scene_digest,
    setup_of,
)
from visionsync.config import LoopCameraConfig
from visionsync.errors import CalibrationError
from visionsync.sim.scene import resolve_scene_path

F = 600.0  # [px] a focal length
VERTICAL = resolve_scene_path("pot_carry_vertical")
SIDE = setup_of(LoopCameraConfig(name="side"))


def _path(n: int, rng: np.random.Generator, speed: float = 0.4) -> np.ndarray:
    """A marker's image positions along a smooth path, ``speed`` px per frame."""
    s = np.arange(n) * speed
    return np.column_stack([200.0 + s, 240.0 + 20.0 * np.sin(s / 60.0)])


def _gauss_markov(uv: np.ndarray, sigma: float, corr: float, rng: np.random.Generator) -> np.ndarray:
    """Errors correlated between successive frames by exp(-(d / corr)^2), d their image motion."""
    e = np.zeros((len(uv), 2))
    e[0] = sigma * rng.standard_normal(2)
    for k in range(1, len(uv)):
        rho = math.exp(-((float(np.linalg.norm(uv[k] - uv[k - 1])) / corr) ** 2))
        e[k] = rho * e[k - 1] + math.sqrt(1 - rho * rho) * sigma * rng.standard_normal(2)
    return e


def test_the_fit_recovers_bias_map_core_correlation_and_noise_part() -> None:
    """4000 frames of a known error along a 600 px path: a linear bias map (0.1 mm + 0.2 mm per
    100 px along u), a Gauss-Markov pose part (60 um, correlation length 0.2 px over 0.15 px per
    frame) and a white noise part at 10 grey levels (90 um with a 2 %
    tail of 500 um). Each recovered within its sampling spread: the map to 15 um at the path's ends
    (3 sigma of 60 um x 2 / sqrt(n)), the cores to 5 % (the noise part's) and 10 % (the pose
    part's), the tail share to 0.7 points (binomial 3 sigma), the correlation length to 20 %; the
    noise part is white."""
    rng = np.random.default_rng(0)
    n = 4000
    uv = _path(n, rng, speed=0.15)
    bias = np.column_stack([1e-4 + 2e-4 * (uv[:, 0] - 200.0) / 100.0, np.full(n, -1e-5)])
    pose = _gauss_markov(uv, 6e-5, 0.2, rng)
    tail = rng.random(n) < 0.02
    noise = np.where(tail[:, None], 5e-4, 9e-5) * rng.standard_normal((n, 2))
    e0 = bias + pose
    pm = fit_point("left/ee", F, [e0, e0 + noise], uv, [0.0, 10.0], n)
    for k in (0, n - 1):
        bx, by = pm.bias_at(*uv[k])
        assert bx == pytest.approx(bias[k, 0], abs=1.5e-5)
        assert by == pytest.approx(bias[k, 1], abs=1.5e-5)
    assert pm.core_sigma == pytest.approx(6e-5, rel=0.1)
    assert pm.corr_px == pytest.approx(0.2, rel=0.2)
    lv = pm.levels[1]
    assert lv.core_sigma == pytest.approx(9e-5, rel=0.05)
    assert lv.tail_p == pytest.approx(0.02, abs=0.007)
    assert lv.tail_sigma == pytest.approx(5e-4, rel=0.15)
    assert abs(lv.lag1_correlation) < 0.05
    # The model's expected error is the measured RMS: its second moment over the frames.
    sig2 = np.mean([pm.sigma(u, v, 10.0) ** 2 for u, v in uv])
    assert math.sqrt(sig2) == pytest.approx(lv.rms, rel=0.05)
    # Between levels: variances and probabilities linear in the level; beyond the top, refused.
    half = pm.noise(5.0)
    assert half.core_sigma**2 == pytest.approx(0.5 * lv.core_sigma**2)
    assert half.tail_p == pytest.approx(0.5 * lv.tail_p)
    with pytest.raises(ValueError, match=r"pixel noise 11 is outside the levels measured, 0, 10"):
        pm.noise(11.0)


def test_the_bias_map_is_held_at_the_edge_of_what_was_measured() -> None:
    rng = np.random.default_rng(1)
    uv = _path(500, rng)
    e = np.column_stack([1e-6 * (uv[:, 0] - 200.0), np.zeros(len(uv))])
    pm = fit_point("p", F, [e], uv, [0.0], len(uv))
    far = pm.bias_at(uv[:, 0].max() + 1000.0, 240.0)
    edge = pm.bias_at(uv[:, 0].max(), 240.0)
    assert far == pytest.approx(edge) and edge[0] == pytest.approx(1e-6 * (uv[:, 0].max() - 200.0), rel=1e-6)


def test_a_slope_is_fitted_only_along_an_axis_the_path_spans() -> None:
    """A path 300 px along u and 5 px along v, its errors a slope along u (2 um/px) and a strip
    pattern along v (a realisation of the pose part, 20 um/px over the strip): the u slope is
    recovered to 1 %, the v slope is not fitted (a strip under MIN_SLOPE_SPAN_PX), so a marker 50
    px off the strip is biased by the map's value at the strip, not by the strip's slope held at
    its edge (the 100 um it would add)."""
    rng = np.random.default_rng(4)
    n = 600
    uv = np.column_stack([100.0 + 0.5 * np.arange(n), 240.0 + 2.5 * np.sin(np.arange(n) / 40.0)])
    assert np.ptp(uv[:, 1]) < MIN_SLOPE_SPAN_PX <= np.ptp(uv[:, 0])
    e = np.column_stack([2e-6 * (uv[:, 0] - 250.0) + 2e-5 * (uv[:, 1] - 240.0), np.zeros(n)])
    e += 1e-6 * rng.standard_normal((n, 2))
    pm = fit_point("p", F, [e], uv, [0.0], n)
    (_, _), (cux, _), (cvx, cvy) = pm.bias
    assert cux / F == pytest.approx(2e-6, rel=0.01)
    assert cvx == 0.0 and cvy == 0.0
    on, off = pm.bias_at(300.0, 240.0), pm.bias_at(300.0, 290.0)
    assert off == on


def test_the_core_is_the_rms_of_a_bounded_error() -> None:
    """The pixel grid's error is bounded, not Gaussian: for a uniform error the core is its RMS
    (a / sqrt 3) to 2 % (100 000 draws), where 1.4826 x the median would give 1.28x that; the
    mixture's second moment is the residuals' own to the truncation's 0.7 %."""
    rng = np.random.default_rng(5)
    r = rng.uniform(-1e-4, 1e-4, (100_000, 2))
    s, p, t = mixture(r)
    assert s == pytest.approx(1e-4 / math.sqrt(3), rel=0.02)
    g = 1e-4 * rng.standard_normal((100_000, 2))
    g[:2000] *= 8.0  # a 2 % tail
    s, p, t = mixture(g)
    assert (1 - p) * s**2 + p * t**2 == pytest.approx(float(np.mean(g**2)), rel=0.01)


def test_mixture_and_correlation_helpers() -> None:
    rng = np.random.default_rng(2)
    r = 1e-4 * rng.standard_normal((100_000, 2))
    s, p, _ = mixture(r)
    assert s == pytest.approx(1e-4, rel=0.02)
    # A 2-D Gaussian puts exp(-R^2 / 2) of its mass beyond the radius R = TAIL_RADIUS: 0.1 %.
    assert p == pytest.approx(math.exp(-TAIL_RADIUS**2 / 2), abs=4e-4)
    steps = rng.uniform(0.0, 0.8, 8000)  # a marker that moves 0-0.8 px between frames
    uv = np.column_stack([np.cumsum(steps), np.zeros(8000)])
    e = _gauss_markov(uv, 1.0, 0.3, rng)
    d, c, pairs = correlation_by_motion(e, uv)
    assert fit_correlation_length(d, c, pairs) == pytest.approx(0.3, rel=0.1)


def _model_file(tmp: Path) -> Path:
    rng = np.random.default_rng(3)
    uv = _path(300, rng)
    e = 5e-5 * rng.standard_normal((300, 2))
    pm = fit_point("left/ee", F, [e, e + 1e-4 * rng.standard_normal((300, 2))], uv, [0.0, 8.0], 300)
    scene = resolve_scene_path("pot_carry_vertical")
    model = CameraErrorModel(scene.stem, "side", setup_of(LoopCameraConfig(name="side")), scene_digest(scene),
                             {"left/ee": pm}, {"config": "test"})
    path = tmp / "m.error.json"
    path.write_text(ErrorModelFile(path, scene.stem, "side", (model,)).to_json())
    return path


def test_a_model_file_reads_back_as_written(tmp_path: Path) -> None:
    path = _model_file(tmp_path)
    back = read_error_models(path, "pot_carry_vertical", "side")
    again = tmp_path / "again.json"
    again.write_text(back.to_json())
    assert again.read_text() == path.read_text()
    entry = find_error_model(resolve_scene_path("pot_carry_vertical"), "side",
                             setup_of(LoopCameraConfig(name="side")), path=path)
    assert entry is not None and entry.points["left/ee"].levels[1].pixel_noise == 8.0
    assert find_error_model(resolve_scene_path("pot_carry_vertical"), "side",
                            setup_of(LoopCameraConfig(name="side", blur=0.0)), path=path) is None


def _edit(path: Path, change) -> Path:  # type: ignore[no-untyped-def]
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("change, match", [
    (lambda d: d.update(format="x"), r"it is not a 'visionsync-camera-error' file"),
    (lambda d: d.update(version=2), r"its version 2 is not 1"),
    (lambda d: d.update(camera="side_high"), r"it is for camera 'side_high', not 'side'"),
    (lambda d: d.update(scene="dual_arm"), r"it is for scene 'dual_arm', not 'pot_carry_vertical'"),
    (lambda d: d["entries"][0]["points"]["left/ee"].update(core_sigma="NaN"),
     r"entries\[0\]\.points\[left/ee\]\.core_sigma must be a finite number, got 'NaN'"),
    (lambda d: d["entries"][0]["points"]["left/ee"]["levels"][1].update(rms=float("inf")),
     r"entries\[0\]\.points\[left/ee\]\.levels\[1\]\.rms must be a finite number, got inf"),
    (lambda d: d["entries"][0]["points"]["left/ee"].update(bias=[[0, 0]]),
     r"entries\[0\]\.points\[left/ee\]\.bias must be 3 rows of 2 numbers"),
    (lambda d: d["entries"][0]["setup"].pop("blur"), r"entries\[0\]\.setup must have the keys width, height"),
    (lambda d: d["entries"][0]["points"]["left/ee"]["levels"].reverse(),
     r"entries\[0\]\.points\[left/ee\]\.levels must start at pixel_noise 0 and ascend, got \[8.0, 0.0\]"),
])
def test_a_bad_model_file_is_one_line_naming_the_file(tmp_path: Path, change, match: str) -> None:  # type: ignore[no-untyped-def]
    path = _edit(_model_file(tmp_path), change)
    with pytest.raises(CalibrationError, match=rf"^camera error model '{path}': {match}"):
        find_error_model(VERTICAL, "side", SIDE, path=path)


def test_a_model_of_a_changed_scene_is_stale(tmp_path: Path) -> None:
    path = _edit(_model_file(tmp_path), lambda d: d["entries"][0].update(scene_sha256="0" * 64))
    with pytest.raises(CalibrationError, match=rf"camera error model '{path}' is stale: measured on "
                       r"scene 'pot_carry_vertical' with SHA-256 000000000000\.\.\., the scene is now "
                       r"[0-9a-f]{12}"):
        find_error_model(VERTICAL, "side", SIDE, path=path)


def test_a_missing_model_says_how_to_measure_it(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match=r"no camera error model .* for camera 'side' of scene "
                       r"'pot_carry_vertical'; measure it with `visionsync camera-error --scene "
                       r"pot_carry_vertical --camera side`"):
        find_error_model(VERTICAL, "side", SIDE, path=tmp_path / "none.json", required=True)


SHIPPED = [("pot_carry_vertical", "side", {}), ("pot_carry_vertical", "side_high", {}),
           ("pot_carry_coupled_vertical", "side", {}), ("pot_carry_coupled_vertical", "side_high", {}),
           ("pot_carry_vertical", "side", {"distortion": (-0.2, 0.05, 0.0, 0.0, 0.0)})]


@pytest.mark.parametrize("scene, camera, options", SHIPPED)
def test_the_shipped_models_fit_their_scenes(scene: str, camera: str, options: dict) -> None:  # type: ignore[type-arg]
    """Every loop camera of the vertical pot scenes has a model for its default setup (and the
    vision-noise study's barrel lens), current against its scene, measured to the studies' 40 grey
    levels, on every tracked point and base, each measured in most of its frames."""
    cfg = dc.replace(LoopCameraConfig(name=camera), **options)
    model = find_error_model(resolve_scene_path(scene), camera, setup_of(cfg), required=True)
    assert model is not None and model.max_noise == 40.0
    for arm in ("left", "right"):
        for p in ("ee", "elbow", "base"):
            pm = model.points[f"{arm}/{p}"]
            assert pm.levels[0].detection_rate > 0.9, (p, pm.levels[0].detection_rate)
            assert 1e-5 < pm.levels[0].rms < 5e-4  # tens of micrometres, as measured


# ---------------------------------------------------------------------------- the command
def _cli_error(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    from visionsync.cli import main

    rc = main(["camera-error", *args])
    return rc, capsys.readouterr().err.strip()


@pytest.mark.parametrize("levels, match", [
    ("2,5", r"--pixel-noise must start at 0 and ascend, got '2,5'"),
    ("0,5,5", r"--pixel-noise must start at 0 and ascend"),
    ("0,nan", r"--pixel-noise must start at 0 and ascend"),
    ("0,x", r"--pixel-noise must be comma-separated numbers, got '0,x'"),
    (",".join(str(k) for k in range(20)), r"--pixel-noise: at most 16 levels of 0\.\.255 grey levels"),
])
def test_bad_levels_are_one_line_before_any_render(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                    levels: str, match: str) -> None:
    out = str(tmp_path / "m.json")
    rc, err = _cli_error(capsys, "--camera", "side", "--pixel-noise", levels, "--out", out)
    assert rc == 2 and re.fullmatch(rf"visionsync camera-error: error: {match}.*", err), err
    assert list(tmp_path.iterdir()) == []


def test_a_foreign_file_is_never_added_to_and_an_entry_replaced_only_with_force(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    foreign = tmp_path / "notes.json"
    foreign.write_text("{}\n")
    rc, err = _cli_error(capsys, "--scene", "pot_carry_vertical", "--camera", "side", "--out", str(foreign),
                         "--force")
    assert rc == 2 and "is not a camera error model this command can add to" in err
    assert foreign.read_text() == "{}\n"
    ours = _model_file(tmp_path)
    before = ours.read_text()
    rc, err = _cli_error(capsys, "--scene", "pot_carry_vertical", "--camera", "side", "--out", str(ours))
    assert rc == 2 and re.search(r"already holds the error model of 640x480, .* --force replaces it",
                                 err), err
    assert ours.read_text() == before
