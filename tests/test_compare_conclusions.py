"""What ``visionsync compare`` concludes, from rows built for each case: the declared criterion
first, a winner only beyond the seeds' spread, every cost named, each claim checked seed by seed,
the reference explained where a mode beats it, and each stop's cause found by counterfactual
(another estimator, the sensors, the base error, the controller) from the records of the stops."""

from __future__ import annotations

import dataclasses as dc

import pytest
from compare_cases import BASE, base_exact, measured_rows, row

from visionsync.comparison.causes import counterfactual_plan, stop_cause
from visionsync.comparison.headline import cause_text, display_names, headline, seeds_text, what_stopped
from visionsync.comparison.rank import claims, costs, rank
from visionsync.comparison.rows import BASE_EXACT, CRITERION
from visionsync.comparison.seeds import MAX_SEEDS, check_seeds, fold_facts, mean_metrics
from visionsync.config import replace_config
from visionsync.errors import ConfigError
from visionsync.experiment.stops import Stop, nonfinite_state, point_lost, runaway_torque, singular_jacobian


# ------------------------------------------------------------------ the headline of the measured shape
def test_the_criterion_comes_first_then_the_winner_the_reference_and_the_stops() -> None:
    s = headline(measured_rows(), {}, [base_exact()], 0.5)
    assert s[0] == ("Ranked by the RMS synchronization error after the start-up transient (t ≥ 0.5 s) of the "
                    "synchronized runs of real feedback that finish with the grasp held, on one seed; a "
                    "margin within the spread across the seeds, or under 1 %, is a tie. ideal, the true "
                    "state, is the reference, not a contender and not a bound.")
    # 0.11 / 0.070 = 1.57: the steady RMS ranks, not the transient peak (fused's 0.27 mm against 0.15)
    assert s[1] == ("vision (dynamics) holds the pot best with synchronization: its steady RMS sync error is "
                    "0.070 mm, 1.6× less than fused (kalman)'s 0.11 mm, the next best; its transient peak is "
                    "0.15 mm and its peak internal force 79 N.")
    assert s[2] == ("The ideal reference (the true state) holds 0.035 mm steady (0.19 mm transient peak); no "
                    "mode beats it.")
    assert s[3].startswith("Synchronization cuts the steady RMS sync error 217× under vision (dynamics) "
                           "(15.2 → 0.070 mm), 18× under vision_only (dynamics) (15.8 → 0.90 mm)")
    assert s[3].endswith("and 429× under ideal (15.0 → 0.035 mm).")  # the reference last
    assert s[4] == ("What it costs (every key metric it worsens by 5 % or more): vision (dynamics) 24 N more "
                    "peak internal force; vision_only (dynamics) 40 N more peak internal force; fused "
                    "(dynamics) 11 N more peak internal force; fused (kalman) 17 N more peak internal force; "
                    "ideal nothing.")
    assert s[5] == (
        "Three modes stop: encoder at 1.01 s with synchronization (a singular Jacobian of the right arm, "
        "|sin q₂| = 0.004): the 5 mm base error: with it removed the same run finishes (0.050 mm steady "
        "RMS); on the welded pot it is a constraint the arms fight over; vision (kalman) at 0.17 s with "
        "synchronization (a runaway torque of 1.1·10⁷ N m on the right arm): its estimator: the same sensors "
        "under dynamics finish (0.070 mm steady RMS); vision_only (kalman) with and without synchronization "
        "(0.37 s, 0.29 s; a runaway torque of 1.1·10⁷ N m on the right arm): its estimator: the same sensors "
        "under dynamics finish (0.90 mm steady RMS).")
    assert len(s) == 6  # one seed: no seeds sentence


def test_nothing_is_ranked_when_no_synchronized_run_finishes() -> None:
    rows = [row(c, "sync", "diverged", (0.2, "torque")) for c in ("encoder", "vision:dynamics")]
    rows += [row("ideal", "sync", rms=0.04e-3), row("ideal", "nosync"), row("encoder", "nosync"),
             row("vision:dynamics", "nosync")]
    s = headline(rows, {}, (), 0.5)
    assert s[1] == ("No synchronized run of real feedback finishes with the grasp held: nothing is ranked "
                    "(the ideal reference finishes at 0.040 mm).")
    assert rank(rows).order == () and rank(rows).winner is None


# ------------------------------------------------------------------ a winner beyond the spread
def _two(a: list[float], b: list[float]) -> list:
    return [row("vision:dynamics", "sync", seeds=[{CRITERION: v} for v in a]),
            row("fused:dynamics", "sync", seeds=[{CRITERION: v} for v in b])]


def test_a_margin_within_the_seeds_spread_is_a_tie() -> None:
    rows = _two([0.045e-3, 0.050e-3, 0.055e-3], [0.050e-3, 0.060e-3, 0.070e-3])  # means 0.050, 0.060
    r = rank(rows)
    assert r.winner is None and [t.column for t in r.tied] == ["vision:dynamics", "fused:dynamics"]
    assert r.margin == pytest.approx(0.010e-3) and r.spread == pytest.approx(0.020e-3)
    assert headline(rows, {}, (), 0.5)[1] == (  # one estimator: the columns by their modes
        "vision and fused are indistinguishable on this task: their steady RMS sync errors (vision 0.050 mm, "
        "fused 0.060 mm) differ by 0.010 mm, within the spread across the seeds (0.020 mm).")


def test_a_margin_beyond_the_spread_names_the_winner_on_every_seed() -> None:
    rows = _two([0.049e-3, 0.050e-3, 0.051e-3], [0.069e-3, 0.070e-3, 0.071e-3])
    r = rank(rows)
    assert r.winner is not None and r.winner.column == "vision:dynamics" and r.holds_on == (3, 3)
    assert headline(rows, {}, (), 0.5)[1] == (
        "vision holds the pot best with synchronization: its steady RMS sync error is 0.050 mm (0.049–0.051 "
        "over 3 seeds), 1.4× less than fused's 0.070 mm, the next best, on every seed; its transient peak is "
        "3.00 mm and its peak internal force 40 N.")
    names = display_names(rows)
    assert claims(rows, names)[0].__dict__ == {
        "text": "vision has the least steady RMS sync error of the 2 contenders", "held": 3, "of": 3}


def test_one_seed_ties_below_one_percent() -> None:
    rows = [row("vision:dynamics", "sync", rms=0.0500e-3), row("fused:dynamics", "sync", rms=0.0504e-3)]
    r = rank(rows)
    assert r.winner is None and r.threshold == pytest.approx(0.01 * 0.05e-3) and r.spread == 0.0
    assert "within 1 % of the least, what one seed can tell" in headline(rows, {}, (), 0.5)[1]


def test_a_run_that_loses_the_grasp_is_no_contender() -> None:
    rows = [row("vision:dynamics", "sync", rms=0.01e-3, grasp_held=0.0),
            row("fused:dynamics", "sync", rms=0.05e-3)]
    assert [r.column for r in rank(rows).order] == ["fused:dynamics"]
    once = row("vision:dynamics", "sync", rms=0.01e-3, seeds=[{"grasp_held": v} for v in (1.0, 0.0, 1.0)])
    assert [r.column for r in rank([once, rows[1]]).order] == ["fused:dynamics"]  # held on 2 of 3 seeds


# ------------------------------------------------------------------ every cost, beyond the spread
def test_a_cost_beyond_the_spread_is_named_and_one_within_it_is_not() -> None:
    force = {"max_abs_internal_force_steady_N"}
    def seeds(*values: float) -> list[dict[str, float]]:
        return [{"max_abs_internal_force_steady_N": v} for v in values]

    nosync = row("fused:dynamics", "nosync", seeds=seeds(40, 41, 42))
    tight = row("fused:dynamics", "sync", seeds=seeds(70, 80, 90))
    (cost,) = [c for c in costs(tight, nosync) if c.name in force]
    assert (cost.delta, cost.threshold, cost.holds_on) == (pytest.approx(39.0), pytest.approx(20.0), (3, 3))
    wide = row("fused:dynamics", "sync", seeds=seeds(30, 60, 90))
    assert [c for c in costs(wide, nosync) if c.name in force] == []  # 19 N more, but a 60 N spread


def test_every_kind_of_cost_is_named() -> None:
    worse = {"max_abs_internal_force_steady_N": 79.0, "chatter_tv_Nm_per_s": 900.0,
             "rms_tracking_error_right_steady_m": 9.0e-3, "rms_pot_error_steady_m": 9.6e-3,
             "rms_torque_right_steady_Nm": 35.0}
    sync, nosync = row("vision:dynamics", "sync", **worse), row("vision:dynamics", "nosync")
    assert [(c.label, round(c.delta * c.scale, 3)) for c in costs(sync, nosync)] == [
        ("peak internal force", 39.0), ("chatter (TV of τ)", 500.0),
        ("RMS tracking error on the right arm", 2.0),
        ("RMS pot error", 3.6), ("RMS joint torque on the right arm", 25.0)]


# ------------------------------------------------------------------ the reference, and wind-up
def test_a_mode_that_beats_the_reference_is_explained_from_its_integral() -> None:
    wound = {"rms_pot_error_steady_m": 0.5e-3, "final_beta_eps_int_left_m": 8.1e-3,
             "final_beta_eps_int_right_m": 8.1e-3, "final_beta_eps_int_m": 8.1e-3,
             "max_abs_internal_force_steady_N": 79.0}
    ref = {"rms_pot_error_steady_m": 9.6e-3, "final_beta_eps_int_left_m": 2e-3,
           "final_beta_eps_int_right_m": 2e-3, "final_beta_eps_int_m": 2e-3,
           "max_abs_internal_force_steady_N": 39.0}
    rows = [row("ideal", "sync", rms=0.035e-3, **ref), row("vision:dynamics", "sync", rms=0.070e-3, **wound)]
    assert headline(rows, {}, (), 0.5)[2] == (
        "The ideal reference (the true state) holds 0.035 mm steady (3.00 mm transient peak); where a mode "
        "beats it: vision's steady RMS pot error is 0.50 mm against 9.60 mm, with its integral β∫ε at 8.10 "
        "mm at the end against 2.00 mm and 79 N of internal force against 39 N: on the welded pot ε cannot "
        "reach zero, so the integral of an offset in the measured ε shifts both arms' references — wind-up, "
        "not better feedback.")


def test_a_mode_that_beats_the_reference_with_its_integral_turned_the_other_way() -> None:
    both = {"final_beta_eps_int_m": 7.6e-3, "max_abs_internal_force_steady_N": 40.0}
    rows = [row("ideal", "sync", rms=0.035e-3, rms_pot_error_steady_m=8.7e-3,
                final_beta_eps_int_left_x_m=1e-3, final_beta_eps_int_left_y_m=-7.5e-3, **both),
            row("vision:dynamics", "sync", rms=0.070e-3, rms_pot_error_steady_m=5.4e-3,
                final_beta_eps_int_left_x_m=-1e-3, final_beta_eps_int_left_y_m=9.0e-3,
                **(both | {"final_beta_eps_int_m": 9.1e-3}))]
    assert headline(rows, {}, (), 0.5)[2].endswith(
        "where a mode beats it: vision's steady RMS pot error is 5.40 mm against 8.70 mm: both integrals "
        "wound up (β∫ε at the end 9.10 mm against 7.60 mm), in opposite directions (the left arm's (−1.00, "
        "9.00) mm against (1.00, −7.50) mm) and 40 N of internal force against 40 N: on the welded pot ε "
        "cannot reach "
        "zero, so the integral of an offset in the measured ε shifts both arms' references — wind-up, not "
        "better feedback, its direction set by µm-level offsets.")


# ------------------------------------------------------------------ causes by counterfactual
def _cause(rows: list, key: tuple[str, str], extra: tuple = ()) -> tuple[str, list[str], str]:
    r = next(x for x in rows if x.key == key)
    c = stop_cause(r, rows, extra)
    return c.part, [e.column for e in c.evidence], cause_text(c, r, display_names(rows))


def test_the_estimator_where_the_same_sensors_finish_under_another() -> None:
    rows = [row("vision:kalman", "sync", "diverged", (0.17, "torque")), row("vision:kalman", "nosync"),
            row("vision:dynamics", "sync", rms=0.07e-3), row("vision:dynamics", "nosync")]
    assert _cause(rows, ("vision:kalman", "sync")) == (
        "estimator", ["vision:dynamics"], "its estimator: the same sensors under dynamics finish (0.070 mm "
                                          "steady RMS)")


def test_the_estimator_is_judged_against_the_same_sensors_only() -> None:
    """A user's column on other sensors (``vision@mocap:dynamics``) is no sibling of the cameras'
    columns: it finishing says nothing of the cameras' estimator."""
    mocap = [dc.replace(row("vision:dynamics", r, rms=0.05e-3), points="mocap") for r in ("sync", "nosync")]
    rows = [row("vision:kalman", "sync", "diverged", (0.17, "torque")), row("vision:kalman", "nosync"),
            row("vision:dynamics", "sync", "diverged", (0.3, "torque")), row("vision:dynamics", "nosync"),
            *mocap]
    assert mocap[0].column == "vision@mocap:dynamics"
    part, evidence, _ = _cause(rows, ("vision:kalman", "sync"))
    assert (part, evidence) == ("sensors", ["vision:dynamics"])
    rows[2] = row("vision:dynamics", "sync", rms=0.07e-3)
    part, evidence, _ = _cause(rows, ("vision:kalman", "sync"))
    assert (part, evidence) == ("estimator", ["vision:dynamics"])  # the mocap column not among them


def test_the_sensors_where_no_estimator_finishes_with_them() -> None:
    rows = [row("vision:kalman", "sync", "diverged", (0.17, "torque")), row("vision:kalman", "nosync"),
            row("vision:dynamics", "sync", "diverged", (0.3, "torque")), row("vision:dynamics", "nosync")]
    part, evidence, text = _cause(rows, ("vision:kalman", "sync"))
    assert (part, evidence) == ("sensors", ["vision:dynamics"])
    assert text == ("its sensors (a 60 Hz camera one frame late): no estimator the comparison ran (kalman "
                    "and dynamics) finishes with them; with synchronization only: the loop 2β + Λ ≈ 160 "
                    "rad/s against about 25 ms from capture to use")


def test_the_base_error_where_the_run_without_it_finishes() -> None:
    rows = [row("encoder", "sync", "diverged", (1.01, "singular")), row("encoder", "nosync")]
    assert counterfactual_plan(rows) == [("encoder", "sync", BASE_EXACT)]
    part, evidence, text = _cause(rows, ("encoder", "sync"), (base_exact(),))
    assert (part, evidence) == ("base_error", ["encoder"])
    assert text.startswith("the 5 mm base error: with it removed the same run finishes (0.050 mm steady RMS)")
    part, _, text = _cause(rows, ("encoder", "sync"), (base_exact(status="diverged"),))
    assert (part, text) == ("sensors", "its sensors (19-bit encoders): it stops with them even with the base "
                                       "error removed")


def test_no_counterfactual_for_a_camera_mode_or_an_exact_base() -> None:
    exact = replace_config(BASE, arms=tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in BASE.arms))
    rows = [row("vision:kalman", "sync", "diverged", (0.17, "torque")),
            row("encoder", "sync", "diverged", (1.0, "singular"), base=exact)]
    assert counterfactual_plan(rows) == []


def test_the_controller_where_the_true_state_stops_too() -> None:
    rows = [row("ideal", "sync", "diverged", (0.5, "torque")), row("ideal", "nosync"),
            row("fused:kalman", "sync", "diverged", (0.4, "torque")), row("fused:kalman", "nosync")]
    assert _cause(rows, ("fused:kalman", "sync"))[0::2] == (
        "controller", "the controller, not the feedback: the true state (ideal) stops in the same run")
    assert _cause(rows, ("ideal", "sync"))[0::2] == ("controller", "the controller itself: the true state "
                                                                   "stops")


def test_synchronization_where_only_the_run_without_it_stops() -> None:
    rows = [row("fused:kalman", "sync"), row("fused:kalman", "nosync", "diverged", (2.0, "torque"))]
    assert _cause(rows, ("fused:kalman", "nosync"))[0] == "synchronization"
    assert headline(rows, {}, (), 0.5)[-1] == (
        "One mode stops: fused at 2.00 s without synchronization (a runaway torque of 1.1·10⁷ N m on the "
        "right arm): the feedback without synchronization: with it the same feedback finishes.")


@pytest.mark.parametrize(("stop", "words"), [
    (runaway_torque(0.1, "right", (1.13e7, 2.0), 1e6), "a runaway torque of 1.1·10⁷ N m on the right arm"),
    (runaway_torque(0.1, "left", (float("nan"), 2.0), 1e6), "a non-finite torque on the left arm"),
    (singular_jacobian(0.1, "right", 0.00404, 0.05), "a singular Jacobian of the right arm, |sin q₂| = "
                                                     "0.004"),
    (point_lost(0.1, "left", "left/ee", 0.25), "a camera point lost on the left arm (coasting of 'left/ee' "
                                               "past 0.25 s, fallback 'stop')"),
    (nonfinite_state(0.1, None), "a non-finite state of an unactuated body"),
])
def test_what_stopped_a_run_is_read_from_its_record(stop: Stop, words: str) -> None:
    r = dc.replace(row("vision:kalman", "sync"), status="diverged", message="any words", stop=stop)
    assert what_stopped(r) == words
    assert r.stopped_at == 0.1
    assert Stop.from_dict(stop.to_dict()) == stop


# ------------------------------------------------------------------ seeds
def test_what_the_seeds_show() -> None:
    same = [row("encoder", "sync", seeds=[{}, {}, {}]), row("vision:dynamics", "sync", seeds=[{}, {}, {}])]
    names = display_names(same)
    assert seeds_text(same, names) == (
        "The 3 seeds coincide on every run: nothing in these runs draws from the seed (the camera has no "
        "pixel noise), so one seed is the whole story; compare --pixel-noise SIGMA adds noise to the "
        "cameras.")
    mixed = [same[0], row("vision:dynamics", "sync", seeds=[{CRITERION: v} for v in (1e-4, 2e-4, 3e-4)])]
    assert seeds_text(mixed, names) == ("The 3 seeds differ where the run draws noise (vision; the camera "
                                        "has no pixel noise) and coincide where nothing is random (encoder).")
    assert seeds_text([row("encoder", "sync")], {"encoder": "encoder"}).startswith("One seed:")


@pytest.mark.parametrize("bad", ["0", "-1", "2.5", "two", "", str(MAX_SEEDS + 1), True])
def test_seeds_must_be_an_integer_within_the_cap(bad: object) -> None:
    with pytest.raises(ConfigError, match=rf"^--seeds '.*': expected an integer from 1 to {MAX_SEEDS} "
                                          rf"\(each seed "
                       r"runs every run of the comparison again\)$"):
        check_seeds(bad)
    assert check_seeds("3") == 3 and check_seeds(MAX_SEEDS) == MAX_SEEDS


def test_seeds_fold_into_means_and_the_first_stop() -> None:
    assert mean_metrics([{"a": 1.0, "b": 2.0}, {"a": 3.0}]) == {"a": 2.0, "b": 2.0}
    assert mean_metrics([{"a": 1.0}, {"a": float("inf")}]) == {"a": float("inf")}  # an overflow stays
    stop = {"kind": "runaway_torque", "t": 0.2}
    folded = fold_facts([{"status": "ok", "message": "", "wall_s": 1.0, "t_end": 5.0},
                         {"status": "diverged", "message": "m", "wall_s": 0.5, "t_end": 0.2, "stop": stop}],
                        [0, 1])
    assert {k: folded[k] for k in ("status", "message", "wall_s", "t_end", "stop")} == {
        "status": "diverged", "message": "m", "wall_s": 1.5, "t_end": 0.2, "stop": stop}
    assert [s["status"] for s in folded["seeds"]] == ["ok", "diverged"]
