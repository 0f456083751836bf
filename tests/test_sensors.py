"""The one sensor list ``[[sensors]]``: its form, the old ``[feedback]``/``[[cameras]]`` read into it
with one deprecation line and the same run bit for bit, its dotted keys, and its bad input."""

from __future__ import annotations

import dataclasses as dc
import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from visionsync.cli import main
from visionsync.config import (
    SENSOR_KINDS,
    EncoderConfig,
    ExperimentConfig,
    IdealSensorConfig,
    LoopCameraConfig,
    config_feedback,
    dumps_config,
    from_dict,
    legacy_sections,
    load_config,
    loads_config,
    replace_config,
    schedule,
    to_dict,
)
from visionsync.errors import ConfigError
from visionsync.experiment.runner import run_experiment
from visionsync.presets import load_preset, preset_names
from visionsync.sweep.keys import check_key, get_key, set_key

MODES = ("ideal", "encoder", "vision", "vision_only", "fused")


def _legacy(cfg: ExperimentConfig, kind: str | None = None) -> dict[str, Any]:
    """``cfg`` as an old-form mapping: ``[feedback]`` (of mode ``kind``) and ``[[cameras]]``."""
    data = to_dict(cfg)
    old = {k: v for k, v in data.items() if k != "sensors"} | legacy_sections(data)
    del old["estimator"]["base_bias"]
    if kind is not None:
        old["feedback"]["kind"] = kind
    if not old["cameras"]:
        del old["cameras"]
    return old


def _modes(base: ExperimentConfig) -> dict[str, ExperimentConfig]:
    """``base`` (an encoder and a camera) under every feedback mode, each estimator it takes."""
    est = base.estimator
    return {
        m: replace_config(
            base,
            feedback=dc.replace(config_feedback(base), kind=m),  # type: ignore[arg-type]
            estimator=dc.replace(
                est,
                kind="kalman" if m in MODES[2:] else "passthrough",
                fallback="hold" if m == "vision_only" else est.fallback,
            ),
        )
        for m in MODES
    }


def _fast(duration: float = 0.1) -> ExperimentConfig:
    b = load_preset("pot_carry_vision")
    return replace_config(
        b,
        scene="pot_carry_vertical",
        duration=duration,
        object=dc.replace(b.object, t_f=duration),
        cameras=tuple(dc.replace(c, sensing="fast") for c in b.cameras),
    )


# ------------------------------------------------------------------ the form
def test_each_mode_is_a_sensor_list_and_a_choice_of_estimation() -> None:
    """vision and fused read the same sensors (an encoder and the camera) and differ in
    ``estimator.base_bias`` alone; vision_only has no encoder; joint modes no camera."""
    modes = _modes(load_preset("pot_carry_vision"))
    kinds = {m: [s.kind for s in c.sensors] for m, c in modes.items()}
    assert kinds == {
        "ideal": ["ideal"],
        "encoder": ["encoder"],
        "vision": ["encoder", "camera"],
        "vision_only": ["camera"],
        "fused": ["encoder", "camera"],
    }
    assert {m: c.estimator.base_bias for m, c in modes.items()} == {m: m == "fused" for m in MODES}
    assert modes["vision"].sensors == modes["fused"].sensors
    assert {m: (sorted(c.measures), c.has_cameras) for m, c in modes.items()} == {
        "ideal": (["joint"], False),
        "encoder": (["joint"], False),
        "vision": (["joint", "points"], True),
        "vision_only": (["points"], True),
        "fused": (["joint", "points"], True),
    }
    assert {m: config_feedback(c).kind for m, c in modes.items()} == {m: m for m in MODES}


def test_a_written_config_reads_back_to_the_same_config_in_the_new_form() -> None:
    """``dumps_config`` writes ``[[sensors]]`` (each entry's kind first) and no old section, and
    reads back equal: every preset, every mode, two cameras with an exposure."""
    two = replace_config(
        _fast(),
        cameras=(
            *_fast().cameras,
            LoopCameraConfig(
                name="side_high", rate=30.0, latency=0.04, exposure=0.005, subframes=3, sensing="rendered"
            ),
        ),
    )
    configs = [load_preset(n) for n in preset_names()] + list(
        _modes(load_preset("pot_carry_vision")).values()
    )
    for cfg in configs + [two]:
        text = dumps_config(cfg)
        assert "[feedback]" not in text and "[[cameras]]" not in text
        assert loads_config(text) == cfg
        shown = tomllib.loads(text)["sensors"]
        assert [next(iter(e)) for e in shown] == ["kind"] * len(cfg.sensors)  # each entry's kind first


def test_the_schedule_reads_the_list_one_key_per_sensor_and_sub_frame() -> None:
    cam = LoopCameraConfig(name="side", rate=60.0, latency=1 / 60, exposure=0.005, subframes=3)
    cfg = replace_config(_fast(), cameras=(cam,))
    sched = schedule(cfg)
    assert list(sched.sensors) == ["sensors[encoder]", "sensors[side]", "sensors[side]#0", "sensors[side]#1"]
    assert [cam.subframe_key(k) for k in range(2)] == ["sensors[side]#0", "sensors[side]#1"]
    steps = round(cfg.timing.control_dt / cfg.timing.physics_dt)
    assert sched.sensors["sensors[encoder]"] == (steps, 0)  # period 0: every control tick
    assert sched.sensors["sensors[side]"] == (100, 0)  # 1/60 s on the 1/6000 s grid


# ------------------------------------------------------------------ the old form
@pytest.mark.parametrize("mode", MODES)
def test_the_old_sections_translate_to_the_same_config(
    mode: str, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Every mode of the old form reads to the config of the new, with one deprecation line per file
    (read twice, still one)."""
    new = _modes(load_preset("pot_carry_vision"))[mode]
    p = tmp_path / f"{mode}.toml"
    p.write_text(tomli_w.dumps(_legacy(new)))
    with caplog.at_level(logging.WARNING, logger="visionsync.config"):
        assert load_config(p) == new
        assert load_config(p) == new
    lines = [r.getMessage() for r in caplog.records if "the old form" in r.getMessage()]
    assert len(lines) == 1 and lines[0].startswith(f"{p}: [feedback]")


def test_the_old_form_runs_the_same_bit_for_bit() -> None:
    """The encoder loop and the fused camera loop (fast sensing) from their old sections: every
    recorded array identical to the new form's run."""
    for new in (
        dc.replace(load_preset("pot_carry_encoder"), duration=0.05),
        replace_config(_fast(0.1), feedback=dc.replace(config_feedback(_fast()), kind="fused")),
    ):
        old = from_dict(ExperimentConfig, _legacy(new))
        a, b = run_experiment(new).arrays, run_experiment(old).arrays
        assert set(a) == set(b)
        diff = max(float(np.max(np.abs(np.nan_to_num(a[k]) - np.nan_to_num(b[k])), initial=0.0)) for k in a)
        assert diff == 0.0


def test_old_and_new_sensor_sections_in_one_file_are_refused() -> None:
    data = to_dict(load_preset("pot_carry_vision"))
    for extra in ({"feedback": {"kind": "encoder"}}, {"cameras": [{"name": "side"}]}):
        with pytest.raises(
            ConfigError,
            match=r"^\[(feedback|\[cameras)\].* \(old\) and \[\[sensors\]\] \(new\) "
            r"in one config: .* keep the \[\[sensors\]\] list only$",
        ):
            from_dict(ExperimentConfig, {**data, **extra})
    old = _legacy(load_preset("pot_carry_vision"))
    old["estimator"]["base_bias"] = True  # says fused, the [feedback] says vision
    with pytest.raises(
        ConfigError,
        match=r"^estimator.base_bias = true \(new\) contradicts \[feedback\] kind "
        r"'vision' \(old\)",
    ):
        from_dict(ExperimentConfig, old)


# ------------------------------------------------------------------ dotted keys
def test_old_dotted_keys_are_translated_new_keys_name_their_entry() -> None:
    base = to_dict(load_preset("pot_carry_vision"))
    data = dict(base)
    set_key(data, "feedback.kind", "fused")
    set_key(data, "cameras.0.latency", 0.05)
    set_key(data, "sensors.encoder.latency", 0.002)
    cfg = from_dict(ExperimentConfig, data)
    assert cfg.estimator.base_bias and config_feedback(cfg).kind == "fused"
    assert (cfg.cameras[0].latency, cfg.joint_sensor.latency if cfg.joint_sensor else None) == (0.05, 0.002)
    assert get_key(data, "feedback.kind") == "fused" and get_key(data, "sensors.side.latency") == 0.05
    assert get_key(data, "sensors.1.latency") == 0.05  # by position too
    set_key(data, "feedback.kind", "vision_only")
    set_key(data, "estimator.fallback", "hold")
    assert [s.kind for s in from_dict(ExperimentConfig, data).sensors] == ["camera"]
    with pytest.raises(
        ConfigError,
        match=r"sensors is an array of tables; index it by position or name.*"
        r"\(names: encoder, side\)",
    ):
        check_key(base, "sensors.top.rate")
    with pytest.raises(
        ConfigError,
        match=r"unknown config key 'sensors.encoder.rate'.*valid keys in "
        r"\[sensors.0\]: counts_per_rev, kind, latency, name, period",
    ):
        check_key(base, "sensors.encoder.rate")  # an encoder has a period, a camera a rate


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("sensors", "match"),
    [
        (
            [{"kind": "lidar"}],
            r"^sensors\[0\]\.kind must be one of 'encoder', 'ideal', 'camera', 'mocap'; got 'lidar' "
            r"\(what each "
            r"measures: encoder \(joint\), ideal \(joint\), camera \(points\), mocap \(points\)\)$",
        ),
        (
            [{"name": "side"}],
            r"^sensors\[side\]: missing required key 'kind' \(one of 'encoder', 'ideal', 'camera', "
            r"'mocap'\)$",
        ),
        (
            [{"kind": "encoder"}, {"kind": "camera", "name": "side"}, {"kind": "camera", "name": "side"}],
            r"^sensors: duplicate name 'side'; every entry needs its own name, got encoder, side, side$",
        ),
        (
            [{"kind": "encoder", "rate": 100.0}],
            r"^unknown key 'rate' in \[sensors\[0\]\]; valid keys: counts_per_rev, kind, latency, name, "
            r"period, phase, "
            r"velocity_cutoff_hz$",
        ),
        (
            [{"kind": "camera", "name": "side", "fps": 30}],
            r"^unknown key 'fps' in \[sensors\[side\]\]; valid keys: "
            r"blur, distortion, exposure, .*, rate, sensing, shadows, ",
        ),
        ([{"kind": "camera"}], r"^missing required key 'name' in \[sensors\[0\]\]$"),
        (
            [{"kind": "encoder"}, {"kind": "ideal"}],
            r"^sensors: one joint sensor \(encoder or ideal\) at most, got 'encoder' \(encoder\), "
            r"'ideal' \(ideal\)$",
        ),
        (
            [{"kind": "ideal"}, {"kind": "camera", "name": "side"}],
            r"^sensors: the cameras' loop reads its joint "
            r"angles from an encoder; 'ideal' is kind 'ideal'",
        ),
        ([], r"^sensors: at least one sensor is needed \(kinds: encoder, ideal, camera, mocap\)$"),
    ],
)
def test_a_bad_sensor_list_is_one_line_at_load(sensors: list[dict[str, Any]], match: str) -> None:
    data = to_dict(load_preset("pot_carry_vision"))
    data["sensors"] = sensors
    with pytest.raises(ConfigError, match=match):
        from_dict(ExperimentConfig, data)
    assert set(SENSOR_KINDS) == {"ideal", "encoder", "camera", "mocap"}


def test_base_bias_needs_an_encoder_and_a_camera() -> None:
    with pytest.raises(
        ConfigError,
        match=r"^estimator.base_bias estimates the bias between the encoders' "
        r"kinematics and the cameras: \[\[sensors\]\] needs an encoder and a camera$",
    ):
        ExperimentConfig(
            sensors=(EncoderConfig(),), estimator=dc.replace(ExperimentConfig().estimator, base_bias=True)
        )
    assert ExperimentConfig(sensors=(IdealSensorConfig(name="truth"),)).joint_sensor == IdealSensorConfig(
        name="truth"
    )


@pytest.mark.parametrize(
    ("preset", "old", "new", "match"),
    [
        (
            "pot_carry_encoder",
            'kind = "encoder"',
            'kind = "sonar"',
            "kind must be one of 'encoder', 'ideal', 'camera'",
        ),
        ("pot_carry_vision", 'name = "side"', 'name = "encoder"', "duplicate name 'encoder'"),
        ("pot_carry_vision", 'name = "side"', 'name = "top"', "has no camera 'top'; its cameras: "),
        (
            "pot_carry_encoder",
            "[estimator]",
            "[feedback]\nkind = 'encoder'\n\n[estimator]",
            "(old) and [[sensors]] (new)",
        ),
    ],
)
def test_bad_sensors_stop_the_run_in_one_line_and_write_nothing(
    preset: str, old: str, new: str, match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Unknown kind, a duplicate name, a camera the scene lacks (the scene's cameras listed), old
    and new together: exit 2, one line, no output folder."""
    text = dumps_config(dc.replace(load_preset(preset), duration=0.05))
    assert old in text
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(old, new, 1))
    out = tmp_path / "o"
    assert main(["run", str(p), "--out", str(out), "--quiet", "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0] and not out.exists()
    if "top" in new:
        assert "side" in err[0].split("its cameras: ")[1]


def test_a_sweep_in_the_old_keys_expands_to_the_configs_of_the_new() -> None:
    """A spec that sweeps ``feedback.kind`` and sets ``cameras.0.sensing`` expands to the very configs
    of its new form (``estimator.base_bias``, ``sensors.side.sensing``); its table still shows the
    old keys' values."""
    from visionsync.sweep.spec import expand, loads_spec

    head = "name = 's'\nbase = 'pot_carry_vision'\nseeds = [0]\n"
    old = expand(
        loads_spec(
            head + "[set]\n'cameras.0.sensing' = 'fast'\n[grid]\n'feedback.kind' = ['vision', 'fused']\n"
        )
    )
    new = expand(
        loads_spec(
            head + "[set]\n'sensors.side.sensing' = 'fast'\n[grid]\n'estimator.base_bias' = [false, true]\n"
        )
    )
    assert [c.config for c in old] == [c.config for c in new] and len(old) == 2
    assert [c.params["feedback.kind"] for c in old] == ["vision", "fused"]
    assert [c.config.cameras[0].sensing for c in new] == ["fast", "fast"]
