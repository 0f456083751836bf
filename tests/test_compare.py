"""``visionsync compare``: the configs it derives, its files and their layout, its table, its refusals."""

from __future__ import annotations

import dataclasses as dc
import html
import json
import logging
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from visionsync.cli import main
from visionsync.comparison import compare as cmp
from visionsync.comparison.compare import (
    ESTIMATORS,
    MODES,
    RUNS,
    RunOutcome,
    camera_loop_missing,
    columns,
    compare_configs,
    compare_document,
    compare_plan,
    mode_config,
    run_compare,
    run_configs,
)
from visionsync.comparison.report import all_metrics, markdown_report, text_report
from visionsync.comparison.report_html import html_report
from visionsync.comparison.rows import Column, document_rows
from visionsync.config import (
    ExperimentConfig,
    LoopCameraConfig,
    config_feedback,
    dumps_config,
    from_dict,
    loads_config,
    replace_config,
)
from visionsync.environment import versions
from visionsync.errors import ConfigError
from visionsync.presets import preset_text

#: The pot carry of sec. 5.2 at 1 kHz (encoders' preset), cut to 1.5 s: four runs in well under 1 s.
SHORT = preset_text("pot_carry_encoder").replace("duration = 5.0", "duration = 1.5")
#: Per-arm and global metrics every run of the (uncoupled) pot carry has in compare.json.
EXPECTED_METRICS = {
    *(f"{n}_{P}_{u}" for P in ("left", "right") for n, u in (
        ("rms_tracking_error", "m"), ("max_abs_tracking_error", "m"), ("chatter_tv", "Nm_per_s"),
        ("chatter_hf_share", "pct"), ("s_zero_crossings", "per_s"),
        ("rms_velocity_estimate_error", "m_per_s"))),
    "max_abs_sync_error_m", "rms_sync_error_m", "max_abs_pot_error_m", "rms_pot_error_m", "grasp_held",
    "max_abs_grasp_distance_change_m", "chatter_tv_Nm_per_s", "chatter_hf_share_pct",
    "s_zero_crossings_per_s", "rms_velocity_estimate_error_m_per_s", "frames_lost",
    # the start-up transient (t < 0.5 s) and the steady part apart; the integral of eq. 4.2
    *(f"{n}_{w}_m" for n in ("max_abs_sync_error", "rms_sync_error", "max_abs_pot_error", "rms_pot_error")
      for w in ("transient", "steady")),
    *(f"{n}_{P}_{w}_{u}" for P in ("left", "right") for w in ("transient", "steady") for n, u in (
        ("rms_tracking_error", "m"), ("max_abs_tracking_error", "m"), ("peak_torque", "Nm"),
        ("rms_torque", "Nm"))),
    *(f"{k}_beta_eps_int_{P}_m" for k in ("max", "final") for P in ("left", "right")), "final_beta_eps_int_m",
    *(f"final_beta_eps_int_{P}_{axis}_m" for P in ("left", "right") for axis in "xy"),
}
BASE_ERROR = (0.005, -0.002, 0.3)


def _short(**changes: object) -> ExperimentConfig:
    return dc.replace(loads_config(SHORT), **changes)  # type: ignore[arg-type]


def _with_base_error(cfg: ExperimentConfig) -> ExperimentConfig:
    return dc.replace(cfg, arms=tuple(dc.replace(a, base_error=BASE_ERROR) for a in cfg.arms))


def _with_camera(cfg: ExperimentConfig) -> ExperimentConfig:
    # 62.5 Hz: the nearest camera rate that divides into the 1 ms physics step of this preset
    return replace_config(cfg, feedback=dc.replace(config_feedback(cfg), kind="vision"),
                          estimator=dc.replace(cfg.estimator, kind="kalman"),
                          cameras=(LoopCameraConfig(name="side", rate=62.5, latency=0.016),))


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, cmp.CompareResult]:
    out = tmp_path_factory.mktemp("compare") / "out"
    return out, run_compare(_with_base_error(_short()), out, workers=1)


# ------------------------------------------------------------------ configs
def test_mode_configs_differ_only_in_feedback_estimator_coupling_and_base_error() -> None:
    base = _with_camera(_with_base_error(_short()))
    configs = compare_configs(base)
    assert list(dict.fromkeys(c for c, _ in configs)) == ["ideal", "encoder"] + [
        f"{m}:{e}" for m in ("vision", "vision_only", "fused") for e in ESTIMATORS]
    assert set(configs) == {(c.name, r) for c in columns(ESTIMATORS) for r in RUNS}
    assert {Column.parse(c).mode for c, _ in configs} == set(MODES)
    for (col, run), c in configs.items():
        mode, kind = Column.parse(col).mode, Column.parse(col).estimator
        back = replace_config(c, name=base.name, feedback=config_feedback(base), cameras=base.cameras,
                              estimator=base.estimator, controller=base.controller, arms=base.arms)
        assert back == base, (col, run)
        assert c.name == f"{base.name}_{col.replace(':', '_')}_{run}"
        assert c.seed == base.seed and c.duration == base.duration and c.object == base.object
        assert config_feedback(c).kind == mode
        if mode == "ideal":  # the ideal sensor: the encoder's timing, no counts to keep
            timing = ("period", "phase", "latency")
            fb, base_fb = config_feedback(c), config_feedback(base)
            assert [getattr(fb, k) for k in timing] == [getattr(base_fb, k) for k in timing]
        elif mode != "vision_only":  # vision_only reads no joint sensor
            assert dc.replace(config_feedback(c), kind=config_feedback(base).kind) == config_feedback(base)
        assert c.cameras == (base.cameras if mode in ("vision", "vision_only", "fused") else ())
        camera = mode in ("vision", "vision_only", "fused")
        est = c.estimator
        assert est.kind == (kind if camera else "passthrough")
        assert est.fallback == ("hold" if mode == "vision_only" else base.estimator.fallback)
        assert est.base_bias == (mode == "fused")
        assert dc.replace(est, kind=base.estimator.kind, fallback=base.estimator.fallback,
                          base_bias=base.estimator.base_bias) == base.estimator
        coupling = c.controller.coupling
        assert coupling.kind == ("cross" if run == "sync" else "none")
        assert dc.replace(c.controller, coupling=base.controller.coupling) == base.controller
        assert dc.replace(coupling, kind="cross") == base.controller.coupling
        for a, b in zip(c.arms, base.arms):
            assert a.base_error == ((0.0, 0.0, 0.0) if mode == "ideal" else BASE_ERROR)
            assert dc.replace(a, base_error=b.base_error) == b


def test_camera_modes_are_skipped_with_a_reason_without_cameras() -> None:
    configs, skipped = compare_plan(_short())
    assert set(configs) == {(m, r) for m in ("ideal", "encoder") for r in RUNS}
    assert set(skipped) == {f"{m}:{e}" for m in ("vision", "vision_only", "fused") for e in ESTIMATORS}
    assert all("[[sensors]] has no camera" in why for why in skipped.values())


def test_a_camera_mode_whose_config_cannot_validate_is_skipped_with_its_error() -> None:
    # 125 Hz, 16 ms late: the point filter's window holds its frames, the 0.02 s of the dynamics
    # filter's does not (its latency plus its period is 0.024 s)
    base = replace_config(_short(), feedback=dc.replace(config_feedback(_short()), kind="vision"),
                          estimator=dc.replace(_short().estimator, kind="kalman", window=0.02),
                          cameras=(LoopCameraConfig(name="side", rate=125.0, latency=0.016),))
    configs, skipped = compare_plan(base)
    assert ("encoder", "sync") in configs and ("vision:kalman", "sync") in configs
    assert ("vision:dynamics", "sync") not in configs
    assert re.search(r"estimator\.window = 0\.02 s is shorter than sensors\[side\]'s latency",
                     skipped["vision:dynamics"])


def test_compare_refuses_a_config_without_synchronization() -> None:
    nosync = mode_config(_short(), "ideal", "nosync")
    with pytest.raises(ConfigError, match=r"config 'pot_carry_encoder_ideal_nosync' needs "
                       r"controller.coupling kind 'cross' \(it has 'none'\)$"):
        compare_configs(nosync)
    one = dc.replace(nosync, arms=nosync.arms[:1])
    with pytest.raises(ConfigError, match=r"needs two arms \(it has 1: left\) and controller.coupling kind"):
        compare_configs(one)
    with pytest.raises(ConfigError, match="unknown feedback mode 'sonar'; valid: ideal, encoder, vision"):
        mode_config(_short(), "sonar", "sync")


# ------------------------------------------------------------------ a user's columns as data
TWO_CAMERAS = """
[[columns]]
mode = "fused"
sensors = ["side", "side_high"]
estimator = "dynamics"

[[columns]]
mode = "vision_only"
sensors = ["side_high"]
estimator = "kalman"
"""


def _two_cameras() -> ExperimentConfig:
    base = _with_camera(_short())
    high = LoopCameraConfig(name="side_high", rate=62.5, latency=0.016)
    return dc.replace(base, sensors=(*base.sensors, high))


def test_a_columns_entry_is_the_column_its_name_says() -> None:
    """A ``[[columns]]`` entry is the column ``MODE@SENSORS:ESTIMATOR`` of the command line: the same
    configs; ``fused`` on two cameras under the dynamics filter reads the encoder and both cameras,
    in the entry's order, with the base's bias a state of the filter."""
    names = cmp.columns_from_toml(TWO_CAMERAS)
    assert names == ("fused@side+side_high:dynamics", "vision_only@side_high:kalman")
    assert all(Column.parse(n).name == n for n in names)
    base = _two_cameras()
    configs, skipped = compare_plan(base, ("kalman", *names))
    assert not skipped and list(dict.fromkeys(c for c, _ in configs))[-2:] == list(names)
    fused = configs[("fused@side+side_high:dynamics", "sync")]
    assert [(s.kind, s.name) for s in fused.sensors] == [("encoder", "encoder"), ("camera", "side"),
                                                         ("camera", "side_high")]
    assert (fused.estimator.kind, fused.estimator.base_bias) == ("dynamics", True)
    alone = configs[("vision_only@side_high:kalman", "nosync")]
    assert [s.name for s in alone.sensors] == ["side_high"] and alone.controller.coupling.kind == "none"
    assert alone.estimator.fallback == "hold"  # no encoders to fall back on
    assert compare_plan(base, ("kalman", "fused@side+side_high:dynamics", "vision_only@side_high:kalman")
                        ) == (configs, skipped)


@pytest.mark.parametrize(("text", "message"), [
    ('[[columns]]\nmode = "fused"\nsensor = ["side"]\nestimator = "dynamics"',
     r"^cols: columns\[0\]: unknown key 'sensor'; valid: mode, sensors, estimator$"),
    ('title = "mine"\n[[columns]]\nmode = "fused"\nsensors = ["side"]\nestimator = "dynamics"',
     r"^cols: unknown key 'title'; it holds \[\[columns\]\] entries, each with the keys mode, sensors, "
     r"estimator$"),
    ("", r"^cols: no \[\[columns\]\] entry; it holds"),
    ('[[columns]]\nmode = "encoder"\nsensors = ["side"]\nestimator = "dynamics"',
     r"^cols: columns\[0\]: column 'encoder@side:dynamics' must be MODE@SENSOR\[\+SENSOR...\]:ESTIMATOR "
     r"with MODE one of vision, vision_only, fused"),
    ('[[columns]]\nmode = "vision"\nsensors = ["side"]\nestimator = "passthrough"',
     r"^cols: columns\[0\]: column 'vision@side:passthrough' must be .* and ESTIMATOR one of kalman, "
     r"finite_difference, dynamics(, \w+)* \(e\.g\. vision@mocap:dynamics\)$"),
    ('[[columns]]\nmode = "vision"\nsensors = []\nestimator = "kalman"',
     r"^cols: columns\[0\].sensors must be a list of at least one of the config's sensors of points, "
     r"got \[\]$"),
    ('[[columns]]\nmode = "vision"\nsensors = "side"\nestimator = "kalman"',
     r"^cols: columns\[0\].sensors must be a list of at least one .*, got 'side'$"),
    ('[[columns]]\nmode = true\nsensors = ["side"]\nestimator = "kalman"',
     r"^cols: columns\[0\].mode must be a string, got True$"),
    ('[[columns]]\nmode = "vision"\nsensors = ["side"]', r"^cols: columns\[0\]: no key 'estimator'; valid: "),
    ('[[columns]]\nmode = "vision"\nsensors = ["side", "side"]\nestimator = "kalman"',
     r"^cols: columns\[0\].sensors names 'side' twice$"),
    ('[[columns]]\nmode = "vision"\nsensors = ["a,b"]\nestimator = "kalman"',
     r"^cols: columns\[0\].sensors: 'a,b' is no sensor name"),
    ('[[columns]]\nmode = "vision"\nsensors = [" side"]\nestimator = "kalman"',
     r"^cols: columns\[0\].sensors: ' side' is no sensor name"),
    ('[[columns]]\nmode = "vision"\nsensors = ["side"]\nestimator = "kalman"\n' * 2,
     r"^cols: columns\[1\] repeats columns\[0\] \(vision@side:kalman\)$"),
    ("[[columns]\n", r"^cols: not TOML: "),
])
def test_a_bad_columns_file_is_one_line_naming_what_is_valid(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        cmp.columns_from_toml(text, "cols")


def test_a_columns_entry_naming_a_sensor_the_config_has_not_is_refused() -> None:
    names = cmp.columns_from_toml(TWO_CAMERAS.replace('"side_high"]', '"top"]'))
    with pytest.raises(ConfigError, match=r"^column fused@side\+top: 'top' is no sensor of points of "
                       r"\[\[sensors\]\] \(those of the config: side, side_high\)$"):
        compare_plan(_two_cameras(), names)


# ------------------------------------------------------------------ compare.json and the reports
def test_compare_json_layout(compared: tuple[Path, cmp.CompareResult]) -> None:
    out, res = compared
    doc = json.loads((out / "compare.json").read_text())
    assert list(doc) == ["modes", "per_seed", "seeds", "windows", "config", "skipped", "status", "versions",
                         "provenance", "counterfactuals", "headline", "claims"]
    assert doc["seeds"] == [0] and doc["windows"] == {"transient_s": 0.5}  # 5 / Λ, Λ = 10 1/s
    assert doc["counterfactuals"] == {}  # nothing stopped: nothing to attribute
    assert doc["versions"] == json.loads(json.dumps(versions()))
    assert list(doc["modes"]) == ["ideal", "encoder"] and list(doc["status"]) == ["ideal", "encoder"]
    for mode in ("ideal", "encoder"):
        assert list(doc["modes"][mode]) == ["sync", "nosync"]
        for run in RUNS:
            metrics = doc["modes"][mode][run]
            assert set(metrics) == EXPECTED_METRICS
            assert all(isinstance(v, (int, float)) and math.isfinite(v) for v in metrics.values())
            assert set(doc["status"][mode][run]) == {"status", "message", "wall_s", "t_end", "lost_points",
                                                     "base_error"}
            assert doc["per_seed"][mode][run] == [metrics]  # one seed: its values are the means
            assert doc["status"][mode][run]["t_end"] == pytest.approx(1.5)
            assert doc["status"][mode][run]["lost_points"] == []
            expect = [0.0, 0.0, 0.0] if mode == "ideal" else [5.0, -2.0, 0.3]  # the hand-measured bases
            assert all(e == pytest.approx(expect) for e in doc["status"][mode][run]["base_error"].values())
            assert doc["status"][mode][run]["status"] == "ok"
    assert set(doc["skipped"]) == {f"{m}:{e}" for m in ("vision", "vision_only", "fused") for e in ESTIMATORS}
    assert from_dict(ExperimentConfig, doc["config"]) == _with_base_error(_short())
    assert doc == json.loads(json.dumps(res.document))


def test_compare_numbers_follow_from_the_runs(compared: tuple[Path, cmp.CompareResult]) -> None:
    doc = compared[1].document
    ideal, enc = doc["modes"]["ideal"], doc["modes"]["encoder"]
    # The true state is what the ideal controller acts on: its velocity estimate is exact.
    assert ideal["sync"]["rms_velocity_estimate_error_m_per_s"] == 0.0
    assert enc["sync"]["rms_velocity_estimate_error_m_per_s"] > 1e-4  # quantized, filtered rates
    # Synchronization: the case study's ~0.66 mm against ~9 mm without (1.5 s of the carry).
    assert ideal["sync"]["max_abs_sync_error_m"] < 1e-3 < 5e-3 < ideal["nosync"]["max_abs_sync_error_m"]
    # The encoders' hand-measured bases, both off by (5, -2) mm and 0.3 deg: the translation is
    # common to both arms, but the heading turns each arm's believed frame about its own base, so
    # the arms synchronize believed positions that differ by a few mm (measured 3.18 mm).
    assert enc["sync"]["max_abs_sync_error_m"] == pytest.approx(3.18e-3, rel=0.05)
    assert enc["nosync"]["max_abs_sync_error_m"] > 2 * enc["sync"]["max_abs_sync_error_m"]
    assert ideal["sync"]["grasp_held"] == enc["sync"]["grasp_held"] == 1.0
    assert enc["sync"]["chatter_tv_Nm_per_s"] > 20 * ideal["sync"]["chatter_tv_Nm_per_s"]


def test_every_mode_and_metric_is_in_the_reports(compared: tuple[Path, cmp.CompareResult]) -> None:
    out, res = compared
    doc, base = res.document, _with_base_error(_short())
    md = (out / "compare.md").read_text()
    page = (out / "report.html").read_text()
    rows = all_metrics(base, document_rows(doc, compare_configs(base)))
    worst = {"chatter_tv_Nm_per_s", "chatter_hf_share_pct", "s_zero_crossings_per_s",
             "rms_velocity_estimate_error_m_per_s", "final_beta_eps_int_m"}  # the table shows each arm's own
    assert {r.name for r in rows} == EXPECTED_METRICS - worst | {"points_lost"}
    for r in rows:
        assert r.label.replace("|", "\\|") in md and html.escape(r.label) in page
    for name in EXPECTED_METRICS:  # every key of compare.json, named where a reader meets it
        assert f"`{name}`" in md or name in md
        assert name in page
    for mode in doc["modes"]:
        for run in RUNS:
            assert f"{mode} {run}" in md
        assert f">{mode}<" in page
    for mode in doc["skipped"]:
        assert f"`{mode}`" in md and f"<code>{mode}</code>" in page
    assert "## What synchronization buys" in md and '<h2 id="buys">What synchronization buys</h2>' in page
    figures = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert figures == ["pot_error", "sync_error", "sync_integral", "theta_hat", "torque", "tracking_error",
                       "velocity_estimate_error"]  # the lumped pot: no internal force; no camera
    assert page.count('src="data:image/png;base64,') == len(figures)
    for stem in figures:  # each linked beside its embedded copy, and in the provenance
        assert page.count(f'href="figures/{stem}.png"') == 2
    _check_html(page)
    assert sorted(p.name for p in (out / "configs").iterdir()) == [
        "encoder_nosync.toml", "encoder_sync.toml", "ideal_nosync.toml", "ideal_sync.toml"]
    assert loads_config((out / "configs" / "encoder_nosync.toml").read_text()) == mode_config(
        base, "encoder", "nosync")


class _TagBalance(HTMLParser):
    VOID = {"meta", "img", "br", "hr", "link", "source", "input"}

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []

    def handle_starttag(self, tag: str, attrs: object) -> None:
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag: str) -> None:
        assert self.stack and self.stack[-1] == tag, (tag, self.stack[-5:])
        self.stack.pop()


def _check_html(page: str) -> None:
    """Every element of the report is closed in order, and nothing is fetched from elsewhere."""
    p = _TagBalance()
    p.feed(page)
    p.close()
    assert p.stack == []
    assert not re.search(r'(src|href)="(https?:|//)', page)


def test_terminal_table_side_by_side(compared: tuple[Path, cmp.CompareResult]) -> None:
    res = compared[1]
    lines = res.table.splitlines()
    assert all(len(line) <= 100 for line in lines), max(lines, key=len)
    assert res.document["headline"][0] in " ".join(res.table.split())  # the headline, wrapped
    header = next(i for i, line in enumerate(lines) if line.split() == ["ideal", "encoder"])
    assert lines[header + 1].split() == ["sync", "nosync", "sync", "nosync"]
    assert lines[header + 2].split() == ["status", "ok", "ok", "ok", "ok"]
    row = next(line for line in lines if line.startswith("sync RMS, steady [mm]"))
    values = [float(v.rstrip("*")) for v in row.split()[-4:]]
    doc = res.document
    expect = [1e3 * doc["modes"][m][r]["rms_sync_error_steady_m"] for m in ("ideal", "encoder") for r in RUNS]
    assert values == pytest.approx(expect, abs=0.005)  # two decimals
    assert row.split()[-2].endswith("*") and not row.split()[-4].endswith("*")  # encoder sync; never ideal
    text = res.table
    assert text.index("Ranked by the RMS synchronization error") < text.index("Key metrics") < text.index(
        "Modes (each with")  # the criterion, the headline and the key table before the mode prose
    skipped = ", ".join(f"{m}:{e}" for m in ("vision", "vision_only", "fused") for e in ESTIMATORS)
    assert f"skipped {skipped}: " in " ".join(res.table.split())  # wrapped at 100 columns


def test_a_run_that_fails_is_a_row_and_the_comparison_goes_on() -> None:
    base = _short()
    ok = run_configs({("ideal", r): mode_config(base, "ideal", r) for r in RUNS}, workers=1)
    outcomes = {**ok, ("encoder", "sync"): RunOutcome(None, "error", "scene exploded", 0.1),
                ("encoder", "nosync"): ok[("ideal", "nosync")]}
    doc = compare_document(base, outcomes, {})
    assert doc["modes"]["encoder"]["sync"] == {}
    assert doc["status"]["encoder"]["sync"] == {"status": "error", "message": "scene exploded", "wall_s": 0.1}
    rows = document_rows(doc, compare_configs(base))
    assert "encoder sync: error: scene exploded" in text_report(doc, rows, base)
    assert "encoder sync: error: scene exploded" in markdown_report(doc, rows, base)
    assert "scene exploded" in html_report(doc, rows, base)


# ------------------------------------------------------------------ the command
def _cli_config(tmp_path: Path, text: str = SHORT) -> str:
    p = tmp_path / "short.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.slow  # two comparisons through the command, 8 s of CPU: the in-process row test above is fast
def test_diverging_runs_are_rows_and_exit_3(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 10-bit encoders: the rates by difference jump by 6 rad/s per count, the torque past 60 N m at
    # once; the ideal runs never see the encoders.
    text = SHORT.replace("counts_per_rev = 524288", "counts_per_rev = 1024").replace(
        'model = "planar3"', 'model = "planar3"\ntorque_limit = 60.0')
    out = tmp_path / "cmp"
    args = ["compare", _cli_config(tmp_path, text), "--out", str(out), "--workers", "1"]
    assert main(args) == 3  # a run stopped: what it computed is written
    doc = json.loads((out / "compare.json").read_text())
    for run in RUNS:
        assert doc["status"]["ideal"][run]["status"] == "ok"
        s = doc["status"]["encoder"][run]
        assert s["status"] == "diverged"
        assert re.match(r"stopped at t = 0\.0\d+ s: runaway torque", s["message"])
        assert "max_abs_sync_error_m" in doc["modes"]["encoder"][run]  # what it recorded
    captured = capsys.readouterr()
    assert "encoder sync: diverged: stopped at t = 0.0" in captured.out
    assert "some runs stopped" in captured.err and "--allow-stopped makes it 0" in captured.err
    assert "encoder sync: diverged: stopped at t = " in (out / "compare.md").read_text()
    assert main([*args, "--force", "--allow-stopped"]) == 0
    assert json.loads((out / "compare.json").read_text())["modes"] == doc["modes"]


@pytest.fixture()
def no_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any run the command would start fails the test: refusals come before the work."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a run started")

    monkeypatch.setattr(cmp, "run_configs", refuse)


@pytest.mark.usefixtures("no_runs")
def test_existing_output_is_refused_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    assert main(["compare", _cli_config(tmp_path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already exists and is not empty" in err[0]
    assert [p.name for p in out.iterdir()] == ["precious.txt"]
    assert main(["compare", _cli_config(tmp_path), "--out", str(out), "--force", "--quiet"]) == 2
    assert "also holds precious.txt" in capsys.readouterr().err


def test_camera_without_video_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", _cli_config(tmp_path), "--out", str(out), "--camera", "side"]) == 2
    assert "--camera chooses the camera of the video: it needs --video" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.usefixtures("no_runs")
def test_a_bad_columns_file_is_refused_before_any_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    out = tmp_path / "cmp"
    cols = tmp_path / "cols.toml"
    cols.write_text(TWO_CAMERAS.replace("estimator = \"kalman\"", "estimator = \"kalman\"\nq = 2.0"))
    assert main(["compare", _cli_config(tmp_path), "--out", str(out), "--columns", str(cols)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"visionsync compare: error: --columns {cols}: columns[1]: unknown key 'q'; valid: mode, "
                   "sensors, estimator"]
    missing = tmp_path / "no"
    assert main(["compare", _cli_config(tmp_path), "--out", str(out), "--columns", str(missing)]) == 2
    assert f"columns file '{missing}' does not exist" in capsys.readouterr().err
    cols.write_bytes(b"[[columns]]\nmode = \"vision\xff\"\n")
    assert main(["compare", _cli_config(tmp_path), "--out", str(out), "--columns", str(cols)]) == 2
    assert f"columns file '{cols}' is not UTF-8 text: byte 0xff on line 2" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.usefixtures("no_runs")
def test_an_unknown_video_camera_is_refused_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", _cli_config(tmp_path), "--out", str(out), "--video", "--camera", "nope"]) == 2
    assert re.search(r"unknown camera 'nope'.*available.*side", capsys.readouterr().err)
    assert not out.exists()


@pytest.mark.parametrize("workers", ["0", "-1", "two"])
def test_workers_must_be_a_positive_integer(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            workers: str) -> None:
    out = tmp_path / "cmp"
    with pytest.raises(SystemExit) as exc:
        main(["compare", _cli_config(tmp_path), "--out", str(out), "--workers", workers])
    assert exc.value.code == 2 and "--workers" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow  # two comparisons through the command, 6 s of CPU; the refusals above are fast
def test_force_replaces_a_previous_comparison(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cmp"
    args = ["compare", _cli_config(tmp_path), "--out", str(out), "--quiet", "--workers", "1"]
    assert main(args) == 0
    first = json.loads((out / "compare.json").read_text())
    assert main(args) == 2
    assert main([*args, "--force"]) == 0
    again = json.loads((out / "compare.json").read_text())
    assert again["modes"] == first["modes"]  # same config, same seed: the same numbers, bit for bit
    assert not list(tmp_path.glob(".cmp.*"))


@pytest.mark.slow
def test_the_pool_gives_the_numbers_of_one_process(compared: tuple[Path, cmp.CompareResult],
                                                   tmp_path: Path) -> None:
    pooled = run_compare(_with_base_error(_short()), tmp_path / "pooled", workers=2)
    assert pooled.document["modes"] == compared[1].document["modes"]


# ------------------------------------------------------------------ the camera modes, once wired
@pytest.mark.slow
@pytest.mark.render
def test_camera_modes_run_by_config_alone(tmp_path: Path, gl: str) -> None:
    base = _with_camera(_short())
    why = camera_loop_missing(mode_config(base, "vision", "sync"))
    if why is not None:
        pytest.skip(f"camera loop absent in this checkout: {why}")
    res = run_compare(base, tmp_path / "cmp", workers=2, video=True)
    doc = res.document
    for mode in [c.name for c in columns(ESTIMATORS) if c.estimator]:
        if mode in doc["skipped"]:
            continue
        for run in RUNS:
            assert "frames_lost" in doc["modes"][mode][run]
    assert res.video is not None and res.video.stat().st_size > 0


# ------------------------------------------------------------------ the video
@pytest.mark.render
def test_estimate_ellipse_is_drawn_at_its_projected_size(gl: str) -> None:
    import mujoco

    from visionsync.comparison.drawing import ESTIMATE_BGR, draw_estimates
    from visionsync.geometry.camera import CameraModel
    from visionsync.rendering.render import CameraRenderer, RenderSettings
    from visionsync.sim.scene import Scene

    plant = Scene("pot_carry_vertical", ("left", "right"))
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    cam = CameraModel.from_mujoco(m, d, "side", 640, 480)
    with CameraRenderer(m, "side", RenderSettings(width=640, height=480)) as r:
        frame = r.render(d).copy()
    p = d.site_xpos[plant.arms["left"].sites["ee"]].copy()
    sigma = 0.01  # [m]: 3 sigma along the camera's image x axis, half that along its y axis
    ex, ey = cam.R_world_cam[:, 0], cam.R_world_cam[:, 1]
    cov = sigma**2 * np.outer(ex, ex) + (0.5 * sigma) ** 2 * np.outer(ey, ey)
    with_cov = draw_estimates(frame, cam, {"left/ee": (p, cov)}, n_sigma=3.0)
    without = draw_estimates(frame, cam, {"left/ee": (p, None)}, n_sigma=3.0)
    assert with_cov.shape == frame.shape and not np.shares_memory(with_cov, frame)
    ellipse = np.argwhere(np.abs(with_cov.astype(int) - without).sum(axis=2) > 60)  # its pixels only
    colour = np.array(ESTIMATE_BGR[::-1])
    assert np.abs(with_cov[tuple(ellipse.T)].astype(int) - colour).sum(axis=1).min() < 60
    uv = cam.project(p[None])[0]
    depth = float(cam.world_to_cam(p[None])[0, 2])
    a = cam.K[0, 0] * 3 * sigma / depth  # the semi-major axis [px] of a pinhole, fronto-parallel
    assert a > 10  # large enough that 1.5 px of anti-aliasing is a small part
    assert np.abs(ellipse[:, 1] - uv[0]).max() == pytest.approx(a, abs=1.5)
    assert np.abs(ellipse[:, 0] - uv[1]).max() == pytest.approx(0.5 * a, abs=1.5)


@pytest.mark.slow  # a run and 91 rendered, drawn and encoded frames (6 s of CPU); the drawing tests are fast
@pytest.mark.render
def test_video_replays_the_run_at_the_camera_rate(tmp_path: Path, gl: str) -> None:
    from visionsync.comparison.video import write_compare_video

    base = _short()
    outcome = run_configs({("encoder", "sync"): mode_config(base, "encoder", "sync")}, workers=1)
    result = outcome[("encoder", "sync")].result
    assert result is not None
    path = write_compare_video(result, tmp_path / "video.mp4", "encoder")
    import cv2

    cap = cv2.VideoCapture(str(path))
    frames = 0
    while cap.read()[0]:
        frames += 1
    assert frames == int(base.duration * 60) + 1  # the scene's camera at 60 frames/s, both ends
    assert b"avc1" in path.read_bytes()[:100_000]  # H.264: plays in browsers


def test_dumped_configs_round_trip(compared: tuple[Path, cmp.CompareResult]) -> None:
    out = compared[0]
    for p in (out / "configs").iterdir():
        cfg = loads_config(p.read_text())
        assert dumps_config(cfg) == p.read_text()


def test_position_covariance_of_each_filter_layout() -> None:
    from visionsync.comparison.video import position_covariance

    P = np.arange(16.0).reshape(4, 4)  # PointKalman cv: [x, x', y, y']
    assert position_covariance(P).tolist() == [[0.0, 2.0], [8.0, 10.0]]
    P6 = np.arange(36.0).reshape(6, 6)  # ca: [x, x', x'', y, y', y'']
    assert position_covariance(P6).tolist() == [[0.0, 3.0], [18.0, 21.0]]
    assert position_covariance(np.diag([4e-8, 1.0, 2.0])).tolist() == [[4e-8, 0.0], [0.0, 4e-8]]  # fused


@pytest.mark.render
def test_frame_hook_draws_the_filter_it_reads_without_changing_it(tmp_path: Path, gl: str) -> None:
    import mujoco

    from visionsync.comparison.video import FrameDrawer
    from visionsync.estimation.arm import CameraArmEstimator
    from visionsync.estimation.kalman import PointKalman
    from visionsync.geometry.base_pose import BasePose
    from visionsync.geometry.camera import CameraModel
    from visionsync.measurements import PointMeasurement
    from visionsync.perception.markers import MarkerLayout
    from visionsync.rendering.render import CameraRenderer, RenderSettings
    from visionsync.sim.scene import Scene

    plant = Scene("pot_carry_vertical", ("left", "right"))
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "left/base")
    est = CameraArmEstimator("left", BasePose(d.site_xmat[base].reshape(3, 3), d.site_xpos[base]),
                             lambda: PointKalman("cv", q=1.0, sigma=2e-4))
    ee = d.site_xpos[plant.arms["left"].sites["ee"]]
    for k in range(5):
        est.update(PointMeasurement(k / 60, "side", "left/ee", tuple(ee), 2e-4))
    before = est.filters["left/ee"].predict_to(0.1, cov=True)
    cam = CameraModel.from_mujoco(m, d, "side", 640, 480)
    with CameraRenderer(m, "side", RenderSettings(width=640, height=480)) as r:
        grey = r.render(d).mean(axis=2).astype(np.uint8)
    drawer = FrameDrawer(tmp_path / "v.mp4", 60.0, MarkerLayout(m, d), d, {"left": base}, {"left": est},
                         "vision sync")
    for k in range(3):
        drawer(0.1 + k / 60, grey, cam, [], ())
    drawer.close()
    after = est.filters["left/ee"].predict_to(0.1, cov=True)
    assert before is not None and after is not None
    assert np.array_equal(before.p, after.p) and np.array_equal(before.P, after.P)  # only read
    assert drawer.frames == 3 and (tmp_path / "v.mp4").stat().st_size > 0
    assert drawer.magnify is not None and drawer.magnify >= 1.0


@pytest.mark.slow
def test_the_terminal_says_each_run_once_and_the_loops_in_one_line(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """A progress line per finished run (stderr is no terminal here), none of the INFO lines every
    run's worker would repeat (the loop it took: the welded pot runs on the Python loop), and one
    summary of the loops; the headline and the key table before the mode lines."""
    caplog.set_level(logging.INFO)  # what the command's own INFO would be; the workers log at it too
    text = SHORT.replace('scene = "pot_carry_vertical"', 'scene = "pot_carry_coupled_vertical"')
    assert text != SHORT
    out = tmp_path / "cmp"
    assert main(["compare", _cli_config(tmp_path, text), "--out", str(out), "--workers", "2"]) == 0
    captured = capfd.readouterr()
    lines = captured.err.splitlines()
    done = [ln for ln in lines if ln.startswith("compare: run ")]
    assert sorted(int(ln.split()[2].split("/")[0]) for ln in done) == [1, 2, 3, 4]
    line = r"compare: run \d/4 done: (ideal|encoder) (sync|nosync) \(seed 0\): ok, [\d.]+ s$"
    assert all(re.match(line, ln) for ln in done), done
    assert not [ln for ln in lines if ln.startswith("INFO ")]  # the workers' (this process's: caplog)
    parent = [r.getMessage() for r in caplog.records if r.levelname == "INFO"]
    assert not [m for m in parent if "the Python loop (timing.hot_path = 'auto'" in m]  # folded
    (summary,) = [m for m in parent if " runs: " in m]
    assert summary.startswith("compare: 4 runs: 4 on the Python loop (a coupled pot scene (its grasp forces "
                              "are recorded by the Python loop): 4); the report in ")
    assert captured.out.index("Ranked by") < captured.out.index("Key metrics") < captured.out.index("Modes (")


def test_the_steady_part_starts_where_declared_or_five_time_constants_in() -> None:
    base = _short()  # Λ = 10 1/s, 1.5 s
    assert cmp.check_transient(base, None) == pytest.approx(0.5)
    assert cmp.transient_source(base, None) == "5 / λ_min(Λ), five time constants of the tracking loop"
    assert cmp.check_transient(base, 0.8) == 0.8
    assert cmp.transient_source(base, 0.8) == "declared (--transient)"
    short = dc.replace(base, duration=0.3)  # the default does not fit: half the run
    assert cmp.check_transient(short, None) == pytest.approx(0.15)
    assert cmp.transient_source(short, None) == ("half the run: 5 / λ_min(Λ) = 0.5 s is not shorter than the "
                                                 "0.3 s run")
    for bad in (0.3, 0.0, -1.0, math.inf):  # declared: refused
        with pytest.raises(ConfigError, match=r"^the steady part must start inside the run "
                           r"\(0 < t < duration = 0\.3 s\): --transient "):
            cmp.check_transient(short, bad)
