"""The dynamics filter in the loop: its config, its checks at load, the torque it is handed, its
consistency channels and command."""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from visionsync.cli import main
from visionsync.comparison.consistency import chi2_interval
from visionsync.config import ExperimentConfig, config_feedback, dumps_config, loads_config, replace_config
from visionsync.errors import ConfigError
from visionsync.presets import load_preset


def _vision_only(duration: float = 0.3, **est: object) -> ExperimentConfig:
    """The pot carry through the 60 Hz side camera alone, the dynamics filter, fast sensing."""
    b = load_preset("pot_carry_vision")
    return replace_config(
        b, scene="pot_carry_vertical", duration=duration,
        feedback=dc.replace(config_feedback(b), kind="vision_only"),
        estimator=dc.replace(b.estimator, kind="dynamics", fallback="hold", **est),  # type: ignore[arg-type]
        cameras=tuple(dc.replace(c, sensing="fast") for c in b.cameras),
        arms=tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in b.arms),
    )


def _toml(cfg: ExperimentConfig, **estimator: str) -> str:
    text = dumps_config(cfg)
    for key, value in estimator.items():
        lines = text.splitlines()
        start = lines.index("[estimator]")
        for i in range(start + 1, len(lines)):
            if lines[i].startswith(f"{key} = "):
                lines[i] = f"{key} = {value}"
                break
        text = "\n".join(lines) + "\n"
    return text


# ------------------------------------------------------------------ bad input, one line at load
@pytest.mark.parametrize(("key", "value", "msg"), [
    ("model_error", "-1.0", r"^estimator\.model_error must be a finite number > -1 .*got -1\.0$"),
    ("model_error", "-3.0", r"^estimator\.model_error must be a finite number > -1"),
    ("model_error", "nan", r"^estimator\.model_error must be a finite number, got nan$"),
    ("model_error", "inf", r"^estimator\.model_error must be a finite number, got inf$"),
    ("q_torque", "0.0", r"^estimator\.q_torque must be > 0, got 0\.0$"),
    ("q_torque", "-2.0", r"^estimator\.q_torque must be > 0, got -2\.0$"),
    ("window", "0.02", r"^estimator\.window = 0\.02 s is shorter than sensors\[side\]'s latency "
                       r"0\.0166667 s plus its period 0\.0166667 s: its frames would all be too late; "
                       r"set window >= 0\.0333333 s$"),
    ("velocity", '"encoder"', r"^estimator\.velocity 'encoder' needs estimator\.kind 'kalman'"),
])
def test_bad_dynamics_values_are_refused_in_one_line_at_load(key: str, value: str, msg: str) -> None:
    with pytest.raises(ConfigError, match=msg) as exc:
        loads_config(_toml(_vision_only(), **{key: value}))
    assert "\n" not in str(exc.value)


def test_the_same_checks_hold_for_a_config_built_in_code() -> None:
    with pytest.raises(ConfigError, match=r"^estimator\.q_torque must be a positive number, got -1\.0$"):
        _vision_only(q_torque=-1.0)
    with pytest.raises(ConfigError, match=r"^estimator\.model_error must be a finite number > -1"):
        _vision_only(model_error=math.nan)
    assert loads_config(dumps_config(_vision_only(model_error=0.1))) == _vision_only(model_error=0.1)


def test_dynamics_on_an_arm_without_a_nominal_table_names_the_arm_and_the_scenes_that_have_one(
    tmp_path: Path,
) -> None:
    from visionsync.experiment.setup import build_experiment
    from visionsync.sim.scenes import SCENE_DIR, SCENES

    (tmp_path / "textures").symlink_to(SCENE_DIR / "textures")
    own = tmp_path / "my_cell.xml"  # a hand-written MJCF: the shipped one under another name
    own.write_text((SCENE_DIR / "pot_carry_vertical.xml").read_text())
    cfg = dc.replace(_vision_only(), scene=str(own))
    with pytest.raises(ConfigError) as exc:
        build_experiment(cfg)
    text = str(exc.value)
    assert text.startswith("estimator.kind 'dynamics' needs a nominal dynamics table for arm 'left'; scene ")
    assert str(own) in text and all(name in text for name in SCENES) and "\n" not in text
    shipped = build_experiment(dc.replace(_vision_only(), scene=str(SCENE_DIR / "pot_carry_vertical.xml")))
    shipped.close()


def test_vision_only_refuses_a_scene_whose_cameras_cannot_see_an_elbow_at_the_start() -> None:
    from visionsync.config import OccluderConfig
    from visionsync.experiment.setup import build_experiment

    cfg = dc.replace(_vision_only(), occluder=OccluderConfig(camera="side", start=0.0, duration=1.0,
                                                             blocks=("left/elbow",)))
    with pytest.raises(ConfigError, match=r"^marker 'left/elbow' \(id \d+\) is seen by no camera at t = 0 s; "
                                          r"cameras tried: side$"):
        build_experiment(cfg)


def test_consistency_refuses_fewer_than_two_seeds_before_running(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "cfg.toml"
    path.write_text(dumps_config(_vision_only()))
    assert main(["consistency", str(path), "--seeds", "1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["visionsync consistency: error: --seeds 1: consistency needs at least 2 seeds (the "
                   "chi-square bounds of an average over N runs)"]
    assert not (tmp_path / "out").exists()
    kalman = tmp_path / "kalman.toml"
    kalman.write_text(dumps_config(load_preset("pot_carry_vision")))
    assert main(["consistency", str(kalman), "--seeds", "2"]) == 2
    assert "estimator.kind must be 'dynamics', got 'kalman'" in capsys.readouterr().err


# ------------------------------------------------------------------ the statistics
@pytest.mark.parametrize(("runs", "dof"), [(2, 2), (20, 4), (20, 2), (7, 6)])
def test_chi2_bounds_are_scipys_quantiles_and_hold_95_percent_of_averages(runs: int, dof: int) -> None:
    lo, hi = chi2_interval(runs, dof)
    assert lo == pytest.approx(chi2.ppf(0.025, runs * dof) / runs, rel=1e-12)
    assert hi == pytest.approx(chi2.ppf(0.975, runs * dof) / runs, rel=1e-12)
    # The average of N chi2(dof) draws lands inside 95 % of the time (binomial 1-sigma of 20000
    # trials: 0.0015; the bound is 4 sigma).
    rng = np.random.default_rng(runs * 10 + dof)
    avg = rng.chisquare(dof, size=(20000, runs)).mean(axis=1)
    assert abs(np.mean((avg >= lo) & (avg <= hi)) - 0.95) < 0.006
    assert chi2_interval(20, 4) == pytest.approx((57.153 / 20, 106.629 / 20), abs=1e-3)


# ------------------------------------------------------------------ the loop
def test_the_runner_hands_the_applied_torque_to_the_filter_and_records_its_consistency() -> None:
    from visionsync.estimation.dynamics import TICK
    from visionsync.experiment.runner import simulate
    from visionsync.experiment.setup import build_experiment

    exp = build_experiment(_vision_only(duration=0.2))
    try:
        res = simulate(exp)
        assert res.status == "ok"
        for a in exp.arms:
            f = a.estimator.joint_filter  # type: ignore[attr-defined]
            ticks = [e for e in f._hist if e.kind == TICK]
            tau = res.arrays[f"{a.config.name}/tau"]
            t = res.arrays["t"]
            for e in ticks[-50:]:  # the torque applied from each tick, as the plant received it
                k = int(np.argmin(np.abs(t - e.t)))
                assert e.u == (tau[k, 0], tau[k, 1])
            assert np.array_equal(res.arrays[f"{a.config.name}/d_est"][-1], f.record_row())
    finally:
        exp.close()
    nees, t_est = res.arrays["estimates/nees"], res.arrays["estimates/t"]
    assert nees.size == 2 * 21 and np.all(np.isfinite(nees)) and np.all(nees >= 0)  # every 10 ms, 2 arms
    assert np.allclose(np.diff(t_est[::2]), 0.01)
    sensors = res.arrays["nis/sensor"]
    assert set(sensors.tolist()) == {0.0}  # camera points only: vision_only has no encoders
    # every frame's elbow and end effector, 2 arms; the frame captured at the end arrives after it
    # (and the start-up frame is folded in before the run logs)
    latency = exp.config.cameras[0].latency
    arrived = int(np.sum(res.arrays["frames/t"] + latency <= res.arrays["t"][-1] + 1e-9))
    assert res.arrays["nis/value"].size == 2 * 2 * arrived


def test_compare_refuses_an_unknown_estimator_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["compare", "--estimators", "dynamics,sonar", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    from visionsync.comparison.compare import estimator_kinds

    assert estimator_kinds()[:3] == ("kalman", "finite_difference", "dynamics")  # then any kind added
    assert err == ["visionsync compare: error: --estimators 'dynamics,sonar': unknown estimator 'sonar'; "
                   f"valid: {', '.join(estimator_kinds())}"]
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
def test_tune_runs_unchanged_on_the_dynamics_filter() -> None:
    """``tune`` changes the gains only: a base closed through the dynamics filter is searched like
    any other (2 candidates of a 0.4 s camera-only carry, their runs real)."""
    from visionsync.sweep.tune import Conditions, run_tune

    res = run_tune(_vision_only(duration=0.4), Conditions(latency=1.0 / 60.0), budget=2, backend="serial",
                   margin_resolution=0.05)
    assert res.thesis.stable and res.thesis.feasible and res.thesis.runs[0]["status"] == "ok"
    assert res.best is not None and res.best.objective <= res.thesis.objective
    assert all(e.gains for e in res.evaluations)


@pytest.mark.slow
@pytest.mark.render
def test_the_camera_alone_closes_the_loop_with_the_thesis_gains_on_the_dynamics_filter_only() -> None:
    """Rendered frames, 60 Hz, one frame late, lumped pot, thesis gains (Λ 10, K_d 80, K_ε 10, β 75):
    the dynamics filter holds the carry within the issue's 1.0 mm budget of max sync error over the
    first second (where every run has its maximum: the start-up transient, docs/camera_loop.md), while
    the kinematic point filter, with the same gains and frames, stops (2β + Λ = 160 rad/s through ~25 ms
    of delay)."""
    from visionsync.experiment.runner import run_experiment
    from visionsync.experiment.store import result_metrics

    cfg = _vision_only(duration=1.0)
    cfg = replace_config(cfg, cameras=tuple(dc.replace(c, sensing="rendered") for c in cfg.cameras))
    c = cfg.controller
    assert (c.lam, c.k_d, c.coupling.k_eps, c.coupling.beta) == ((10.0,) * 2, (80.0,) * 2, (10.0,) * 2,
                                                                  (75.0,) * 2)  # the thesis's
    res = run_experiment(cfg)
    assert res.status == "ok", res.message
    assert result_metrics(res)["max_abs_sync_error_m"] <= 1.0e-3
    kinematic = run_experiment(dc.replace(cfg, estimator=dc.replace(cfg.estimator, kind="kalman")))
    assert kinematic.status == "diverged", result_metrics(kinematic)["max_abs_sync_error_m"]
