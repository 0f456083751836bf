"""The plant seam: the control tick sees the physics only through a ``Plant``.

A recorded run played back through :class:`~visionsync.experiment.plant.ReplayPlant` (its states
set, no physics stepped) drives the same sensors, estimators, link and controllers: they must give
the recorded torques bit for bit — the encoder loop and a camera loop with the dynamics filter
(whose torque input, the controller → estimator arrow, is then the replayed torque). The control
stream is laid out by what the parts declare.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest

from visionsync.config import ExperimentConfig, replace_config
from visionsync.errors import ConfigError
from visionsync.experiment.plant import ReplayPlant
from visionsync.experiment.recorder import Stream
from visionsync.experiment.runner import RunResult, mujoco_plant, simulate
from visionsync.experiment.setup import build_experiment
from visionsync.experiment.tick import control_layout
from visionsync.measurements import Channel
from visionsync.presets import load_preset

#: What a controller and an estimator compute from what they were fed: the recorded torques, and
#: everything else the tick recorded of them.
REPLAYED = ("tau", "theta_hat", "s", "eps", "eps_int", "q_meas", "q_dot_meas", "error_meas")


def _recorded(cfg: ExperimentConfig) -> RunResult:
    exp = build_experiment(cfg)
    try:
        return simulate(exp)
    finally:
        exp.close()


def _record_and_replay(cfg: ExperimentConfig) -> tuple[RunResult, RunResult, ReplayPlant]:
    recorded = _recorded(cfg)
    exp = build_experiment(cfg)
    try:
        plant = ReplayPlant(exp.scene, exp.view, recorded.arrays)
        replayed = simulate(exp, plant=plant)
    finally:
        exp.close()
    return recorded, replayed, plant


def _assert_same_torques(recorded: RunResult, replayed: RunResult, plant: ReplayPlant) -> None:
    names = [a.name for a in recorded.config.arms]
    assert recorded.status == replayed.status == "ok"
    applied = np.array(plant.applied)  # (ticks + 1, arms, 2): what the tick handed the plant
    assert applied.shape == (recorded.arrays["t"].size, len(names), 2)
    for i, P in enumerate(names):
        tau = recorded.arrays[f"{P}/tau"]
        given = np.isfinite(tau).all(axis=1)  # NaN: no state yet, zero torque applied
        assert given.sum() >= tau.shape[0] - 1
        assert np.array_equal(applied[given, i], tau[given])  # bit for bit
        assert np.all(applied[~given, i] == 0.0)
        for name in REPLAYED:
            a, b = replayed.arrays[f"{P}/{name}"], recorded.arrays[f"{P}/{name}"]
            assert np.array_equal(a, b, equal_nan=True), f"{P}/{name}"
    assert np.array_equal(replayed.arrays["qpos"], recorded.arrays["qpos"])


def test_a_recorded_encoder_run_replayed_gives_its_torques_bit_for_bit() -> None:
    cfg = dc.replace(load_preset("pot_carry_encoder"), duration=0.5)
    recorded, replayed, plant = _record_and_replay(cfg)
    _assert_same_torques(recorded, replayed, plant)
    assert float(np.abs(recorded.arrays["left/tau"]).max()) > 1.0  # a real carry, not zeros


def _camera(duration: float) -> ExperimentConfig:
    """The pot carry closed through the rendered side camera at 50 Hz (on the control ticks, so
    the recording holds every state a sensor saw), one frame late, the dynamics filter."""
    b = load_preset("pot_carry_vision")
    return replace_config(
        b, duration=duration,
        estimator=dc.replace(b.estimator, kind="dynamics"),
        cameras=tuple(dc.replace(c, rate=50.0, latency=0.02) for c in b.cameras),
    )


def test_a_recorded_camera_run_replayed_gives_its_torques_bit_for_bit() -> None:
    recorded, replayed, plant = _record_and_replay(_camera(0.3))
    _assert_same_torques(recorded, replayed, plant)
    frames = recorded.arrays["frames/t"]
    assert frames.size == 16  # t = 0, 20, ..., 300 ms: the replayed renders saw the same frames
    for key in ("frames/t", "frames/n_seen", "nis/value", "left/d_est"):
        assert np.array_equal(replayed.arrays[key], recorded.arrays[key], equal_nan=True), key


def test_a_replay_without_a_state_a_sensor_needs_is_refused() -> None:
    """A 60 Hz camera samples between control ticks: a recording at the control rate lacks it."""
    b = load_preset("pot_carry_vision")
    cfg = dc.replace(b, duration=0.05, estimator=dc.replace(b.estimator, kind="dynamics"))
    recorded = _recorded(cfg)
    exp = build_experiment(cfg)
    try:
        with pytest.raises(ConfigError, match=r"replay: no state recorded at t = 0\.016667 s"):
            simulate(exp, plant=ReplayPlant(exp.scene, exp.view, recorded.arrays))
    finally:
        exp.close()


def test_the_control_stream_is_what_the_parts_declare() -> None:
    """The plant's channels, then each arm's estimator's and controller's under its name."""
    exp = build_experiment(dc.replace(load_preset("pot_carry_encoder"), duration=0.01))
    plant = mujoco_plant(exp)
    layout = control_layout(plant, exp.arms)
    expected = list(plant.channels())
    for a in exp.arms:
        for c in (*a.estimator.channels(), *a.controller.channels()):
            expected.append(Channel(f"{a.config.name}/{c.name}", c.shape, c.unit))
    assert layout == expected
    res = simulate(exp)
    table = [r for r in res.channels if r["stream"] == "control"]
    assert [r["name"] for r in table] == [c.name for c in expected]
    theta = next(c for c in expected if c.name == "left/theta_hat")
    assert theta.shape == (exp.arms[0].model.n_params,)  # sized by the model, never by hand


def test_a_row_of_another_width_than_declared_is_refused() -> None:
    s = Stream("control", [Channel("t", (), "s"), Channel("q", (2,), "rad")], prefix="", rows=2)
    s.row([0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"a row of 2 values, 3 declared \(1 of 2 rows written\)"):
        s.row([0.0, 1.0])
    s.row([1.0, 3.0, 4.0])
    with pytest.raises(ValueError, match=r"a row of 3 values, 3 declared \(2 of 2 rows written\)"):
        s.row([2.0, 5.0, 6.0])
    assert s.rows == 2 and s.arrays()["q"].tolist() == [[1.0, 2.0], [3.0, 4.0]]
