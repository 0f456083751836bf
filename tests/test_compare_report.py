"""``visionsync compare`` as a person reads it: the mode lines, the tables, the figures and the
page's parts, computed from the rows (built by hand in ``compare_cases``; what the comparison
concludes is tests/test_compare_conclusions.py), and the command's refusals, help and exit status."""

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
from compare_cases import BASE, measured_rows, row
from matplotlib.backends.backend_agg import FigureCanvasAgg

from visionsync.cli import main
from visionsync.comparison import compare as cmp
from visionsync.comparison.compare import compare_plan, mode_config
from visionsync.comparison.figures import (
    DPI,
    compare_figures,
    decimate,
    legend_entries,
    rolling_rms,
    save_figure_png,
)
from visionsync.comparison.headline import camera_delay, display_names, headline, loop_rate
from visionsync.comparison.modes import config_differences, mode_lines
from visionsync.comparison.report import KEY, all_metrics, best_marks, cell, number, text_report, text_table
from visionsync.comparison.report_html import COLOURS, SECTIONS, html_report
from visionsync.comparison.rows import CRITERION, best_row
from visionsync.comparison.video import VideoPlan, parse_video, video_requests
from visionsync.config import dumps_config, replace_config
from visionsync.errors import ConfigError
from visionsync.presets import preset_text

#: The default comparison's camera columns, in order (what a bad --video lists as valid).
_CAMERA_COLUMNS = ", ".join(c.name for c in cmp.columns() if c.estimator)


def test_another_winner_gives_other_sentences_and_picks_the_video() -> None:
    rows = measured_rows(encoder_sync=("ok", None, 0.02e-3, 0.15e-3, 30.0))
    s = headline(rows, {}, (), 0.5)
    assert s[1].startswith("encoder holds the pot best with synchronization: its steady RMS sync error is "
                           "0.020 mm, 3.5× less than vision (dynamics)'s 0.070 mm, the next best;")
    assert s[2] == ("The ideal reference (the true state) holds 0.035 mm steady (0.19 mm transient peak); "
                    "where a mode beats it: encoder's steady RMS sync error is 0.020 mm against 0.035 mm; "
                    "its integral β∫ε is within twice the reference's (1.00 mm against 1.00 mm), so wind-up "
                    "does not explain it.")
    assert s[5].startswith("Two modes stop: vision (kalman) at 0.17 s") and "encoder" not in s[5]
    assert best_row(rows).column == "encoder"  # type: ignore[union-attr]
    assert best_row(rows, camera=True).column == "vision:dynamics"  # type: ignore[union-attr]


def test_the_headline_when_every_mode_stops() -> None:
    rows = [row(c, r, "diverged", (0.1 + 0.01 * i, "torque"))
            for i, (c, r) in enumerate((c, r) for c in ("ideal", "encoder", "vision:kalman", "fused:kalman")
                                       for r in ("sync", "nosync"))]
    s = headline(rows, {"fused:finite_difference": "feedback 'fused' needs estimator.kind 'kalman'"}, (), 0.5)
    assert s[1] == "No synchronized run of real feedback finishes with the grasp held: nothing is ranked."
    assert s[2] == "No mode finished both its runs, so what synchronization buys is not measured."
    assert s[3].startswith("Every mode stops: ideal with and without synchronization (0.10 s, 0.11 s; a "
                           "runaway torque of 1.1·10⁷ N m on the right arm): the controller itself: the true "
                           "state stops;")
    assert ("encoder with and without synchronization (0.12 s, 0.13 s; a runaway torque of 1.1·10⁷ N m on "
            "the right arm): the controller, not the feedback: the true state (ideal) stops in the same "
            "run") in s[3]
    assert s[4] == "fused:finite_difference was skipped: feedback 'fused' needs estimator.kind 'kalman'."
    assert best_row(rows) is None and best_row(rows, finished=False).column == "fused:kalman"  # type: ignore[union-attr]


def test_a_cause_is_read_from_the_config_not_the_mode_name() -> None:
    fast = replace_config(BASE, cameras=(dc.replace(BASE.cameras[0], rate=240.0, latency=0.004),),
                          controller=dc.replace(BASE.controller, coupling=dc.replace(BASE.controller.coupling,
                                                                                     beta=(5.0, 5.0))))
    rows = [row("vision:kalman", "sync", "diverged", (0.2, "torque"), base=fast),
            row("vision:kalman", "nosync", base=fast)]
    assert loop_rate(rows[0]) == 20.0
    assert camera_delay(rows[0]) == pytest.approx((240.0, 0.004, 0.004 + 1 / 480))
    assert headline(rows, {}, (), 0.5)[-1] == (
        "One mode stops: vision at 0.20 s with synchronization (a runaway torque of 1.1·10⁷ N m on the right "
        "arm): its sensors (a 240 Hz camera 4 ms late): no estimator the comparison ran (kalman) finishes "
        "with them; with synchronization only: the loop 2β + Λ ≈ 20 rad/s against about 6 ms from capture to "
        "use.")


# ------------------------------------------------------------------ what each mode is
def test_each_mode_line_comes_from_its_config() -> None:
    lines = {m.column: m for m in mode_lines(measured_rows(), BASE)}
    assert list(lines) == ["ideal", "encoder", "vision (dynamics)", "vision (kalman)", "vision_only "
                                                                                       "(dynamics)",
                           "vision_only (kalman)", "fused (dynamics)", "fused (kalman)"]
    assert lines["ideal"].base == ("the true poses (ideal also removes the base error of the config: right "
                                   "(5, 0) mm)")
    assert lines["ideal"].differences == ('sensors = ["ideal"]', 'estimator.kind = "passthrough"',
                                          "arms[1].base_error = [0, 0, 0]")
    assert lines["encoder"].sensors == "19-bit encoders, rates by a filtered difference (100 Hz)"
    assert lines["encoder"].base == "hand-measured, right (5, 0) mm off"
    assert lines["encoder"].fallback == "— (no camera)"
    assert lines["vision (kalman)"].differences == ()  # the preset is the vision mode
    assert lines["vision_only (kalman)"].sensors == ("camera 'side' (640×480, 60 Hz, one frame late) alone "
                                                     "(elbow and end-effector markers)")
    assert lines["vision_only (kalman)"].fallback == ("hold the last estimate once a point is unseen for "
                                                      "0.25 s")
    assert lines["fused (kalman)"].base.endswith("(the filter estimates the error as a bias)")
    assert lines["fused (kalman)"].estimator.startswith("a Kalman filter of [x, v, b] per arm")
    assert config_differences(mode_config(BASE, "fused", "nosync"), BASE) == [
        'controller.coupling.kind = "none"', "estimator.base_bias = true"]


def test_two_estimators_name_their_columns() -> None:
    rows = measured_rows() + [row("vision:finite_difference", r) for r in ("sync", "nosync")]
    names = display_names(rows)
    assert names["vision:kalman"] == "vision (kalman)"
    assert names["vision:finite_difference"] == "vision (finite_difference)"
    assert names["encoder"] == "encoder"
    assert "vision (finite_difference)" in " ".join(headline(rows, {}, (), 0.5))


# ------------------------------------------------------------------ the tables
def test_cells_of_stopped_runs_and_of_metrics_that_do_not_apply() -> None:
    rows = measured_rows()
    by = {r.key: r for r in rows}
    names = (CRITERION, "max_abs_sync_error_transient_m", "max_abs_internal_force_N", "points_lost")
    rms, peak, force, lost = (next(m for m in KEY if m.name == n) for n in names)
    c = cell(rms, by[("vision:kalman", "sync")])
    assert (c.text, c.stopped, c.numeric) == ("stopped at 0.17 s", True, False)
    c = cell(peak, by[("vision:kalman", "sync")])  # its largest value up to the stop
    assert (c.text, c.stopped) == ("176.60", True)
    assert cell(force, by[("vision_only:kalman", "sync")]).text == "1.6·10⁷"
    assert cell(force, by[("fused:kalman", "sync")]).text == "58.4"
    assert cell(lost, by[("encoder", "sync")]).text == "—"
    assert cell(lost, by[("vision_only:kalman", "sync")]).text == "2 (hold)"
    assert cell(lost, by[("fused:kalman", "sync")]).text == "0"
    assert best_marks(rms, rows) == {("vision:dynamics", "sync")}  # the ranking's winner, never ideal
    assert best_marks(peak, rows) == {("vision:dynamics", "sync")}  # 0.15 mm, the least transient peak
    assert best_marks(force, rows) == {("fused:dynamics", "nosync"), ("fused:kalman", "nosync")}


def test_a_cell_over_seeds_holds_the_mean_and_the_range() -> None:
    r = row("fused:kalman", "sync", seeds=[{CRITERION: v} for v in (0.10e-3, 0.11e-3, 0.15e-3)])
    rms = next(m for m in KEY if m.name == CRITERION)
    c = cell(rms, r)
    assert (c.text, c.spread) == ("0.120", "0.100–0.150")
    held = next(m for m in KEY if m.name == "grasp_held")
    mixed = row("fused:kalman", "sync", seeds=[{"grasp_held": v} for v in (1.0, 0.0, 1.0)])
    assert cell(held, mixed).text == "2 of 3"


@pytest.mark.parametrize(("v", "d", "text"), [
    (0.27, 2, "0.27"), (1234.5, 2, "1,234.50"), (99999.4, 0, "99,999"), (1.3e5, 1, "1.3·10⁵"),
    (9.96e6, 1, "1.0·10⁷"), (-2.5e-7, 1, "-0.0"), (math.inf, 1, "∞")])
def test_numbers_have_fixed_decimals_and_no_e_notation(v: float, d: int, text: str) -> None:
    assert number(v, d) == text


def test_the_terminal_fits_100_columns() -> None:
    rows = measured_rows()
    doc = {"headline": headline(rows, {}, (), 0.5),
           "skipped": {"vision_only:finite_difference": "a reason " * 12},
           "windows": {"transient_s": 0.5}}
    text = text_report(doc, rows, BASE)
    assert max(len(line) for line in text.splitlines()) <= 100
    assert text.count("stopped at t = ") == 4
    assert "vision_only (kalman) sync: left/elbow lost at 0.317 s" in text
    assert text.index("Ranked by") < text.index("Key metrics") < text.index("Modes (each with")
    two = rows + [row("vision:finite_difference", r) for r in ("sync", "nosync")] + [
        row("vision_only:finite_difference", r) for r in ("sync", "nosync")]
    table = text_table(KEY, two)
    assert max(len(line) for line in table.splitlines()) <= 100
    assert table.count("status") == 3  # 20 runs: three blocks of whole columns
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
              f"{P}/x_dot_error": wave * 1e-3, f"{P}/x_est_error": wave * 1e-4, f"{P}/theta_true": np.ones(3),
              f"{P}/beta_eps_int": wave * 1e-3 * t[:, None]}
    return s


def _overlaps(fig: Any) -> list[str]:
    """Tick labels of any axis of ``fig`` that overprint another (drawn by Agg)."""
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    out = []
    for i, ax in enumerate(fig.axes):
        for axis in (ax.xaxis, ax.yaxis):
            boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in axis.get_ticklabels()
                     if t.get_visible() and t.get_text()]
            for j, (a, ba) in enumerate(boxes):
                out += [f"axes {i}: {a!r} over {b!r}" for b, bb in boxes[j + 1:] if ba.overlaps(bb)]
    return out


def test_the_figures_carry_no_legend_the_page_one_for_all() -> None:
    cols = [c.name for c in cmp.columns() if c.name != "encoder"]
    runs = {(c, r): _series(1.0, 1.0) for c in cols for r in ("sync", "nosync")}
    stopped = {(c, "nosync"): 0.37 for c in cols}
    names = {c: f"{c.partition(':')[0]} ({c.partition(':')[2]})" if ":" in c else c for c in cols}
    figs = compare_figures(runs, ["left", "right"], stopped, names, 0.5)
    for stem, fig in figs.items():
        assert fig.legends == [] and not any(ax.get_legend() for ax in fig.axes), stem
        assert fig.get_figheight() * fig.dpi <= 12 * DPI, stem  # a laptop's page, not a scroll
    entries = legend_entries(list(runs), names, stopped)
    assert len(entries) == len(runs) == 14
    assert entries[0] == ("ideal sync", "#7f7f7f", "-", 1.0, 1.1)
    assert entries[3] == ("vision (dynamics) nosync (stopped 0.37 s)", "#ff7f0e", "--", 1.0, 1.1)
    assert entries[5][1:] == ("#ff7f0e", "--", 0.55, 0.7)  # the second estimator lighter and thinner
    figures = {"sync_error": (b"png", "t", "c", "a")}
    page = html_report({"headline": ["x"], "windows": {"transient_s": 0.5}}, measured_rows(), BASE, figures,
                       legend=entries)
    assert page.count('<ul class="legend">') == 1 and page.count("<svg ") == 14


def test_no_tick_label_overprints_another_symlog_ones_included() -> None:
    runs = {("fused:kalman", "sync"): _series(2.0, 1.0), ("fused:kalman", "nosync"): _series(2.0, 1.0),
            ("vision:kalman", "sync"): _series(0.2, 1e4)}  # stopped at 0.2 s, 10⁴ times larger: symlog zooms
    figs = compare_figures(runs, ["left", "right"], {("vision:kalman", "sync"): 0.2}, None, 0.5)
    symlog = [ax for f in figs.values() for ax in f.axes if ax.get_yscale() == "symlog"]
    assert len(symlog) == 6  # the zoom panels of the internal force (2) and of the four torques
    for stem, fig in figs.items():
        assert _overlaps(fig) == [], stem


def test_figures_at_150_dpi_the_sync_error_on_a_log_scale_a_zoom_where_runs_stop(tmp_path: Path) -> None:
    runs = {("fused:kalman", "sync"): _series(2.0, 1.0), ("fused:kalman", "nosync"): _series(2.0, 1.0),
            ("vision:kalman", "sync"): _series(0.2, 1e4)}  # stopped at 0.2 s, 10⁴ times larger
    figs = compare_figures(runs, ["left", "right"], {("vision:kalman", "sync"): 0.2}, None, 0.5)
    assert list(figs) == ["sync_error", "pot_error", "internal_force", "sync_integral", "tracking_error",
                          "estimate_error", "velocity_estimate_error", "theta_hat", "torque"]
    for stem, fig in figs.items():
        assert fig.axes[0].get_ylabel(), stem
        assert fig.get_figwidth() * fig.dpi == 9 * DPI >= 1200
    png = save_figure_png(figs["sync_error"], tmp_path / "sync_error.png")
    width, height = struct.unpack(">II", png[16:24])
    assert width == 1350 and abs(height - figs["sync_error"].get_figheight() * DPI) < 1
    assert png[25] == 3  # a palette PNG (colour type 3): a third of its 24-bit size
    sync_axes = figs["sync_error"].axes
    assert [a.get_ylabel() for a in sync_axes] == ["‖ε₁₂‖, with sync [mm]", "‖ε₁₂‖, without sync [mm]"]
    assert [a.get_yscale() for a in sync_axes] == ["log", "log"]  # what the headline compares, whole
    boundary = [ln.get_xdata()[0] for ln in sync_axes[0].lines if ln.get_linestyle() == ":"]
    assert boundary == [0.5]  # the start of the steady part
    marks = {ln.get_marker() for ln in sync_axes[0].lines}
    assert {"o", "^", "x"} <= marks  # each finished run's transient and steady maximum, the stop
    pot = figs["pot_error"].axes
    assert pot[1].get_yscale() == "log" and pot[1].get_xlim() == (0.0, 0.5)  # the zoom panel
    assert pot[0].get_title(loc="right").startswith("clipped at 1.25 mm (▲ where a stopped run leaves")
    force = figs["internal_force"].axes[0]  # 40 sin t over 2 s: 0 to 40 N, a tenth added at each end
    assert force.get_ylim() == pytest.approx((-4.0, 44.0), abs=1e-3)
    assert figs["velocity_estimate_error"].axes[0].get_ylabel() == "‖ẋ̂ − ẋ‖, left [mm/s]"
    assert figs["theta_hat"].axes[0].get_ylabel() == "Θ̂₁, left [kg m²]"
    assert [a.get_ylabel() for a in figs["sync_integral"].axes] == ["β∫ε, left, x [mm]", "β∫ε, left, y [mm]"]


def test_the_page_text_meets_wcag_aa_contrast() -> None:
    def luminance(hex_colour: str) -> float:
        rgb = [int(hex_colour[i:i + 2], 16) / 255 for i in (1, 3, 5)]
        lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgb]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    ratios = {}
    for what, (fg, bg) in COLOURS.items():
        a, b = sorted((luminance(fg), luminance(bg)), reverse=True)
        ratios[what] = (a + 0.05) / (b + 0.05)
    assert min(ratios.values()) >= 4.5, {k: round(v, 2) for k, v in ratios.items() if v < 4.5}
    page = html_report({"headline": ["x"]}, measured_rows(), BASE)
    css = re.search(r"<style>(.*)</style>", page, re.S).group(1)  # type: ignore[union-attr]
    used = set(re.findall(r"(?<!-)color: (#[0-9a-f]{6})", css))
    assert used <= {fg for fg, _ in COLOURS.values()}  # every text colour is one checked here


def test_the_page_has_its_contents_alt_texts_and_provenance() -> None:
    rows = measured_rows()
    doc = {"headline": headline(rows, {}, (), 0.5), "windows": {"transient_s": 0.5}, "seeds": [0],
           "versions": {"visionsync": "0.1.0", "git_commit": "abc123", "git_dirty": True},
           "provenance": {"command": ["visionsync", "compare", "--out", "x"], "host_cpu": "Some CPU, 2 "
                                                                                          "logical cores",
                          "gl_renderer": "llvmpipe (LLVM 15.0.7, 256 bits) (egl)"}}
    figures = {"sync_error": (b"png", "Synchronization error", "caption", "Line chart of the error: 16 "
                                                                          "runs.")}
    page = html_report(doc, rows, BASE, figures)
    toc = re.search(r'<nav class="toc".*?</nav>', page).group(0)  # type: ignore[union-attr]
    ids = re.findall(r'href="#([a-z_]+)"', toc)
    assert ids == [i for i, _ in SECTIONS if f'id="{i}"' in page] and len(ids) >= 10
    assert '<img alt="Line chart of the error: 16 runs." ' in page
    assert "the checkout had uncommitted changes" in page
    assert "<th>host CPU</th><td>Some CPU, 2 logical cores</td>" in page
    assert "<th>GL renderer</th><td>llvmpipe (LLVM 15.0.7, 256 bits) (egl)</td>" in page
    assert "No video was made. <code>visionsync compare --out x --video</code> films the best" in page
    assert page.index('id="headline"') < page.index('class="toc"') < page.index('id="key"')
    assert page.index("Ranked by the RMS synchronization error") < page.index("holds the pot best")


# ------------------------------------------------------------------ the command
@pytest.fixture()
def no_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any run the command would start fails the test: refusals come before the work."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a run started")

    monkeypatch.setattr(cmp, "run_configs", refuse)


def _camera_config(tmp_path: Path) -> str:
    cfg = replace_config(BASE, duration=1.0, cameras=(dc.replace(BASE.cameras[0], sensing="fast"),))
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
    (["--seeds", "0"], None, r"--seeds '0': expected an integer from 1 to 10 \(each seed runs every run "
                             r"of the "
                             r"comparison again\)$"),
    (["--seeds", "-2"], None, r"--seeds '-2': expected an integer from 1 to 10"),
    (["--seeds", "2.5"], None, r"--seeds '2.5': expected an integer from 1 to 10"),
    (["--seeds", "11"], None, r"--seeds '11': expected an integer from 1 to 10"),
    (["--transient", "1.5"], None, r"the steady part must start inside the run \(0 < t < duration = 1 s\): "
                                   r"--transient 1.5 s does not$"),
    (["--pixel-noise", "-1"], None, r"--pixel-noise -1: expected a number >= 0 \(grey levels\)$"),
    (["--no-video", "--video", "vision"], None, r"--no-video and --video contradict each other"),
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
        runs = {"ideal": {"sync": {"status": "ok"}}, "encoder": {"sync": status[state]}}
        return cmp.CompareResult(target.path, {"status": runs}, "the table", [], "every metric")

    monkeypatch.setattr("visionsync.comparison.compare.run_compare", fake)  # what the command calls
    args = ["compare", "pot_carry_encoder", "--out", str(tmp_path / "c")]
    for state, extra, expect in (("ok", [], 0), ("stop", [], 3), ("stop", ["--allow-stopped"], 0)):
        assert main([*args, *extra]) == expect
        captured = capsys.readouterr()
        assert "the table" in captured.out and "every metric" not in captured.out
        assert ("some runs stopped" in captured.err) == (state == "stop")
        # the reference finishing ranks nothing: only a run of real feedback is a contender
        assert ("no synchronized run of real feedback finished: nothing is ranked" in captured.err) == (
            state == "stop")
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
    doc = {"headline": headline(rows, {}, (), 0.5), "skipped": {},
           "versions": {"visionsync": "0.1.0", "git_commit": None},
           "provenance": {"command": ["visionsync", "compare", "--out", "x"],
                          "date": "2026-12-21T00:00:00+00:00"}}
    from visionsync.comparison.report import markdown_report
    from visionsync.comparison.report_html import html_report

    md = markdown_report(doc, rows, BASE)
    page = html_report(doc, rows, BASE)
    assert "| status | ok | ok | diverged at 1.01 s | ok |" in md
    assert "stopped at 0.17 s" in md and "stopped at 0.17 s" in page
    assert '<td class="num stopped">176.60</td>' in page and '<td class="num best">0.070 ★</td>' in page
    assert '<td class="bad">diverged at 0.17&nbsp;s</td>' in page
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
