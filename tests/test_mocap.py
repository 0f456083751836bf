"""The motion-capture sensor kind (visionsync/kinds/mocap.py): a new ``[[sensors]]`` kind in one
file, read from TOML, run under the point filters and the dynamics filter, refused where an
estimator cannot take points and by the C loop, its frames as declared (rate, latency, noise,
dropout)."""

from __future__ import annotations

import dataclasses as dc
import logging
import re
from typing import Any

import numpy as np
import pytest

from visionsync.config import ExperimentConfig, dumps_config, from_dict, loads_config, to_dict
from visionsync.config.kinds import estimator_kinds, sensor_kinds
from visionsync.errors import ConfigError
from visionsync.experiment import compiled
from visionsync.experiment.runner import run_experiment, simulate
from visionsync.experiment.setup import build_experiment
from visionsync.kinds.mocap import MocapConfig, MocapSensor
from visionsync.presets import load_preset


def _base(duration: float = 0.5) -> ExperimentConfig:
    return dc.replace(load_preset("pot_carry_vision"), duration=duration)


def _with(sensors: tuple[object, ...], duration: float = 0.5, **estimator: object) -> ExperimentConfig:
    base = _base(duration)
    return dc.replace(base, sensors=sensors, estimator=dc.replace(base.estimator, **estimator))


def test_a_mocap_entry_reads_from_toml_and_writes_back() -> None:
    data = to_dict(_base())
    data["sensors"] = [to_dict(load_preset("pot_carry_vision").sensors[0]),
                       {"kind": "mocap", "name": "optitrack", "rate": 250.0, "latency": 0.004, "noise": 1e-4}]
    cfg = from_dict(ExperimentConfig, data)
    mocap = cfg.sensors[1]
    assert isinstance(mocap, MocapConfig) and (mocap.rate, mocap.latency, mocap.noise) == (250.0, 0.004, 1e-4)
    assert loads_config(dumps_config(cfg)) == cfg
    assert cfg.measures == {"joint", "points"} and not cfg.has_cameras
    assert list(sensor_kinds()) == ["encoder", "ideal", "camera", "mocap"]


#: Max |eps| [mm] of the welded pot carry over 0.5 s with the default mocap (measured 0.295, 0.749,
#: 0.506, 0.917 mm; the encoders alone 5.0 mm with their hand-measured bases): pinned with a margin.
RUNS = {
    "vision:dynamics": (("enc", "mocap"), {"kind": "dynamics"}, 0.295),
    "vision_only:dynamics": (("mocap",), {"kind": "dynamics", "fallback": "hold"}, 0.749),
    "fused:kalman": (("enc", "mocap"), {"kind": "kalman", "base_bias": True}, 0.506),
    "vision:finite_difference": (("enc", "mocap"), {"kind": "finite_difference"}, 0.917),
}


@pytest.mark.parametrize("column", sorted(RUNS))
def test_mocap_closes_the_loop_under_the_point_and_dynamics_filters(column: str) -> None:
    which, estimator, measured = RUNS[column]
    enc = load_preset("pot_carry_vision").sensors[0]
    sensors = tuple(enc if w == "enc" else MocapConfig() for w in which)
    r = run_experiment(_with(sensors, **estimator))
    assert r.status == "ok", r.message
    assert r.hot_path[0] == "python" and "kind 'mocap'" in str(r.hot_path[1])
    sync = 1e3 * max(float(np.nanmax(np.abs(r.arrays[f"{a}/eps"]))) for a in ("left", "right"))
    assert sync == pytest.approx(measured, rel=0.3), column
    assert r.info["sensors"]["mocap"]["latency_s"] == 0.003 and r.info["sensors"]["mocap"]["sent"] >= 100


def test_the_same_seed_gives_the_same_run_and_another_seed_another() -> None:
    cfg = _with((MocapConfig(noise=5e-4, dropout=0.05),), duration=0.2, kind="dynamics", fallback="hold")
    a, b = run_experiment(cfg), run_experiment(cfg)
    assert a.arrays["left/tau"].tobytes() == b.arrays["left/tau"].tobytes()
    c = run_experiment(dc.replace(cfg, seed=1))
    assert a.arrays["left/tau"].tobytes() != c.arrays["left/tau"].tobytes()


def test_its_frames_carry_the_declared_noise_and_dropout() -> None:
    """At rest, 4000 frames: each axis's error has the declared 1-σ (within 5 %, the standard
    error of a σ from 4000 x 4 points being ~0.6 %), and the declared share of markers is missing."""
    exp = build_experiment(_with((MocapConfig(noise=3e-4, dropout=0.1),), duration=0.2, kind="dynamics",
                                 fallback="hold"))
    try:
        sensor = next(s.sensor for s in exp.sensors if isinstance(s.sensor, MocapSensor))
        truth = exp.view.site_positions(sensor.points)
        frames = [sensor.sample(0.0, exp.view) for _ in range(4000)]
    finally:
        exp.close()
    seen = np.array([[m.p for m in f if m.p is not None] for f in frames[:1]][0])
    assert seen.shape[1] == 3
    err = np.array([np.array(m.p) - truth[i] for f in frames for i, m in enumerate(f) if m.p is not None])
    lost = sum(m.p is None for f in frames for m in f) / (4000 * len(sensor.points))
    assert err.std(axis=0) == pytest.approx([3e-4] * 3, rel=0.05)
    assert lost == pytest.approx(0.1, abs=0.01)
    assert {m.point for m in frames[0]} == {"left/elbow", "left/ee", "right/elbow", "right/ee"}


def test_its_measurements_arrive_after_its_latency() -> None:
    exp = build_experiment(_with((MocapConfig(rate=100.0, latency=0.004),), duration=0.2, kind="dynamics",
                                 fallback="hold"))
    setup = next(s for s in exp.sensors if isinstance(s.sensor, MocapSensor))
    try:
        assert exp.schedule.sensors[setup.key] == (60, 0)  # 10 ms on the 1/6 ms physics grid
        frame = setup.sensor.sample(0.01, exp.view)
        for m in frame:
            setup.line.post(m, 0.01)
        assert setup.line.deliver(0.0139) == [] and len(setup.line.deliver(0.014)) == len(frame)
    finally:
        exp.close()


def test_an_estimator_that_cannot_take_points_is_one_line_naming_what_each_accepts() -> None:
    takers = " or ".join(repr(n) for n, k in estimator_kinds().items() if "points" in k.accepts)
    with pytest.raises(ConfigError, match=r"^\[\[sensors\]\] 'mocap' \(points\) needs estimator.kind "
                       + re.escape(takers) + r", got 'passthrough'; .*sensors and what each "
                       r"measures: .*mocap \(points\)$") as info:
        _with((load_preset("pot_carry_vision").sensors[0], MocapConfig()), kind="passthrough")
    assert "\n" not in str(info.value)
    data = to_dict(_base())
    data["sensors"] = [{"kind": "vicon"}]
    with pytest.raises(ConfigError, match=r"kind must be one of 'encoder', 'ideal', 'camera', 'mocap'; got "
                       r"'vicon' \(what each measures: .*mocap \(points\)\)$"):
        from_dict(ExperimentConfig, data)


def test_bad_values_are_refused_at_load() -> None:
    with pytest.raises(ConfigError, match=r"^sensors\[mocap\].period = 0.003003 s \(333 Hz\) is not an "
                       r"integer "
                       r"multiple of the physics step"):
        _with((MocapConfig(rate=333.0),), kind="dynamics", fallback="hold")  # off the physics grid
    with pytest.raises(ConfigError, match=r"^sensors\[mocap\].noise = 0.05 m"):
        MocapConfig(noise=0.05)


def test_the_c_loop_refuses_it_with_the_reason(caplog: pytest.LogCaptureFixture) -> None:
    cfg = _with((load_preset("pot_carry_vision").sensors[0], MocapConfig()), duration=0.05, kind="dynamics")
    exp = build_experiment(cfg)
    assert compiled.unsupported(exp) == ("sensors[mocap]: kind 'mocap' (the C loop was not taught it: "
                                         "sensors "
                                         "of points and their estimators run in Python)")
    with caplog.at_level(logging.INFO, logger="visionsync.experiment.compiled"):
        assert simulate(exp).status == "ok"


# ------------------------------------------------------------------ a column of its own in compare
def _with_mocap(duration: float = 0.3) -> ExperimentConfig:
    base = _base(duration)
    return dc.replace(base, sensors=(*base.sensors, MocapConfig()))


def test_mocap_is_a_column_of_its_own_beside_the_cameras() -> None:
    """``vision@mocap:dynamics``: the encoders and the mocap in the cameras' place; the preset
    columns are those of the config without it (the cameras' columns unchanged)."""
    from visionsync.comparison.compare import columns, compare_plan

    ests = ("dynamics", "vision@mocap:dynamics", "vision_only@mocap:dynamics")
    assert [c.name for c in columns(ests)][-3:] == ["fused:dynamics", "vision@mocap:dynamics",
                                                    "vision_only@mocap:dynamics"]
    configs, skipped = compare_plan(_with_mocap(), ests)
    assert not skipped
    kinds = {k[0]: [s.kind for s in c.sensors] for k, c in configs.items() if k[1] == "sync"}
    assert kinds["vision:dynamics"] == ["encoder", "camera"]
    assert kinds["vision@mocap:dynamics"] == ["encoder", "mocap"]
    assert kinds["vision_only@mocap:dynamics"] == ["mocap"]
    assert configs[("vision_only@mocap:dynamics", "sync")].estimator.fallback == "hold"
    without, _ = compare_plan(_base(0.3), ("dynamics",))
    assert {k: c for k, c in configs.items() if "@" not in k[0]} == without


def test_a_bad_column_is_one_line_naming_the_form() -> None:
    from visionsync.comparison.compare import check_estimators, compare_plan

    with pytest.raises(ConfigError, match=r"^column 'encoder@mocap:dynamics' must be "
                       r"MODE@SENSOR\[\+SENSOR...\]:ESTIMATOR with MODE one of vision, vision_only, fused"):
        check_estimators(["encoder@mocap:dynamics"])
    with pytest.raises(ConfigError, match=r"^column vision@optitrack: 'optitrack' is no sensor of points of "
                       r"\[\[sensors\]\] \(those of the config: side, mocap\)$"):
        compare_plan(_with_mocap(), ("vision@optitrack:dynamics",))


def test_compare_runs_the_mocap_column(tmp_path: Any) -> None:
    """``visionsync compare CONFIG --column vision@mocap:dynamics`` on encoders and a mocap (no
    camera: the camera columns are skipped with their reason), and ``fused`` on the mocap as a
    ``[[columns]]`` entry of ``--columns``: the columns' runs finish and the page describes their
    sensors."""
    import json

    from visionsync.cli import main

    cfg = dc.replace(load_preset("pot_carry_encoder"), duration=0.3)
    cfg = dc.replace(cfg, sensors=(*cfg.sensors, MocapConfig()),
                     estimator=dc.replace(cfg.estimator, kind="dynamics"))
    path = tmp_path / "mocap.toml"
    path.write_text(dumps_config(cfg))
    cols = tmp_path / "columns.toml"
    cols.write_text('[[columns]]\nmode = "fused"\nsensors = ["mocap"]\nestimator = "dynamics"\n')
    out = tmp_path / "c"
    assert main(["compare", str(path), "--out", str(out), "--column", "vision@mocap:dynamics", "--columns",
                 str(cols), "--no-video", "--workers", "1", "--quiet"]) == 0
    doc = json.loads((out / "compare.json").read_text())
    assert list(doc["status"]) == ["ideal", "encoder", "vision@mocap:dynamics", "fused@mocap:dynamics"]
    for col in ("vision@mocap:dynamics", "fused@mocap:dynamics"):
        assert {r: s["status"] for r, s in doc["status"][col].items()} == {"sync": "ok", "nosync": "ok"}
    page = (out / "compare.md").read_text()
    assert ("fused@mocap**: sensors 19-bit encoders every tick and motion capture 'mocap' (200 Hz, 3 ms "
            "late, 0.2 mm per axis), fused; estimator") in page
    assert "motion capture 'mocap' (200 Hz, 3 ms late, 0.2 mm per axis) for the end effectors" in page
