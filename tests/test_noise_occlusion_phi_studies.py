"""The vision-noise, occlusion and boundary-layer studies: specs that validate and expand to their
stated sizes, the analysis functions on constructed rows, and quick variants that run and report
numbers measured in their rows."""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from visionsync.sweep.run import run_sweep
from visionsync.sweep.spec import expand
from visionsync.sweep.studies import STUDIES, get_study
from visionsync.sweep.studies import boundary_layer as bl
from visionsync.sweep.studies import occlusion as oc
from visionsync.sweep.studies import vision_noise as vn
from visionsync.sweep.studies.base import StudyReport

NAMES = ["vision_noise", "occlusion", "boundary_layer"]


@functools.cache
def _full(spec: Callable[[bool], Any]) -> tuple[Any, ...]:
    """A study's full spec expanded once per process (each case validated as it expands: 17 ms a
    case here), for the tests below that read it; nothing changes a case."""
    return tuple(expand(spec(False)))


# --------------------------------------------------------------------------- specs
def test_specs_validate_and_expand_to_their_sizes() -> None:
    for name in NAMES:
        s = get_study(name)
        assert s.name in STUDIES and s.title and s.summary
        quick = expand(s.spec(True))
        assert 0 < len(quick) <= 16
        assert all(c.config.duration == 1.0 for c in quick)
    # vision noise: 2 estimators x (4 rendered noise levels + 6 fast ones + 3 camera models of the
    # lens), 2 seeds; quick: 2 levels x (rendered, fast) + 3 models, fused, 1 seed
    assert len(_full(vn.spec)) == 2 * (4 + 6 + 3) * 2
    assert len(expand(vn.spec(True))) == 2 * 2 + 3
    # occlusion: 2 estimators x (one camera: 1 reference + 3 fallbacks x 6 durations; two cameras:
    # 1 reference + stop x 6 durations), 2 seeds; quick: vision, encoder and stop, 2 durations
    assert len(_full(oc.spec)) == 2 * ((1 + 3 * 6) + (1 + 6)) * 2
    assert len(expand(oc.spec(True))) == (1 + 2 * 2) + (1 + 2)
    # boundary layer: none + 3 gains x (sign + 9 thicknesses), 3 seeds; quick: none + sign + 2
    assert len(expand(bl.spec(False))) == (1 + 3 * (1 + 9)) * 3
    assert len(expand(bl.spec(True))) == 1 + 1 + 2


def test_vision_noise_cases_are_what_they_say() -> None:
    cases = _full(vn.spec)
    parts = {vn.part_of(c.params) for c in cases}
    assert parts == {(p, s, v) for p, s in (("noise", "rendered"), ("noise", "fast"), ("lens", "fast"))
                     for v in vn.VARIANTS}
    for c in cases:
        cam = c.config.cameras[0]
        part, sensing, _ = vn.part_of(c.params) or ("?", "?", "?")
        assert cam.sensing == sensing and c.config.scene == "pot_carry_vertical"
        if part == "noise":
            assert cam.model == "truth" and not cam.distorted
        else:
            assert cam.pixel_noise == 0.0 and tuple(cam.distortion) == vn.LENS
            named = cam.model if cam.model in ("truth", "pinhole") else "calibration"
            assert vn.model_of(c.params) == named
            if vn.model_of(c.params) == "calibration":
                assert Path(cam.model).name == vn.CALIBRATION_FILE and Path(cam.model).is_file()


def test_occlusion_cases_have_one_or_two_cameras_and_the_plate_on_side() -> None:
    side = None
    for c in _full(oc.spec):
        cfg = c.config
        names = [cam.name for cam in cfg.cameras]
        assert names in (["side"], ["side", "side_high"])
        assert c.params[oc.CAMS] == "+".join(["encoder", *names])  # the sensor list by its names
        assert all(cam.sensing == "fast" and cam.frame_loss == 0.0 for cam in cfg.cameras)
        side = side or cfg.cameras[0]
        assert cfg.cameras[0] == side  # the same `side` with one camera or two
        assert cfg.occluder is not None and cfg.occluder.camera == "side"
        if cfg.occluder.start >= cfg.duration:  # the reference: the plate never enters
            assert cfg.estimator.fallback == "encoder"
        elif len(names) == 2:  # two cameras: the stop case says if any fallback acts
            assert cfg.estimator.fallback in oc.FALLBACKS_TWO


# --------------------------------------------------------------------------- analysis
def _row(status: str = "ok", held: float = 1.0, message: str = "", **params: Any) -> dict[str, Any]:
    return {"status": status, "message": message, "seed": params.pop("seed", 0), "params": params,
            "metrics": {"grasp_held": held}}


def test_classify_outcomes() -> None:
    assert oc.classify(_row("stopped"), True) == "stopped"
    assert oc.classify(_row("diverged", held=0.0), True) == "diverged"
    assert oc.classify(_row("error"), None) == "failed"
    assert oc.classify(_row("failed"), None) == "failed"
    assert oc.classify(_row(held=0.0), True) == "dropped"
    assert oc.classify(_row(), True) == "fallback"
    assert oc.classify(_row(), False) == "tracking"
    assert oc.classify(_row(), None) == "completes"


def test_outcomes_read_the_loss_from_the_stop_case_of_the_same_occlusion_and_seed() -> None:
    msg = "stopped at t = 2.2500 s: arm 'left': point 'left/ee' lost at t = 2.2500 s (coasted 0.2500 s)"
    common = {oc.BIAS: False, oc.VEL: "encoder", oc.CAMS: "encoder+side", oc.START: 2.0}
    rows = [
        _row(**common, **{oc.DUR: 0.5, oc.FALLBACK: "encoder"}),
        _row(**common, **{oc.DUR: 0.5, oc.FALLBACK: "hold"}, held=0.0),
        _row("stopped", message=msg, **common, **{oc.DUR: 0.5, oc.FALLBACK: "stop"}),
        _row(**common, **{oc.DUR: 0.1, oc.FALLBACK: "encoder"}),
        _row(**common, **{oc.DUR: 0.1, oc.FALLBACK: "stop"}),
        _row(**common, **{oc.DUR: 0.5, oc.FALLBACK: "encoder"}, seed=1),  # no stop case of seed 1
        _row(**{**common, oc.CAMS: "encoder+side+side_high"}, **{oc.DUR: 0.5, oc.FALLBACK: "encoder"}),  # two
    ]
    assert oc.outcomes(rows) == ["fallback", "dropped", "stopped", "tracking", "tracking", "completes",
                                 "completes"]
    assert oc.lost_at(rows[2]) == 2.25
    assert oc.lost_at(rows[0]) is None
    assert oc.lost_at(_row("stopped", message="stopped at t = 1 s: runaway torque")) is None


def test_tradeoff_window_interpolates_in_log_phi() -> None:
    phi = [0.01, 0.1, 1.0, 10.0]
    # ratio reaches 5 halfway (in log) from 0.1 to 1; tracking +20 % a quarter of the way from 1 to 10
    to = bl.tradeoff(phi, [1.0, 3.0, 7.0, 9.0], [0.0, 0.0, 0.1, 0.5])
    assert to["phi_tv"] == pytest.approx(math.sqrt(0.1), rel=1e-12)
    assert to["phi_track"] == pytest.approx(10.0**0.25, rel=1e-12)
    assert to["window"] == pytest.approx([math.sqrt(0.1), 10.0**0.25], rel=1e-12)
    assert to["grid"] == [1.0]
    # tracking never reaches +20 %: the window runs to the grid's end
    to = bl.tradeoff(phi, [1.0, 3.0, 7.0, 9.0], [0.0, 0.0, 0.1, 0.15])
    assert to["phi_track"] is None and to["window"] == pytest.approx([math.sqrt(0.1), 10.0])
    assert to["grid"] == [1.0, 10.0]


def test_tradeoff_reports_no_window_when_the_bounds_do_not_meet() -> None:
    phi = [0.01, 0.1, 1.0, 10.0]
    # TV drops 5x only at 1.0, tracking is +20 % from 0.1: no window
    to = bl.tradeoff(phi, [1.0, 2.0, 5.0, 9.0], [0.0, 0.2, 0.4, 0.6])
    assert (to["phi_tv"], to["phi_track"], to["window"], to["grid"]) == (
        pytest.approx(1.0),
        pytest.approx(0.1),
        None,
        [],
    )
    # TV never drops 5x
    to = bl.tradeoff(phi, [1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 0.0])
    assert to == {"phi_tv": None, "phi_track": None, "window": None, "grid": []}
    # a run that did not finish ends the search and meets nothing
    to = bl.tradeoff(phi, [1.0, math.nan, 9.0, 9.0], [0.0, math.nan, 0.0, 0.0])
    assert to["phi_tv"] is None and to["window"] is None and to["grid"] == [1.0, 10.0]


def test_worst_arm_and_row_parts() -> None:
    row = {"metrics": {"rms_tracking_error_left_m": 0.01, "rms_tracking_error_right_m": 0.02,
                       "rms_tracking_error_right_deg": 5.0, "max_abs_tracking_error_left_m": 0.5}}
    assert vn.worst_arm(row) == 0.02
    assert vn.worst_arm(row, "max_abs_tracking_error") == 0.5
    assert math.isnan(vn.worst_arm({"metrics": {}}))
    fused = {vn.BIAS: True, vn.VEL: "filter", vn.SENS: "fast"}
    assert vn.part_of({**fused, vn.DIST: 0.0}) == ("noise", "fast", "fused")
    assert vn.part_of({**fused, vn.DIST: "[-0.2,0.05,0.0,0.0,0.0]"}) == ("lens", "fast", "fused")
    assert vn.part_of({**fused, vn.BIAS: False}) is None  # vision with the filter's velocity: no line
    assert [vn.model_of({vn.MODEL: m}) for m in ("truth", "pinhole", "/x/y.yaml")] == [
        "truth", "pinhole", "calibration"]


# --------------------------------------------------------------------------- quick runs
def _run(tmp_path: Path, name: str) -> tuple[list[dict[str, Any]], StudyReport]:
    study = STUDIES[name]
    res = run_sweep(study.spec(True), tmp_path / name, backend="serial", figures=False)
    rep = study.report(res, tmp_path / name / "figures")
    assert rep.figures and all(p.is_file() and p.name.startswith(name) for p in rep.figures)
    json.dumps(rep.findings)  # plain data
    return res.ordered_rows(), rep


@pytest.mark.slow
def test_quick_vision_noise_runs_and_reports(tmp_path: Path) -> None:
    rows, rep = _run(tmp_path, "vision_noise")
    assert all(r["status"] == "ok" for r in rows)
    first = next(r for r in rows if vn.part_of(r["params"]) == ("noise", "rendered", "fused"))
    assert f"RMS sync error {first['metrics']['rms_sync_error_m'] * 1e3:.3f} / " in rep.paragraph
    lens = {vn.model_of(r["params"]): r["metrics"]["max_abs_sync_error_m"] for r in rows
            if vn.part_of(r["params"]) == ("lens", "fast", "fused")}
    assert lens.keys() == {"truth", "pinhole", "calibration"}
    # the lens ignored costs more than the calibration's small error
    assert lens["pinhole"] > lens["truth"]
    assert abs(lens["calibration"] - lens["truth"]) < lens["pinhole"] - lens["truth"]
    assert f"{lens['pinhole'] * 1e3:.3f} mm" in rep.paragraph


@pytest.mark.slow
def test_quick_occlusion_runs_and_classifies(tmp_path: Path) -> None:
    rows, rep = _run(tmp_path, "occlusion")
    lines = rep.findings["lines"]
    # max_coast 0.25 s: 0.1 s of occlusion coasts through, 0.5 s loses the points with one camera
    assert lines["vision_encoder/one/stop"]["outcome"] == ["tracking", "stopped"]
    assert lines["vision_encoder/one/encoder"]["outcome"] == ["tracking", "fallback"]
    assert lines["vision_encoder/two/stop"]["outcome"] == ["tracking", "tracking"]
    delay = rep.findings["loss_delay_s"]
    assert delay is not None and 0.2 < delay[0] <= delay[1] < 0.3
    ref = next(r for r in rows
               if float(r["params"][oc.START]) >= 1.0 and r["params"][oc.CAMS] == "encoder+side")
    assert f"{ref['metrics']['max_abs_sync_error_m'] * 1e3:.2f} mm" in rep.paragraph


@pytest.mark.slow
def test_quick_boundary_layer_runs_and_reports(tmp_path: Path) -> None:
    rows, rep = _run(tmp_path, "boundary_layer")
    assert all(r["status"] == "ok" for r in rows)
    sign = next(r for r in rows if r["params"][bl.KIND] == "sign")["metrics"]
    sat = [r for r in rows if r["params"][bl.KIND] == "saturation"]
    thick = next(r for r in sat if r["params"][bl.PHI] == 1.0)["metrics"]
    assert thick["chatter_tv_Nm_per_s"] < sign["chatter_tv_Nm_per_s"]  # a thicker layer, a smoother torque
    tv = f"{sign['chatter_tv_Nm_per_s']:,.0f} N m/s".replace(",", " ")
    assert tv in rep.paragraph
    line = rep.findings["lines"]["20"]
    assert line["tradeoff"] is not None and len(line["tv_ratio"]) == 2
