"""``visionsync tune``: the box and its log map, feasibility, the compass search's convergence on a
known bowl, the latency bisection's resolution, a real tiny tune (deterministic, never worse than
the thesis's gains) and the command line's faults."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from visionsync.cli import main
from visionsync.config import ExperimentConfig, dumps_config, from_dict, to_dict
from visionsync.errors import ConfigError
from visionsync.presets import load_preset
from visionsync.sweep import CaseJob, run_case
from visionsync.sweep.keys import set_key
from visionsync.sweep.tune import (
    MIN_STEP,
    THESIS_GAINS,
    Conditions,
    HeldPool,
    SearchSpace,
    apply_conditions,
    base_gains,
    best_of,
    boundaries,
    default_base,
    judge,
    run_tune,
    screen_size,
)
from visionsync.sweep.tune_report import tune_document, tune_markdown, tune_table

SPACE = SearchSpace()
#: The fake task's unconstrained optimum in unit coordinates (Λ, K_d, K_ε, β).
OPT = (0.3, 0.7, 0.55, 0.62)
#: The fake's constraints: peak torque 40 + 400 (z_kd − ½) N m (100 at z_kd = 0.65); stable while
#: z_beta <= ½ + (0.05 s − latency) / 1 s, i.e. at the tuned latency 0.05 s while z_beta <= ½.
LATENCY = 0.05


def _gains(config: dict[str, Any]) -> dict[str, float]:
    c = config["controller"]
    return {"lambda": c["lambda"][0], "k_d": c["k_d"][0], "k_eps": c["coupling"]["k_eps"][0],
            "beta": c["coupling"]["beta"][0]}


def fake_task(job: CaseJob) -> dict[str, Any]:
    """A separable bowl in the box's unit coordinates, with a torque and a stability constraint."""
    z = SPACE.encode(_gains(job.config))
    latency = next(s["latency"] for s in job.config["sensors"] if s["kind"] == "camera")
    stable = z[3] <= 0.5 + (LATENCY - latency)
    metrics = {
        "max_abs_sync_error_m": 1e-3 * (1.0 + sum((a - b) ** 2 for a, b in zip(z, OPT))),
        "peak_torque_left_1_Nm": 40.0 + 400.0 * (z[1] - 0.5),
        "peak_torque_right_2_Nm": 30.0,
    }
    return {"case": job.key, "status": "ok" if stable else "diverged",
            "message": "" if stable else "stopped", "wall_s": 0.0, "metrics": metrics}


def _run(runs: list[tuple[str, float, float]]) -> list[dict[str, Any]]:
    return [{"seed": i, "status": s, "message": "" if s == "ok" else "stopped",
             "metrics": {"max_abs_sync_error_m": err, "peak_torque_left_1_Nm": tau}}
            for i, (s, err, tau) in enumerate(runs)]


# --- the box ------------------------------------------------------------------------------------


def test_box_bounds_and_log_map_round_trip() -> None:
    b = SPACE.bounds()
    assert b == {"lambda": (1.0, 100.0), "k_d": (8.0, 800.0), "k_eps": (1.0, 100.0), "beta": (7.5, 750.0)}
    assert SPACE.encode(THESIS_GAINS) == (0.5, 0.5, 0.5, 0.5)  # exactly: z = ½ is the centre
    assert SPACE.decode((0.5,) * 4) == dict(THESIS_GAINS)
    for corner, end in ((0.0, 0), (1.0, 1)):
        assert SPACE.decode((corner,) * 4) == pytest.approx({k: v[end] for k, v in b.items()}, rel=1e-15)
    # log map: equal steps in z are equal ratios in gain (a quarter of the box: 10^0.5)
    g1, g2 = SPACE.decode((0.25, 0.5, 0.5, 0.5)), SPACE.decode((0.5, 0.5, 0.5, 0.5))
    assert g2["lambda"] / g1["lambda"] == pytest.approx(10**0.5, rel=1e-14)
    for z in ((0.1, 0.9, 0.33, 0.71), (0.0, 1.0, 0.5, 0.123456789)):
        assert SPACE.encode(SPACE.decode(z)) == pytest.approx(z, abs=1e-14)
    with pytest.raises(ConfigError, match=r"gain beta = 800 is outside the box \[7.5, 750\]"):
        SPACE.encode({**THESIS_GAINS, "beta": 800.0})
    with pytest.raises(ConfigError, match="factor must be a number > 1"):
        SearchSpace(factor=1.0)


def test_conditions_set_the_cameras_the_link_and_the_thesis_gains() -> None:
    data = apply_conditions(default_base(), Conditions(latency=0.04, noise=3.0, delay=0.01))
    cams = [s for s in data["sensors"] if s["kind"] == "camera"]
    assert [(c["latency"], c["pixel_noise"]) for c in cams] == [(0.04, 3.0)]
    assert data["link"]["delay"] == 0.01 and data["sensors"][0] == {**data["sensors"][0], "kind": "encoder",
                                                                     "latency": 0.0}
    ctl = data["controller"]
    assert ctl["coupling"]["beta"] == [75.0, 75.0] and ctl["k_d"] == [80.0, 80.0]
    enc = apply_conditions(load_preset("pot_carry_encoder"), Conditions(latency=0.002))
    assert [(s["kind"], s["latency"]) for s in enc["sensors"]] == [("encoder", 0.002)]
    with pytest.raises(ConfigError, match="latency must be a finite number >= 0, got -1"):
        Conditions(latency=-1.0)


def test_screen_size_is_a_power_of_two_in_half_the_budget() -> None:
    assert [screen_size(n) for n in (1, 2, 3, 4, 8, 63, 64, 100)] == [0, 1, 1, 2, 4, 16, 32, 32]


# --- feasibility --------------------------------------------------------------------------------


def test_infeasible_candidates_are_penalised_and_never_chosen() -> None:
    obj, stable, why = judge(_run([("ok", 1e-3, 50.0), ("diverged", 1e-6, 50.0)]), 100.0)
    assert (obj, stable) == (math.inf, False) and why.startswith("seed 1: diverged")
    obj, stable, why = judge(_run([("ok", 1e-3, 50.0), ("ok", 2e-4, 100.5)]), 100.0)
    assert (obj, stable) == (math.inf, True) and "peak torque 100.5 N m > 100 N m" in why
    obj, stable, why = judge(_run([("ok", 1e-3, 50.0), ("ok", 2e-3, 100.0)]), 100.0)
    assert (obj, stable, why) == (2e-3, True, "")  # the worst seed; the bound itself is allowed
    runs = _run([("ok", 1e-3, 50.0)])
    runs[0]["metrics"]["max_abs_object_error_m"] = 0.021
    assert judge(runs, 100.0, object_max=0.03) == (1e-3, True, "")
    obj, stable, why = judge(runs, 100.0, object_max=0.02)
    assert (obj, stable) == (math.inf, True) and why == "seed 0: pot error 21 mm > 20 mm"
    # best_of: the least objective among the feasible, whatever the infeasible ones measured
    from visionsync.sweep.tune import Evaluation

    def ev(n: int, runs: list[tuple[str, float, float]]) -> Evaluation:
        o, s, r = judge(_run(runs), 100.0)
        return Evaluation(n, "screen", {}, 0.0, tuple(_run(runs)), o, s, r)

    evs = [ev(0, [("ok", 3e-3, 50.0)]), ev(1, [("diverged", 1e-9, 1e6)]), ev(2, [("ok", 1e-4, 150.0)]),
           ev(3, [("ok", 2e-3, 99.0)]), ev(4, [("ok", 2e-3, 10.0)])]
    assert best_of(evs) is evs[3]  # a tie goes to the first evaluated
    assert best_of(evs[1:3]) is None


def test_search_converges_to_the_constrained_optimum_and_never_picks_infeasible() -> None:
    """On a separable bowl, a compass search that stops with no improving ±h move along any axis
    is within h of the constrained optimum on each axis (h = MIN_STEP, its last step)."""
    res = run_tune(default_base(), Conditions(latency=LATENCY), budget=2000, backend="serial",
                   task=fake_task, margin_resolution=1e-3)
    best = res.best
    assert best is not None and best.feasible and best.peak_torque <= 100.0
    assert res.thesis.number == 0 and res.thesis.gains == dict(THESIS_GAINS)
    assert best.objective <= res.thesis.objective
    z = SPACE.encode(best.gains)
    constrained = (OPT[0], 0.65, OPT[2], 0.5)  # K_d by the torque bound, β by stability
    for axis in (0, 2):
        assert abs(z[axis] - constrained[axis]) <= MIN_STEP / 2 + 1e-12
    for axis in (1, 3):
        assert constrained[axis] - MIN_STEP - 1e-12 <= z[axis] <= constrained[axis] + 1e-12
    search = [e for e in res.evaluations if e.phase != "margin"]
    assert len(search) < 2000  # it stopped by its step, not by the budget
    for e in search:
        ze = SPACE.encode(e.gains)
        if ze[3] > 0.5 or e.peak_torque > 100.0:
            assert not e.feasible and e.objective == math.inf
    # margins: the thesis's (z_beta = ½) is stable exactly up to L; the tuned one up to 0.55 − z_beta
    for name, edge in (("thesis", LATENCY), ("tuned", 0.5 + LATENCY - z[3])):
        m = res.margins[name]
        assert m.last_ok is not None and m.first_bad is not None
        assert m.last_ok <= edge < m.first_bad and m.first_bad - m.last_ok <= 1e-3
    assert res.margins["thesis"].margin == 0.0
    # same seed, same document; another seed screens other points
    again = run_tune(default_base(), Conditions(latency=LATENCY), budget=2000, backend="serial",
                     task=fake_task, margin_resolution=1e-3)
    assert tune_document(again) == tune_document(res)
    other = run_tune(default_base(), Conditions(latency=LATENCY), budget=8, seed=1, backend="serial",
                     task=fake_task)
    assert other.evaluations[1].gains != res.evaluations[1].gains


def test_a_screen_without_a_feasible_point_goes_on_until_the_budget_is_spent() -> None:
    """At 0.6 s nothing is stable (z_beta <= -0.05): 4 Sobol' points, 4 more, the last 1 (budget 10)."""
    res = run_tune(default_base(), Conditions(latency=0.6), budget=10, backend="serial", task=fake_task)
    assert res.best is None and [e.phase for e in res.evaluations[:10]] == ["thesis"] + ["screen"] * 9
    assert len({tuple(e.gains.values()) for e in res.evaluations[:10]}) == 10  # 10 distinct points
    m = res.margins["thesis"]  # unstable at L, stable at 0: the boundary 0.05 s found below L
    assert m.last_ok is not None and m.first_bad is not None
    assert m.last_ok <= 0.05 < m.first_bad and m.first_bad - m.last_ok <= 1e-3
    assert "no candidate evaluated is feasible" in tune_table(res)


def _with(**keys: Any) -> ExperimentConfig:
    data = to_dict(default_base())
    for k, v in keys.items():
        set_key(data, k.replace("__", "."), v)
    return from_dict(ExperimentConfig, data)


def test_the_bases_own_gains_are_candidate_1_when_they_lie_in_the_box() -> None:
    own = _with(controller__coupling__beta=10.0, controller__coupling__k_eps=2.0)
    assert base_gains(own, SPACE) == {"lambda": 10.0, "k_d": 80.0, "k_eps": 2.0, "beta": 10.0}
    res = run_tune(own, Conditions(latency=LATENCY), budget=4, backend="serial", task=fake_task)
    assert [e.phase for e in res.evaluations if e.phase != "margin"] == ["thesis", "base", "screen", "screen"]
    assert res.evaluations[1].gains == {"lambda": 10.0, "k_d": 80.0, "k_eps": 2.0, "beta": 10.0}
    assert base_gains(default_base(), SPACE) is None  # the thesis's own: already candidate 0
    assert base_gains(_with(controller__coupling__beta=1000.0), SPACE) is None  # outside the box
    assert base_gains(_with(controller__k_d=[80.0, 90.0]), SPACE) is None  # not one number


# --- the latency bisection ----------------------------------------------------------------------


@pytest.mark.parametrize("points, rounds", [(1, 8), (2, 5), (3, 4)])
def test_bisection_finds_a_known_boundary_to_its_resolution(points: int, rounds: int) -> None:
    """Width 0.2 s to 1 ms: ⌈log_(k+1)(200)⌉ rounds of k points (8, 5, 4), each bracket at once."""
    edges = (0.0737, 0.15, 0.0123)
    calls: list[int] = []

    def holds(queries: list[tuple[int, float]]) -> list[bool]:
        calls.append(len(queries))
        return [x < edges[i] for i, x in queries]

    out = boundaries([(0.0, 0.2)] * 3, holds, 1e-3, points)
    assert len(calls) == rounds and calls[0] == 3 * points
    for (lo, hi), edge in zip(out, edges):
        assert lo < edge <= hi and hi - lo <= 1e-3


# --- a real tune --------------------------------------------------------------------------------


def _short_fused() -> ExperimentConfig:
    data = to_dict(default_base())
    set_key(data, "estimator.base_bias", True)  # fused
    set_key(data, "duration", 1.0)
    return from_dict(ExperimentConfig, data)


@pytest.mark.slow
def test_a_real_tune_is_never_worse_than_the_thesis_and_repeats_bit_for_bit() -> None:
    """Fused camera loop, 1 s runs, 33 ms: the serial run and a 1-worker pool give the same document."""
    base, cond = _short_fused(), Conditions(latency=0.033)
    res = run_tune(base, cond, budget=4, backend="serial", margin_resolution=0.02)
    assert res.thesis.feasible and res.best is not None
    assert res.best.objective <= res.thesis.objective
    # the thesis's objective is what `run` measures for that config (an independent run)
    cfg = apply_conditions(base, cond) | {"seed": 0}
    row = run_case(CaseJob("thesis", cfg))
    assert row["status"] == "ok"
    assert res.thesis.objective == row["metrics"]["max_abs_sync_error_m"]
    again = run_tune(base, cond, budget=4, backend=HeldPool(1), margin_resolution=0.02)
    assert tune_document(again) == tune_document(res)
    text = tune_table(res)
    assert "margin to instability [ms]" in text and f"{res.best.objective * 1e3:.3f}" in text
    assert "| max sync error [mm] |" in tune_markdown(res)
    assert f"{res.best.object_error * 1e3:.3f}" in text  # the pot's error, reported beside


# --- the command line ---------------------------------------------------------------------------


def _rc(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse
        return int(exc.code or 0)


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    lines = [line for line in err if "error:" in line]
    assert len(lines) == 1 and not any("Traceback" in line for line in err), err
    return lines[0]


@pytest.mark.parametrize("args, match", [
    (["--latency", "-0.01"], "argument --latency: must be a number in 0..inf s, got -0.01"),
    (["--latency", "nan"], "argument --latency: must be a number in 0..inf s, got nan"),
    (["--latency", "soon"], "argument --latency: expected a number, got 'soon'"),
    (["--noise", "-1"], "argument --noise: must be a number in 0..inf grey levels, got -1"),
    (["--delay", "inf"], "argument --delay: must be a number in 0..inf s, got inf"),
    (["--torque-max", "0"], "argument --torque-max: must be a number > 0 N m, got 0"),
    (["--object-max", "0"], "argument --object-max: must be a number > 0 m, got 0"),
    (["--box", "1"], "argument --box: must be a number > 1, got 1"),
    (["--budget", "0"], "argument --budget: must be an integer >= 1, got 0"),
    (["--seeds", "0"], "argument --seeds: must be an integer >= 1, got 0"),
    (["--workers", "0"], "argument --workers: must be an integer >= 1, got 0"),
    (["--latency", "6"], "sensors[side].latency = 6 s is not shorter than the run (5 s)"),
    (["pot_carry_encoder", "--noise", "2"], "--noise sets the loop cameras' pixel_noise"),
    (["task_space"], "the base needs two arms and controller.coupling.kind = 'cross'"),
    (["no_such_preset"], "no config file 'no_such_preset' and no such preset"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    args: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    assert _rc(["tune", *args, "--out", str(out), "--quiet"]) == 2
    assert match in _one_error(capsys)
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_cli_writes_the_folder_and_refuses_an_existing_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = to_dict(load_preset("pot_carry_encoder"))
    data["duration"] = 0.5
    base = tmp_path / "base.toml"
    base.write_text(dumps_config(from_dict(ExperimentConfig, data)))
    out = tmp_path / "t"
    argv = ["tune", str(base), "--latency", "0", "--budget", "2", "--workers", "1", "--out", str(out)]
    assert _rc(argv) == 0
    printed = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["tune.json", "tune.md"]
    doc = json.loads((out / "tune.json").read_text())
    assert doc["thesis"]["gains"] == dict(THESIS_GAINS) and doc["conditions"]["latency_s"] == 0.0
    assert len([e for e in doc["evaluations"] if e["phase"] != "margin"]) == 2
    assert doc["best"]["objective_m"] <= doc["thesis"]["objective_m"]
    assert "margin to instability [ms]" in printed and f"wrote {out / 'tune.json'}" in printed
    before = (out / "tune.json").read_bytes()
    assert _rc(argv) == 2
    assert "already exists and is not empty" in _one_error(capsys)
    assert _rc([*argv, "--force"]) == 0
    assert (out / "tune.json").read_bytes() == before  # same seed, same file byte for byte
