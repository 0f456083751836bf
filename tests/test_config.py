"""Experiment configuration: presets, TOML round trip, and a one-line error for each bad input."""

from __future__ import annotations

import copy
import dataclasses as dc
import sys
from pathlib import Path
from typing import Any

import pytest
import tomli_w

import visionsync
from visionsync.config import (
    ExperimentConfig,
    TimingConfig,
    dumps_config,
    load_config,
    loads_config,
)
from visionsync.errors import ConfigError, SceneError, TrajectoryError, VisionSyncError
from visionsync.experiment.setup import build_experiment
from visionsync.sim.scene import available_scenes

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PRESETS = Path(visionsync.__file__).parent / "presets"
PRESET_FILES = sorted(PRESETS.glob("*.toml"))


def _preset_dict(name: str) -> dict[str, Any]:
    return tomllib.loads((PRESETS / f"{name}.toml").read_text())


def _load(data: dict[str, Any]) -> ExperimentConfig:
    return loads_config(tomli_w.dumps(data))


def test_presets_exist() -> None:
    names = {p.stem for p in PRESET_FILES}
    assert {"joint_space", "task_space", "dual_arm", "pot_carry", "pot_carry_encoder"} <= names


@pytest.mark.parametrize("path", PRESET_FILES, ids=[p.stem for p in PRESET_FILES])
def test_preset_loads_and_builds(path: Path) -> None:
    cfg = load_config(path)
    assert cfg.name == path.stem
    assert cfg.scene in available_scenes()
    exp = build_experiment(cfg)  # scene, names and every trajectory checked; no step taken
    assert [a.config.name for a in exp.arms] == [a.name for a in cfg.arms]
    assert exp.scene.time == 0.0


@pytest.mark.parametrize("path", PRESET_FILES, ids=[p.stem for p in PRESET_FILES])
def test_round_trip(path: Path) -> None:
    cfg = load_config(path)
    text = dumps_config(cfg)
    again = loads_config(text)
    assert again == cfg
    assert dumps_config(again) == text  # and the text is a fixed point


def test_round_trip_of_non_default_values() -> None:
    base = load_config(PRESETS / "pot_carry.toml")
    c = base.controller
    cfg = dc.replace(
        base,
        description='quotes " and unicode Λ Θ̂ ε₁₂',
        seed=123,
        timing=TimingConfig(physics_dt=1e-4, control_dt=5e-4, record_dt=1e-3),
        controller=dc.replace(
            c,
            lam=((10.0, 1.0), (1.0, 10.0)),
            adaptation=dc.replace(
                c.adaptation,
                gamma=((0.03, 0.0, 0.0), (0.0, 0.05, 0.01), (0.0, 0.01, 0.1)),
                theta_hat0=(0.1, 0.2, 0.3),
                dead_zone=0.01,
            ),
            robust=dc.replace(c.robust, kind="saturation", k=(1.0, 2.0), phi=(0.1, 0.2)),
        ),
        link=dc.replace(base.link, delay=0.004),
    )
    again = loads_config(dumps_config(cfg))
    assert again == cfg
    assert again.controller.lam == ((10.0, 1.0), (1.0, 10.0))


def test_errors_are_config_errors_and_value_errors() -> None:
    assert issubclass(ConfigError, VisionSyncError) and issubclass(ConfigError, ValueError)


# ------------------------------------------------------------------ bad input
def _set(path: str, value: Any) -> Any:
    """A mutation of the task_space preset: set the dotted ``path`` (``arms.0.elbow``) to value."""

    def mutate(d: dict[str, Any]) -> None:
        keys = path.split(".")
        for k in keys[:-1]:
            d = d[int(k)] if k.isdigit() else d.setdefault(k, {})  # type: ignore[index]
        d[keys[-1]] = value

    return mutate


BAD = {
    # unknown keys: the message lists the valid ones
    "unknown_top_key": (
        _set("nme", "x"),
        r"^unknown key 'nme'; valid keys: arms, controller, description, duration, estimator, "
        r"link, name, object, occluder, scene, seed, sensors, timing$",
    ),
    "unknown_nested_key": (
        _set("controller.adaptation.gama", 1.0),
        r"^unknown key 'gama' in \[controller\.adaptation\]; valid keys: dead_zone, gamma, law, "
        r"theta_hat0, theta_max, theta_min$",
    ),
    "unknown_arm_key": (
        _set("arms.0.elbw", "up"),
        r"^unknown key 'elbw' in \[arms\[arm\]\]; valid keys: base_error, elbow, ",
    ),
    # wrong types
    "string_for_number": (_set("duration", "ten"), r"^duration must be a number, got 'ten'$"),
    "bool_for_number": (_set("duration", True), r"^duration must be a number, got True$"),
    "float_for_int": (_set("seed", 1.5), r"^seed must be an integer, got 1\.5$"),
    "string_in_gain": (_set("controller.lambda", [200.0, "a"]), r"^controller\.lambda: expected array"),
    "bad_literal": (
        _set("controller.space", "cartesian"),
        r"^controller\.space must be one of 'joint', 'task'",
    ),
    "table_for_array": (_set("controller.k_d", {"a": 1}), r"^controller\.k_d: expected array"),
    # non-positive values and gains
    "zero_duration": (_set("duration", 0.0), r"^duration must be > 0, got 0\.0$"),
    "negative_physics_dt": (_set("timing.physics_dt", -1e-4), r"^timing\.physics_dt must be > 0"),
    "zero_gain": (
        _set("controller.k_d", [800.0, 0.0]),
        r"^controller\.k_d must be positive definite, got eigenvalues \[0\.0, 800\.0\]$",
    ),
    "negative_lambda": (
        _set("controller.lambda", [-200.0, 200.0]),
        r"^controller\.lambda must be positive definite",
    ),
    "negative_dead_zone": (
        _set("controller.adaptation.dead_zone", -1.0),
        r"dead_zone must be >= 0, got -1\.0$",
    ),
    "negative_robust_k": (
        _set("controller.robust", {"kind": "sign", "k": [-1.0, 1.0]}),
        r"^controller\.robust\.k must be 2 numbers >= 0, got \[-1\.0, 1\.0\]$",
    ),
    "zero_encoder_counts": (
        _set("feedback", {"kind": "encoder", "counts_per_rev": 0}),
        r"^feedback\.counts_per_rev must be > 0, got 0$",
    ),
    # non-symmetric / non-PD matrices
    "non_symmetric_gain": (
        _set("controller.lambda", [[200.0, 10.0], [0.0, 200.0]]),
        r"^controller\.lambda must be symmetric, got \[\[200\.0, 10\.0\], \[0\.0, 200\.0\]\]$",
    ),
    "indefinite_gain": (
        _set("controller.k_d", [[1.0, 2.0], [2.0, 1.0]]),
        r"^controller\.k_d must be positive definite, got eigenvalues \[-1\.0, 3\.0\]$",
    ),
    "non_symmetric_gamma": (
        _set("controller.adaptation.gamma", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 1.0]]),
        r"^controller\.adaptation\.gamma must be symmetric$",
    ),
    "indefinite_gamma": (
        _set("controller.adaptation.gamma", [0.03, 0.05, -0.1]),
        r"^controller\.adaptation\.gamma must be positive definite",
    ),
    # rates
    "control_not_multiple_of_physics": (
        _set("timing.control_dt", 1.5e-4),
        r"^timing\.control_dt = 0\.00015 s must be an integer multiple of timing\.physics_dt = 0\.0001 s "
        r"\(ratio 1\.5\)$",
    ),
    "record_not_multiple_of_control": (
        _set("timing.record_dt", 2.5e-4),
        r"^timing\.record_dt = 0\.00025 s must be an integer multiple of timing\.control_dt = 0\.0001 s",
    ),
    "control_faster_than_physics": (
        _set("timing.control_dt", 5e-5),
        r"^timing\.control_dt = 5e-05 s must be an integer multiple of timing\.physics_dt",
    ),
    # lengths
    "gamma_wrong_length": (
        _set("controller.adaptation.gamma", [0.03, 0.05]),
        r"^controller\.adaptation\.gamma must have 3 entries \(a diagonal\) or be 3x3, got shape \(2,\)$",
    ),
    "theta_hat0_wrong_length": (
        _set("controller.adaptation.theta_hat0", [0.0, 0.0]),
        r"^controller\.adaptation\.theta_hat0 must have 3 entries for model 'planar3', got 2$",
    ),
    "theta_hat0_short_for_planar5": (
        _set("controller.model", "planar5"),
        r"^controller\.adaptation\.theta_hat0 must have 5 entries for model 'planar5', got 3$",
    ),
    "theta_min_wrong_length": (
        _set("controller.adaptation.theta_min", [0.0, 0.0]),
        r"^controller\.adaptation\.theta_min must be empty or have 3 entries$",
    ),
    # structure
    "cross_with_one_arm": (
        _set("controller.coupling", {"kind": "cross", "k_eps": [1.0, 1.0], "beta": [1.0, 1.0]}),
        r"^controller\.coupling 'cross' needs exactly 2 arms, got 1$",
    ),
    "duplicate_arm_names": (
        lambda d: d["arms"].append(copy.deepcopy(d["arms"][0])),
        r"^arms: names must be unique, got \['arm', 'arm'\]$",
    ),
    "no_arms": (_set("arms", []), r"^arms: at least one arm is needed$"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_raises_config_error(case: str) -> None:
    mutate, pattern = BAD[case]
    data = _preset_dict("task_space")
    mutate(data)
    with pytest.raises(ConfigError, match=pattern):
        _load(data)


def test_grasp_trajectory_without_object() -> None:
    data = _preset_dict("pot_carry")
    del data["object"]
    with pytest.raises(ConfigError, match=r"^arms\[left\]\.trajectory: 'grasp' needs an \[object\] table$"):
        _load(data)


def test_grasp_trajectory_in_joint_space() -> None:
    data = _preset_dict("pot_carry")
    data["controller"]["space"] = "joint"
    with pytest.raises(ConfigError, match=r"'grasp' needs controller\.space = 'task'$"):
        _load(data)


def test_cross_coupling_gains_that_break_the_lyapunov_proof() -> None:
    """K_ε Λ β must be symmetric: a full K_ε with diagonal Λ ≠ β·I breaks it."""
    data = _preset_dict("dual_arm")
    data["controller"]["lambda"] = [100.0, 200.0]
    data["controller"]["coupling"]["k_eps"] = [[800.0, 100.0], [100.0, 800.0]]
    with pytest.raises(ConfigError, match=r"^controller\.coupling: K_eps Lambda beta must be symmetric"):
        _load(data)


def test_invalid_toml() -> None:
    with pytest.raises(ConfigError, match=r"^<string>: not valid TOML: "):
        loads_config("name = ")


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"config file '.*nope\.toml' does not exist"):
        load_config(tmp_path / "nope.toml")


def test_unreachable_trajectory_fails_at_setup() -> None:
    """Reachability needs the scene's link lengths: checked by build_experiment, before any step."""
    data = _preset_dict("task_space")
    data["arms"][0]["trajectory"]["end"] = [3.0, 0.5]  # reach of Table 3.1: 2.2 m
    cfg = _load(data)
    with pytest.raises(TrajectoryError, match=r"^arm 'arm' at t = [0-9.]+ s: point .* is out of reach"):
        build_experiment(cfg)


def test_missing_scene_fails_at_setup() -> None:
    data = _preset_dict("task_space")
    data["scene"] = "no_such_scene"
    cfg = _load(data)
    listed = ", ".join(available_scenes())
    with pytest.raises(SceneError, match=rf"^unknown scene 'no_such_scene'; available: {listed}$"):
        build_experiment(cfg)


def test_arm_missing_from_scene_fails_at_setup() -> None:
    data = _preset_dict("task_space")
    data["arms"][0]["name"] = "left"
    cfg = _load(data)
    with pytest.raises(SceneError, match=r"^scene has no joint named 'left/shoulder'; available joints: "):
        build_experiment(cfg)
