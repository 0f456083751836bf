"""The fast sensing mode's validation against rendering (visionsync.sweep.validate_fast): what a point
is, how a row is judged, and the warning a sweep gives on a point out of tolerance."""

from __future__ import annotations

import dataclasses as dc
import json
import logging
import math
from pathlib import Path
from typing import Any

import pytest

from visionsync.config import ExperimentConfig, LoopCameraConfig, replace_config
from visionsync.presets import load_preset
from visionsync.sweep.fast_check import check_fast_points, point_signature
from visionsync.sweep.validate_fast import TARGET_LINES, _judge, points, summary_table


def _fast() -> ExperimentConfig:
    base = load_preset("pot_carry_vision")
    cams = tuple(dc.replace(c, sensing="fast") for c in base.cameras)
    return replace_config(base, scene="pot_carry_vertical", sensors=(base.sensors[0], *cams),
                          estimator=dc.replace(base.estimator, kind="dynamics"))


def test_a_point_is_its_config_whatever_its_seed_sensing_and_estimator() -> None:
    cfg = _fast()
    sig = point_signature(cfg)
    def cams(**kw: Any) -> ExperimentConfig:
        return replace_config(cfg, sensors=tuple(dc.replace(s, **kw) if isinstance(s, LoopCameraConfig) else s
                                                 for s in cfg.sensors))

    rendered = cams(sensing="rendered")
    assert point_signature(dc.replace(cfg, seed=7, name="x")) == sig
    assert point_signature(rendered) == sig
    assert point_signature(replace_config(cfg, estimator=dc.replace(cfg.estimator, kind="kalman"))) == sig
    assert point_signature(cams(latency=0.05)) != sig


def test_a_camera_model_file_is_known_by_its_place_in_the_calibration_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two checkouts at different paths name the same calibration file: one signature, so that the
    shipped table's rows apply on every machine."""
    from visionsync import paths

    cfg = _fast()
    sigs = []
    for root in ("a", "b"):
        cal = tmp_path / root / "calibration"
        cal.mkdir(parents=True)
        (cal / "lens.yaml").write_text("x")
        monkeypatch.setattr(paths, "CALIBRATION_DIR", cal)
        cams = tuple(dc.replace(c, model=str(cal / "lens.yaml")) if isinstance(c, LoopCameraConfig) else c
                     for c in cfg.sensors)
        sigs.append(point_signature(dc.replace(cfg, sensors=cams)))
    assert sigs[0] == sigs[1]
    assert sigs[0] != point_signature(cfg)


def _row(rendered: list[tuple[str, float]], fast: list[tuple[str, float]]) -> dict[str, Any]:
    def runs(rs: list[tuple[str, float]]) -> list[dict[str, Any]]:
        return [{"seed": i, "status": s, "max_sync_mm": v} for i, (s, v) in enumerate(rs)]

    return _judge({"line": "l", "estimator": "dynamics", "signature": "s", "rendered": runs(rendered),
                   "fast": runs(fast)})


def test_a_row_is_within_tolerance_by_its_means_or_by_both_stopping() -> None:
    r = _row([("ok", 1.0)], [("ok", 1.1), ("ok", 1.2), ("ok", 1.15)])
    assert r["fast_mean_mm"] == pytest.approx(1.15) and r["ratio"] == pytest.approx(1.15) and r["within"]
    r = _row([("ok", 1.0)], [("ok", 1.3), ("ok", 1.3), ("ok", 1.2)])
    assert r["ratio"] == pytest.approx(1.2667, abs=1e-4) and not r["within"]
    r = _row([("diverged", 50.0)], [("diverged", 9.0)] * 3)
    assert math.isnan(r["ratio"]) and r["within"]
    r = _row([("ok", 1.0)], [("ok", 1.0), ("diverged", 9.0), ("ok", 1.0)])
    assert r["fast_stopped"] == 1 and not r["within"]
    assert "1.000 (1 of 3 stop)" in summary_table([r])


def test_a_row_is_covered_where_the_rendered_mean_is_a_draw_the_fast_runs_make() -> None:
    """One rendered run against fast seeds 0.6, 0.7, 0.8 (s_f = 0.1): covered within
    3 x 0.1 x sqrt(1 + 1/3) = 0.346 of their mean 0.7, so 1.0 (ratio 0.7, out of tolerance) is
    covered and 1.1 is not; a fast mode that stops where rendering holds covers nothing."""
    r = _row([("ok", 1.0)], [("ok", 0.6), ("ok", 0.7), ("ok", 0.8)])
    assert not r["within"] and r["covered"] and r["fast_sd_mm"] == pytest.approx(0.1)
    assert not _row([("ok", 1.1)], [("ok", 0.6), ("ok", 0.7), ("ok", 0.8)])["covered"]
    assert not _row([("ok", 1.0)], [("diverged", 9.0)] * 3)["covered"]
    assert "| **no** | yes |" in summary_table([r])


def test_every_study_line_with_fast_sensing_and_the_targets_are_points() -> None:
    pts = points()
    lines = {p.line.split(":")[0] for p in pts}
    assert {"camera_latency", "camera_rate", "vision_noise", "occlusion", "boundary_layer"} <= lines
    assert set(TARGET_LINES) <= {p.line for p in pts}
    assert len({point_signature(p.config) for p in pts}) == len(pts)


def test_a_sweep_on_a_point_out_of_tolerance_warns_naming_the_line(tmp_path: Path,
                                                                 caplog: pytest.LogCaptureFixture) -> None:
    cfg = _fast()
    table = tmp_path / "fast_validation.json"
    row = {"signature": point_signature(cfg), "estimator": "dynamics", "within": False, "ratio": 1.42,
           "line": "camera_latency: sensors.side.latency=0.05"}
    table.write_text(json.dumps({"rows": [row]}))
    with caplog.at_level(logging.WARNING):
        out = check_fast_points([cfg, cfg], table)
    assert len(out) == 1 and out[0].startswith(
        "fast sensing is out of tolerance on line 'camera_latency: sensors.side.latency=0.05' with the "
        "dynamics estimator (fast / rendered = 1.42 of the largest synchronization error")
    ok = replace_config(cfg, estimator=dc.replace(cfg.estimator, kind="kalman"))
    assert check_fast_points([ok], table) == []  # not in the table: nothing said
