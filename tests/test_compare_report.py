"""``visionsync compare`` as a person reads it: the headline, the mode lines, the tables and the
figures, computed from the rows (synthetic rows here: another mode wins, every mode stops, other
cameras and gains give other causes), and the command's refusals, help and exit status."""

from __future__ import annotations

import dataclasses as dc
import json
import logging
import math
import re
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from visionsync.cli import main
from visionsync.config import dumps_config, replace_config
from visionsync.errors import ConfigError
from visionsync.experiment import compare as cmp
from visionsync.experiment.compare import compare_plan, mode_config
from visionsync.experiment.compare_modes import config_differences, mode_lines
from visionsync.experiment.compare_rows import RunRow, best_row
from visionsync.experiment.compare_video import VideoPlan, parse_video, video_requests
from visionsync.experiment.headline import (
    camera_delay,
    display_names,
    headline,
    loop_rate,
    stop_cause,
    what_stopped,
)
from visionsync.experiment.report import KEY, all_metrics, best_marks, cell, number, text_report, text_table
from visionsync.plots.compare_figures import DPI, compare_figures, decimate, rolling_rms, save_figure_png
from visionsync.presets import load_preset, preset_text

#: The default comparison's camera columns, in order (what a bad --video lists as valid).
_CAMERA_COLUMNS = ", ".join(c for c in cmp.columns() if ":" in c)

BASE = load_preset("pot_carry_vision")
TORQUE = "runaway torque on arm 'right': |tau| = 1.13e+07 N m > torque_limit 1e+06"
SINGULAR = "Jacobian is singular: |sin q2| = 0.00404 <= 0.05 at q = (2.0263, -0.0040) rad"
#: The measured comparison of the default preset (docs/camera_loop.md), in the metrics' SI units.
MEASURED = {
    ("ideal", "sync"): ("ok", None, 0.19e-3, 38.6), ("ideal", "nosync"): ("ok", None, 15.89e-3, 40.1),
    ("encoder", "sync"): ("diverged", (1.011, SINGULAR), 28.43e-3, 1.3e5),
    ("encoder", "nosync"): ("ok", None, 13.97e-3, 53.0),
    ("vision", "sync"): ("diverged", (0.166, TORQUE), 176.6e-3, 2.0e5),
    ("vision", "nosync"): ("ok", None, 16.01e-3, 54.6),
    ("vision_only", "sync"): ("diverged", (0.367, TORQUE), 687.6e-3, 1.6e7),
    ("vision_only", "nosync"): ("diverged", (0.295, SINGULAR), 401.0e-3, 2.2e5),
    ("fused", "sync"): ("ok", None, 0.27e-3, 58.4), ("fused", "nosync"): ("ok", None, 15.91e-3, 41.7),
}


def _row(mode: str, run: str, status: str = "ok", stop: tuple[float, str] | None = None, sync: float = 1e-3,
         force: float = 40.0, estimator: str = "kalman", base: Any = BASE, **metrics: float) -> RunRow:
    camera = mode in ("vision", "vision_only", "fused")
    m = {"max_abs_sync_error_m": sync, "rms_sync_error_m": sync / 3, "max_abs_pot_error_m": 9e-3,
         "max_abs_internal_force_N": force, "grasp_held": float(status == "ok"), "chatter_tv_Nm_per_s": 400.0,
         "rms_tracking_error_left_m": 8e-3, "rms_tracking_error_right_m": 7e-3, "frames_lost": 0.0,
         "max_abs_grasp_distance_change_m": 1e-5} | metrics
    t_stop, cause = stop if stop is not None else (5.0, "")
    message = f"stopped at t = {t_stop:.4f} s: {cause}" if status != "ok" else ""
    lost = ({"arm": "left", "point": "left/elbow", "t_lost": 0.317, "t_regained": None, "fallback": "hold"},
            {"arm": "right", "point": "right/elbow", "t_lost": 0.351, "t_regained": None, "fallback": "hold"}
            ) if mode == "vision_only" and run == "sync" else ()
    return RunRow(mode, estimator if camera else None, run, status, message, m,
                  mode_config(base, mode, run, estimator), t_end=t_stop, wall_s=1.0, lost_points=lost)


def measured_rows(**changes: tuple[str, tuple[float, str] | None, float, float]) -> list[RunRow]:
    table = MEASURED | {tuple(k.rsplit("_", 1)): v for k, v in changes.items()}  # "fused_sync": (...)
    return [_row(mode, run, status, stop, sync, force)
            for (mode, run), (status, stop, sync, force) in table.items()]


# ------------------------------------------------------------------ the headline
def test_the_headline_of_the_measured_comparison() -> None:
    s = headline(measured_rows())
    assert len(s) == 3
    assert s[0] == ("fused holds the pot best with synchronization: its largest synchronization error is "
                    "0.27 mm, the only real feedback whose synchronized run finished; its peak internal "
                    "force is 58 N; the ideal reference (the true state) holds 0.19 mm.")
    # nosync / sync of the largest synchronization error: 15.91 / 0.27 = 59, 15.89 / 0.19 = 84
    assert s[1].startswith("Synchronization cuts the largest synchronization error 59× under fused "
                           "(15.9 → 0.27 mm) and 84× under ideal (15.9 → 0.19 mm); it costs fused and ideal "
                           "nothing in tracking or pot error")
    assert s[2].startswith(
        "Three modes stop: encoder at 1.01 s with synchronization, because the 5 mm base error is a "
        "constraint on the welded pot that the adaptation reads as parameter error; vision at 0.17 s with "
        "synchronization, because the synchronization loop (2β + Λ ≈ 160 rad/s) cannot run through a 60 Hz "
        "camera one frame late (about 25 ms from capture to use: 4.0 rad of phase at that rate); vision_only "
        "with and without synchronization (0.37 s, 0.29 s), because its joint angles and rates come from the "
        "camera alone")


def test_the_headline_names_another_winner_from_its_rows() -> None:
    rows = measured_rows(encoder_sync=("ok", None, 0.15e-3, 30.0))
    s = headline(rows)
    assert s[0].startswith("encoder holds the pot best with synchronization: its largest synchronization "
                           "error is 0.15 mm, 1.8× less than fused's 0.27 mm, the next best; its peak "
                           "internal force is 30 N;")
    assert "93× under encoder (14.0 → 0.15 mm)" in s[1]  # 13.97 / 0.15
    assert s[2].startswith("Two modes stop: vision at 0.17 s") and "encoder" not in s[2]
    assert best_row(rows).column == "encoder"  # type: ignore[union-attr]
    assert best_row(rows, camera=True).column == "fused:kalman"  # type: ignore[union-attr]


def test_the_headline_lists_each_columns_costs_apart() -> None:
    # sync adds 1.70 mm (left) and 6.58 mm (right) of RMS tracking error and 6.32 mm of pot error to
    # fused; ideal costs nothing (both runs equal): one group, then fused's three costs
    rows = [_row("ideal", "sync", sync=0.19e-3), _row("ideal", "nosync", sync=15.9e-3),
            _row("fused", "sync", sync=1.09e-3, rms_tracking_error_left_m=9.70e-3,
                 rms_tracking_error_right_m=13.58e-3, max_abs_pot_error_m=15.32e-3),
            _row("fused", "nosync", sync=16.7e-3)]
    s = headline(rows)[1]
    assert s.endswith("; it costs ideal nothing in tracking or pot error; fused 1.70 mm more RMS tracking "
                      "error on the left arm, 6.58 mm on the right arm and 6.32 mm more pot error."), s


def test_the_headline_when_every_mode_stops() -> None:
    stops = {k: ("diverged", (0.1 + 0.01 * i, TORQUE), 0.5, 1e5) for i, k in enumerate(MEASURED)}
    rows = [_row(m, r, *v) for (m, r), v in stops.items()]
    s = headline(rows, {"fused:finite_difference": "feedback 'fused' needs estimator.kind 'kalman'"})
    assert s[0] == "No real feedback holds the pot with synchronization: every synchronized run stopped."
    assert s[1] == "No mode finished both its runs, so what synchronization buys is not measured."
    assert s[2].startswith("Every mode stops: ideal with and without synchronization (0.10 s, 0.11 s), "
                           "because its feedback fails with or without the coupling;")
    assert all(name in s[2] for name in ("encoder", "vision", "vision_only", "fused"))
    assert s[3] == "fused:finite_difference was skipped: feedback 'fused' needs estimator.kind 'kalman'."
    assert best_row(rows) is None and best_row(rows, finished=False).column == "fused:kalman"  # type: ignore[union-attr]


def test_a_cause_is_read_from_the_config_not_the_mode_name() -> None:
    fast = replace_config(BASE, cameras=(dc.replace(BASE.cameras[0], rate=240.0, latency=0.004),),
                      controller=dc.replace(BASE.controller, coupling=dc.replace(BASE.controller.coupling,
                                                                                 beta=(5.0, 5.0))),
                      arms=(BASE.arms[0], dc.replace(BASE.arms[1], base_error=(0.0, 0.003, 0.5))))
    rows = [_row("vision", "sync", "diverged", (0.2, TORQUE), base=fast), _row("vision", "nosync", base=fast),
            _row("encoder", "sync", "diverged", (1.5, SINGULAR), base=fast),
            _row("encoder", "nosync", base=fast)]
    assert loop_rate(rows[0]) == 20.0
    assert camera_delay(rows[0]) == pytest.approx((240.0, 0.004, 0.004 + 1 / 480))
    assert stop_cause(rows[0], rows) == (
        "the synchronization loop (2β + Λ ≈ 20 rad/s) cannot run through a 240 Hz camera 4 ms late (about "
        "6 ms from capture to use: 0.1 rad of phase at that rate)")
    assert stop_cause(rows[2], rows).startswith("the 3 mm 0.5° base error is a constraint on the welded pot")
    encoder_velocity = dc.replace(fast, estimator=dc.replace(fast.estimator, velocity="encoder"))
    carried = [_row("vision", "sync", "diverged", (0.2, TORQUE), base=encoder_velocity),
               _row("vision", "nosync", base=encoder_velocity)]
    assert stop_cause(carried[0], carried).startswith("the coupling terms (K_ε, β) drive it there")
    only_nosync = [_row("fused", "sync"), _row("fused", "nosync", "diverged", (2.0, TORQUE))]
    assert stop_cause(only_nosync[1], only_nosync) == "only synchronization holds it"
    assert ("fused at 2.00 s without synchronization, because only synchronization holds it"
            in headline(only_nosync)[2])


@pytest.mark.parametrize(("message", "words"), [
    (TORQUE, "a runaway torque of 1.1·10⁷ N m"),
    (SINGULAR, "a singular Jacobian at |sin q₂| = 0.004"),
    ("arm 'left': point 'left/ee' lost at t = 0.5 s (coasted 0.26 s > max_coast 0.25 s)", "left/ee lost with "
     "fallback 'stop'"),
    ("non-finite state of arm 'left'", "a non-finite state"),
])
def test_what_stopped_a_run_is_read_from_its_message(message: str, words: str) -> None:
    r = dc.replace(_row("vision", "sync"), status="diverged", message=f"stopped at t = 0.1000 s: {message}")
    assert what_stopped(r) == words
    assert r.stopped_at == 0.1


# ------------------------------------------------------------------ what each mode is
def test_each_mode_line_comes_from_its_config() -> None:
    lines = {m.column: m for m in mode_lines(measured_rows(), BASE)}
    assert list(lines) == ["ideal", "encoder", "vision", "vision_only", "fused"]
    assert lines["ideal"].base == ("the true poses (ideal also removes the base error of the config: "
                                   "right (5, 0) mm)")
    assert lines["ideal"].differences == ('sensors = ["ideal"]', 'estimator.kind = "passthrough"',
                                          "arms[1].base_error = [0, 0, 0]")
    assert lines["encoder"].sensors == "19-bit encoders, rates by a filtered difference (100 Hz)"
    assert lines["encoder"].base == "hand-measured, right (5, 0) mm off"
    assert lines["encoder"].fallback == "— (no camera)"
    assert lines["vision"].differences == ()  # the preset is the vision mode
    assert lines["vision_only"].sensors == ("camera 'side' (640×480, 60 Hz, one frame late) alone (elbow and "
                                            "end-effector markers)")
    assert lines["vision_only"].fallback == "hold the last estimate once a point is unseen for 0.25 s"
    assert lines["fused"].base.endswith("(the filter estimates the error as a bias)")
    assert lines["fused"].estimator.startswith("a Kalman filter of [x, v, b] per arm")
    assert config_differences(mode_config(BASE, "fused", "nosync"), BASE) == [
        'controller.coupling.kind = "none"', "estimator.base_bias = true"]


def test_two_estimators_name_their_columns() -> None:
    rows = measured_rows() + [_row("vision", r, estimator="finite_difference") for r in ("sync", "nosync")]
    names = display_names(rows)
    assert names["vision:kalman"] == "vision (kalman)"
    assert names["vision:finite_difference"] == "vision (finite_difference)"
    assert names["encoder"] == "encoder"
    assert "vision (finite_difference)" in " ".join(headline(rows))


# ------------------------------------------------------------------ the tables
def test_cells_of_stopped_runs_and_of_metrics_that_do_not_apply() -> None:
    rows = measured_rows()
    by = {r.key: r for r in rows}
    names = ("rms_sync_error_m", "max_abs_sync_error_m", "max_abs_internal_force_N", "points_lost")
    rms, sync, force, lost = (next(m for m in KEY if m.name == n) for n in names)
    c = cell(rms, by[("vision:kalman", "sync")])
    assert (c.text, c.stopped, c.numeric) == ("stopped at 0.17 s", True, False)
    c = cell(sync, by[("vision:kalman", "sync")])  # its largest value up to the stop
    assert (c.text, c.stopped) == ("176.60", True)
    assert cell(force, by[("vision_only:kalman", "sync")]).text == "1.6·10⁷"
    assert cell(force, by[("fused:kalman", "sync")]).text == "58.4"
    assert cell(lost, by[("encoder", "sync")]).text == "—"
    assert cell(lost, by[("vision_only:kalman", "sync")]).text == "2 (hold)"
    assert cell(lost, by[("fused:kalman", "sync")]).text == "0"
    assert best_marks(sync, rows) == {("fused:kalman", "sync")}  # never ideal (0.19), never a stopped run
    assert best_marks(force, rows) == {("fused:kalman", "nosync")}


@pytest.mark.parametrize(("v", "d", "text"), [
    (0.27, 2, "0.27"), (1234.5, 2, "1,234.50"), (99999.4, 0, "99,999"), (1.3e5, 1, "1.3·10⁵"),
    (9.96e6, 1, "1.0·10⁷"), (-2.5e-7, 1, "-0.0"), (math.inf, 1, "∞")])
def test_numbers_have_fixed_decimals_and_no_e_notation(v: float, d: int, text: str) -> None:
    assert number(v, d) == text


def test_the_terminal_fits_100_columns() -> None:
    rows = measured_rows()
    doc = {"headline": headline(rows), "skipped": {"vision_only:finite_difference": "a reason " * 12}}
    text = text_report(doc, rows, BASE)
    assert max(len(line) for line in text.splitlines()) <= 100
    assert text.count("stopped at t = ") == 4 and "vision_only sync: left/elbow lost at 0.317 s" in text
    two = rows + [_row("vision", r, estimator="finite_difference") for r in ("sync", "nosync")] + [
        _row("vision_only", r, estimator="finite_difference") for r in ("sync", "nosync")]
    table = text_table(KEY, two)
    assert max(len(line) for line in table.splitlines()) <= 100
    assert table.count("status") == 2  # 14 runs: two blocks of whole columns
    assert "finite_di" in table  # the estimator's row (several estimators)
    every = text_table(all_metrics(BASE, two), two, short=False)
    assert max(len(line) for line in every.splitlines()) <= 100


# ------------------------------------------------------------------ videos: which runs
def _camera_configs() -> tuple[dict[tuple[str, str], Any], dict[str, str]]:
    return compare_plan(BASE, ("kalman",))


def test_video_names_are_checked_against_the_camera_modes() -> None:
    configs, skipped = _camera_configs()
    assert parse_video("fused", configs, skipped, ("kalman",)) == ("fused:kalman", "sync")
    assert parse_video("vision:nosync", configs, skipped, ("kalman",)) == ("vision:kalman", "nosync")
    assert parse_video("vision_only:kalman:nosync", configs, skipped, ("kalman",)) == (
        "vision_only:kalman", "nosync")
    valid = "valid: vision:kalman, vision_only:kalman, fused:kalman"
    with pytest.raises(ConfigError, match=f"--video 'sonar': unknown mode; {valid}"):
        parse_video("sonar", configs, skipped, ("kalman",))
    with pytest.raises(ConfigError, match=f"feedback 'encoder' has no camera in its loop; {valid}"):
        parse_video("encoder", configs, skipped, ("kalman",))
    with pytest.raises(ConfigError, match="no run vision:dynamics sync"):
        parse_video("vision:dynamics", configs, skipped, ("kalman",))
    assert video_requests(True, configs, skipped, ("kalman",)) == VideoPlan()
    plan = video_requests(["", "vision:nosync"], configs, skipped, ("kalman",))
    assert plan == VideoPlan((("vision:kalman", "nosync"),), best=True)
    assert plan.live(configs) == [("vision:kalman", "nosync"), ("vision:kalman", "sync"),
                                  ("vision_only:kalman", "sync"), ("fused:kalman", "sync")]
    assert video_requests(False, configs, skipped, ("kalman",)) is None


# ------------------------------------------------------------------ figures
def test_rolling_rms_and_decimation() -> None:
    t = np.arange(0.0, 1.0, 1e-3)
    y = 2.0 * np.sin(2 * np.pi * 40 * t)  # 40 Hz: two periods in a 50 ms window
    r = rolling_rms(t, y, 0.05)
    assert r[100:-100] == pytest.approx(np.full(800, 2.0 / math.sqrt(2)), rel=1e-6)
    assert rolling_rms(t[:4], y[:4], 0.05).shape == (4,)  # a window longer than the run
    t5 = np.arange(5001) * 1e-3
    spike = np.sin(t5)
    spike[1234] = 9.0
    td, yd = decimate(t5, spike)
    assert len(td) < 2500 and yd.max() == 9.0 and np.all(np.diff(td) > 0) and td[0] == 0 and td[-1] == 5.0


def _series(t_end: float, scale: float) -> dict[str, np.ndarray]:
    t = np.arange(0.0, t_end, 1e-3)
    wave = np.stack([np.sin(t), np.cos(t)], -1) * scale
    s = {"t": t, "sync_error": wave * 1e-3, "object": wave * 1e-3, "object_d": 0 * wave,
         "internal_force": 40.0 * np.sin(t) * scale}
    for P in ("left", "right"):
        s |= {f"{P}/error": wave * 1e-3, f"{P}/tau": wave, f"{P}/theta_hat": np.stack([t, t, t], -1) * scale,
              f"{P}/x_dot_error": wave * 1e-3, f"{P}/x_est_error": wave * 1e-4, f"{P}/theta_true": np.ones(3)}
    return s


def test_a_legend_of_every_column_fits_inside_its_figure_below_the_axes() -> None:
    cols = [c for c in cmp.columns() if c != "encoder"]
    runs = {(c, r): _series(1.0, 1.0) for c in cols for r in ("sync", "nosync")}
    stopped = {(c, "nosync"): 0.37 for c in cols}  # the longest labels: "… nosync (stopped 0.37 s)"
    names = {c: f"{c.partition(':')[0]} ({c.partition(':')[2]})" if ":" in c else c for c in cols}
    for stem, fig in compare_figures(runs, ["left", "right"], stopped, names).items():
        renderer = FigureCanvasAgg(fig).get_renderer()
        box = fig.legends[0].get_window_extent(renderer)
        width, height = fig.get_figwidth() * fig.dpi, fig.get_figheight() * fig.dpi
        assert 0 <= box.x0 and box.x1 <= width and 0 <= box.y0, (stem, box.x0, box.x1, width)
        assert all(box.y1 < ax.get_window_extent(renderer).y0 for ax in fig.axes), stem
        assert height <= 12 * DPI, stem  # a laptop's page, not a scroll


def test_figures_one_legend_outside_150_dpi_a_zoom_where_runs_stop_clipping_marked(tmp_path: Path) -> None:
    runs = {("fused:kalman", "sync"): _series(2.0, 1.0), ("fused:kalman", "nosync"): _series(2.0, 1.0),
            ("vision:kalman", "sync"): _series(0.2, 1e4)}  # stopped at 0.2 s, 10⁴ times larger
    figs = compare_figures(runs, ["left", "right"], {("vision:kalman", "sync"): 0.2})
    assert list(figs) == ["sync_error", "pot_error", "internal_force", "tracking_error", "estimate_error",
                          "velocity_estimate_error", "theta_hat", "torque"]
    for stem, fig in figs.items():
        assert len(fig.legends) == 1 and not any(ax.get_legend() for ax in fig.axes), stem
        renderer = FigureCanvasAgg(fig).get_renderer()
        legend_box = fig.legends[0].get_window_extent(renderer)
        for ax in fig.axes:
            assert not legend_box.overlaps(ax.get_window_extent(renderer)), stem  # outside every axes
        assert fig.axes[0].get_ylabel(), stem
        assert fig.get_figwidth() * fig.dpi == 9 * DPI >= 1200
    png = save_figure_png(figs["sync_error"], tmp_path / "sync_error.png")
    assert struct.unpack(">II", png[16:24]) == (1350, round(figs["sync_error"].get_figheight() * DPI))
    sync_axes = figs["sync_error"].axes
    assert sync_axes[0].get_ylabel() == "‖ε₁₂‖, with sync [mm]"
    assert sync_axes[1].get_yscale() == "log" and sync_axes[1].get_xlim() == (0.0, 0.5)  # the zoom panel
    assert sync_axes[0].get_title(loc="right").startswith("clipped at 1.25 mm (▲ where a stopped run leaves")
    force = figs["internal_force"].axes[0]  # 40 sin t over 2 s: 0 to 40 N, a tenth added at each end
    assert force.get_ylim() == pytest.approx((-4.0, 44.0), abs=1e-3)
    assert figs["velocity_estimate_error"].axes[0].get_ylabel() == "‖ẋ̂ − ẋ‖, left [mm/s]"
    assert figs["theta_hat"].axes[0].get_ylabel() == "Θ̂₁, left [kg m²]"


# ------------------------------------------------------------------ the command
@pytest.fixture()
def no_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any run the command would start fails the test: refusals come before the work."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a run started")

    monkeypatch.setattr(cmp, "run_configs", refuse)


def _camera_config(tmp_path: Path) -> str:
    cfg = replace_config(BASE, duration=0.5, cameras=(dc.replace(BASE.cameras[0], sensing="fast"),))
    p = tmp_path / "cam.toml"
    p.write_text(dumps_config(cfg))
    return str(p)


@pytest.mark.usefixtures("no_runs")
@pytest.mark.parametrize(("extra", "config", "error"), [
    (["--video", "sonar"], None, rf"--video 'sonar': unknown mode; valid: {_CAMERA_COLUMNS} "
                                 r"\(each MODE\[:sync\|nosync\], sync by default\)$"),
    (["--video", "encoder:nosync"], None, r"--video 'encoder:nosync': feedback 'encoder' has no camera "
                                          rf"in its loop; valid: {_CAMERA_COLUMNS}"),
    (["--estimators", "kalman,bogus"], None, r"--estimators 'kalman,bogus': unknown estimator 'bogus'; "
                                             rf"valid: {', '.join(cmp.estimator_kinds())}$"),
    ([], "joint_space", r"config 'joint_space' needs two arms \(it has 1: arm\) and controller.coupling kind "
                        r"'cross' \(it has 'none'\)$"),
    ([], "nosync", r"needs controller.coupling kind 'cross' \(it has 'none'\)$"),
])
def test_bad_input_is_one_line_and_nothing_is_written(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                      extra: list[str], config: str | None,
                                                      error: str) -> None:
    arg = _camera_config(tmp_path)
    if config == "nosync":
        arg = str(tmp_path / "nosync.toml")
        Path(arg).write_text(preset_text("pot_carry_encoder").replace('kind = "cross"', 'kind = "none"'))
    elif config is not None:
        arg = config
    out = tmp_path / "cmp"
    assert main(["compare", arg, "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(error, err[0]), err
    assert err[0].startswith("visionsync compare: error: ")
    assert not out.exists() and not list(tmp_path.glob(".cmp*"))


def test_help_describes_modes_outputs_exit_status_and_an_example(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    text = capsys.readouterr().out
    flat = " ".join(text.split())
    for words in ("Run one task under every feedback mode", "modes (columns", "vision_only  the camera alone",
                  "outputs (in --out", "report.html", "compare.json", "videos/*.mp4", "exit status:",
                  "3    a run stopped", "--allow-stopped makes this 0", "examples:",
                  "visionsync compare --out results/compare", "--quiet", "--all-metrics",
                  "MODE[:sync|nosync]"):
        assert words in text or words in flat, words
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "compare: a run of the comparison stopped, 0 with --allow-stopped" in " ".join(
        capsys.readouterr().out.split())


def test_exit_status_follows_the_stops(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    def fake(cfg: object, target: Any, **kw: object) -> cmp.CompareResult:
        status = {"ok": {"status": "ok"}, "stop": {"status": "diverged"}}
        return cmp.CompareResult(target.path, {"status": {"ideal": {"sync": status[state]}}}, "the table", [],
                                 "every metric")

    monkeypatch.setattr("visionsync.experiment.compare.run_compare", fake)  # what the command calls
    args = ["compare", "pot_carry_encoder", "--out", str(tmp_path / "c")]
    for state, extra, expect in (("ok", [], 0), ("stop", [], 3), ("stop", ["--allow-stopped"], 0)):
        assert main([*args, *extra]) == expect
        captured = capsys.readouterr()
        assert "the table" in captured.out and "every metric" not in captured.out
        assert ("some runs stopped" in captured.err) == (state == "stop")
    state = "ok"
    assert main([*args, "--quiet"]) == 0 and capsys.readouterr() == ("", "")
    state = "stop"
    assert main([*args, "--quiet"]) == 3 and capsys.readouterr() == ("", "")  # the status tells it
    assert main([*args, "--all-metrics"]) == 3 and "every metric" in capsys.readouterr().out


@pytest.mark.slow
def test_quiet_prints_nothing_not_even_the_workers(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    text = preset_text("pot_carry_encoder").replace("duration = 5.0", "duration = 0.3")
    cfg = tmp_path / "c.toml"
    cfg.write_text(text.replace("counts_per_rev = 524288", "counts_per_rev = 1024").replace(
        'model = "planar3"', 'model = "planar3"\ntorque_limit = 60.0'))  # the encoder runs stop (warnings)
    out = tmp_path / "cmp"
    assert main(["compare", str(cfg), "--out", str(out), "--workers", "2", "--quiet"]) == 3
    assert capfd.readouterr() == ("", "")
    doc = json.loads((out / "compare.json").read_text())
    assert doc["status"]["encoder"]["sync"]["status"] == "diverged"
    assert logging.getLogger().getEffectiveLevel() < logging.ERROR  # --quiet's level ends with the command
    assert main(["compare", str(cfg), "--out", str(out), "--workers", "2", "--force"]) == 3
    captured = capfd.readouterr()
    assert "WARNING visionsync.experiment.runner: pot_carry_encoder_encoder_sync: stopped at" in captured.err


def test_a_stopped_run_reads_as_stopped_in_every_output(tmp_path: Path) -> None:
    rows = measured_rows()
    doc = {"headline": headline(rows), "skipped": {}, "versions": {"visionsync": "0.1.0", "git_commit": None},
           "provenance": {"command": ["visionsync", "compare", "--out", "x"],
                          "date": "2026-12-21T00:00:00+00:00"}}
    from visionsync.experiment.report import markdown_report
    from visionsync.experiment.report_html import html_report

    md = markdown_report(doc, rows, BASE)
    page = html_report(doc, rows, BASE)
    assert "| status | ok | ok | diverged at 1.01 s | ok |" in md
    assert "stopped at 0.17 s" in md and "stopped at 0.17 s" in page
    assert '<td class="num stopped">176.60</td>' in page and '<td class="num best">0.27 ★</td>' in page
    assert "<code>visionsync compare --out x</code>" in page and "no git commit" in page
    assert page.index('id="headline"') < page.index('id="key"') < page.index('id="modes"')
    assert "<video" not in page  # no video asked for


def test_video_labels_are_legible_and_never_overlap() -> None:
    from visionsync.plots.overlay import Labels, draw_key, text_box

    img = np.zeros((480, 640, 3), np.uint8)
    labels = Labels(img.shape)
    key = draw_key(img, [("box", (0, 255, 0), "detected marker"), ("dot", (255, 0, 0), "estimate")], labels)
    assert key[2] == 634 and key[0] > 320  # the top-right corner
    grasp = [(300.0, 150.0), (306.0, 152.0), (312.0, 149.0), (318.0, 151.0)]  # four points within 20 px
    rects = [labels.place(img, f"left/ee {i}", p, (0, 255, 0)) for i, p in enumerate(grasp)]
    for i, a in enumerate(rects):
        assert a[3] - a[1] >= 12 + 6  # 14 px capitals and descenders, on a 3 px margin
        assert 0 <= a[0] and a[2] <= 640 and 0 <= a[1] and a[3] <= 480
        for b in rects[i + 1:] + [key]:
            assert min(a[2], b[2]) <= max(a[0], b[0]) or min(a[3], b[3]) <= max(a[1], b[1]), (a, b)
    box = text_box(img, "fused sync   t = 1.000 s", (6, 32), (235, 235, 235))
    assert img[box[1] + 1, box[0] + 1].max() <= 20  # the dark background under the text
