"""The compiled hot path against the Python loop, the reference (visionsync/experiment/compiled.py).

The C loop is a port of the Python loop operation for operation (the same order of floating-point
operations, libm's sin and cos, nearbyint for Python's round-half-even, no contraction into FMA),
so every recorded array must be the Python loop's bit for bit; a difference is reported with its
largest relative size against the 1e-12 budget the two paths are allowed where the operations
differ (none do today). Every preset runs on both paths (1 s of each here; every full reproduction
run in the slow test), then the parts the presets do not reach (sinusoid joint space with the
gravity model, sign and saturation robust terms, dead zone and projection, a full Γ, no
adaptation, slower encoders, an extrapolating link), and each way a run stops.
"""

from __future__ import annotations

import dataclasses as dc
import json
import logging
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from visionsync.config import ExperimentConfig, from_dict, to_dict
from visionsync.errors import ConfigError
from visionsync.experiment import compiled
from visionsync.experiment.runner import RunResult, simulate
from visionsync.experiment.setup import build_experiment
from visionsync.presets import load_preset, preset_names
from visionsync.sweep.keys import set_key

#: The two paths' budget where their operations differ (relative to each array's largest value).
BUDGET = 1e-12

needs_ext = pytest.mark.skipif(compiled.available() is not None, reason=f"{compiled.available()}")

#: Presets the compiled path cannot take, and why (the reason unsupported() gives).
UNSUPPORTED = {"pot_carry_vision": "sensors[side]: kind 'camera' (the C loop was not taught it"}


def _run(cfg: ExperimentConfig, hot_path: str, tweak: Any = None) -> RunResult:
    exp = build_experiment(compiled.with_hot_path(cfg, hot_path))
    if tweak is not None:
        tweak(exp)
    return simulate(exp)


def _assert_same(a: RunResult, b: RunResult) -> None:
    assert (a.status, a.message, a.stop) == (b.status, b.message, b.stop)
    assert a.info == b.info
    assert a.channels == b.channels
    assert sorted(a.arrays) == sorted(b.arrays)
    for name, x in a.arrays.items():
        y = b.arrays[name]
        assert x.shape == y.shape, name
        if x.tobytes() == y.tobytes():
            continue
        scale = np.nanmax(np.abs(x)) if x.size else 0.0
        rel = np.nanmax(np.abs(x - y)) / scale if scale > 0 else math.inf
        pytest.fail(f"{name}: the compiled path differs from the Python loop by {rel:.3g} relative "
                    f"(bit for bit expected; budget {BUDGET:g})")


def _both(cfg: ExperimentConfig, tweak: Any = None) -> tuple[RunResult, RunResult]:
    a, b = _run(cfg, "python", tweak), _run(cfg, "compiled", tweak)
    _assert_same(a, b)
    assert (a.hot_path, b.hot_path) == (("python", "timing.hot_path = 'python'"), ("compiled", None))
    return a, b


def _short(name: str, duration: float = 1.0) -> ExperimentConfig:
    cfg = load_preset(name)
    return dc.replace(cfg, duration=min(duration, cfg.duration))


def _with(cfg: ExperimentConfig, **keys: Any) -> ExperimentConfig:
    data = to_dict(cfg)
    for k, v in keys.items():
        set_key(data, k.replace("__", "."), v)
    return from_dict(ExperimentConfig, data)


def test_every_preset_is_supported_or_named() -> None:
    """Each preset either runs compiled or is listed here with the reason the code gives."""
    for name in preset_names():
        why = compiled.unsupported(build_experiment(load_preset(name)))
        if name in UNSUPPORTED:
            assert why is not None and UNSUPPORTED[name] in why, (name, why)
        else:
            assert why is None, f"{name}: {why}"


@needs_ext
@pytest.mark.parametrize("name", [n for n in preset_names() if n not in UNSUPPORTED])
def test_presets_bit_for_bit(name: str) -> None:
    a, _ = _both(_short(name))
    assert a.status == "ok"
    assert len(a.arrays["t"]) >= 1001  # 1 s at 1 ms, the first and the last sample included


#: Parts the presets do not reach, each on a short run (key -> value, as `sweep --set` writes them).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "planar5_sign": ("joint_space", {"controller__model": "planar5",
                                     "controller__adaptation__gamma": [0.03, 0.05, 0.1, 0.1, 0.1],
                                     "controller__adaptation__theta_hat0": [0.0] * 5,
                                     "controller__robust__kind": "sign",
                                     "controller__robust__k": [2.0, 1.0]}),
    "saturation_deadzone_bounds": ("task_space", {
        "controller__robust__kind": "saturation", "controller__robust__k": [5.0, 5.0],
        "controller__robust__phi": [0.05, 0.1], "controller__adaptation__dead_zone": 0.002,
        "controller__adaptation__theta_min": [0.0, 0.0, 0.0],
        "controller__adaptation__theta_max": [0.05, 0.02, 0.02]}),
    "full_gamma": ("dual_arm", {"controller__adaptation__gamma": [[0.03, 0.01, 0.0], [0.01, 0.05, 0.0],
                                                                  [0.0, 0.0, 0.1]]}),
    "no_adaptation": ("pot_carry", {"controller__adaptation__law": "none",
                                    "controller__adaptation__theta_hat0": [0.1, 0.05, 0.05]}),
    "slow_encoder_extrapolate": ("pot_carry_encoder", {"feedback__period": 0.003, "feedback__phase": 0.001,
                                                       "link__missing": "extrapolate"}),
    "ideal_sensor_2ms": ("pot_carry", {"feedback__period": 0.0002}),
    "delayed_link": ("pot_carry_encoder", {"link__delay": 0.005}),
    "delayed_link_extrapolate": ("dual_arm", {"link__delay": 0.0023, "link__missing": "extrapolate"}),
    "heading_and_offset": ("pot_carry_encoder", {"arms__1__q0_offset_deg": [2.0, -3.0],
                                                 "arms__0__base_error": [0.002, -0.001, 1.5]}),
    "antiwindup_leak": ("pot_carry_encoder", {"controller__coupling__antiwindup": "leak",
                                              "controller__coupling__leak": 20.0}),
    "antiwindup_clamp": ("pot_carry_encoder", {"controller__coupling__antiwindup": "clamp",
                                               "controller__coupling__eps_int_max": 2e-6}),
}


@needs_ext
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_controller_parts_bit_for_bit(variant: str) -> None:
    preset, keys = VARIANTS[variant]
    cfg = _with(_short(preset, 0.5), **keys)
    assert compiled.unsupported(build_experiment(cfg)) is None
    _both(cfg)


@needs_ext
def test_runaway_torque_stops_alike() -> None:
    """A torque above the limit: the same stop, message, failure row and info on both paths."""
    a, _ = _both(_with(_short("pot_carry_encoder", 0.5), controller__torque_limit=1.0))
    assert a.status == "diverged" and "runaway torque" in a.message
    assert math.isnan(a.arrays["right/tau"][-1][0])  # the arm after the stopping one did not run
    assert a.stop is not None and (a.stop.kind, a.stop.arm, a.stop.quantity, a.stop.limit) == (
        "runaway_torque", "left", "|tau|", 1.0)
    assert a.stop.value == pytest.approx(np.abs(a.arrays["left/tau"][-1]).max())
    assert a.stop.t == pytest.approx(a.arrays["t"][-1])


@needs_ext
def test_singular_jacobian_stops_alike() -> None:
    def margin(exp: Any) -> None:  # a guard no configuration passes: singular at the first tick
        for a in exp.arms:
            a.controller.surface.min_abs_sin_q2 = 0.9999

    a, _ = _both(_short("task_space", 0.1), margin)
    assert a.status == "diverged" and "Jacobian is singular" in a.message
    assert len(a.arrays["t"]) == 1
    assert a.stop is not None and (a.stop.kind, a.stop.arm, a.stop.limit) == ("singular_jacobian", "arm",
                                                                                 0.9999)
    assert a.stop.value == pytest.approx(abs(math.sin(a.arrays["arm/q_meas"][0][1])))


@needs_ext
def test_nonfinite_state_stops_alike() -> None:
    def poison(exp: Any) -> None:
        exp.scene.data.qvel[0] = math.nan

    a, _ = _both(_short("dual_arm", 0.1), poison)
    assert a.status == "diverged" and "non-finite state of arm 'left'" in a.message
    assert a.stop is not None and (a.stop.kind, a.stop.arm, a.stop.t) == ("nonfinite_state", "left", 0.0)


@needs_ext
def test_progress_chunks_change_nothing() -> None:
    """The progress bar runs the C loop in chunks: the same arrays as one call."""
    cfg = compiled.with_hot_path(_short("pot_carry_encoder", 0.5), "compiled")
    a, b = simulate(build_experiment(cfg), progress=True), simulate(build_experiment(cfg))
    _assert_same(a, b)


@needs_ext
def test_parts_are_left_as_the_python_loop_leaves_them() -> None:
    """After a run the controllers, estimators, encoders and link hold the Python loop's state."""
    cfg = _with(_short("pot_carry_encoder", 0.3), link__delay=0.004)
    exps = {}
    for hp in ("python", "compiled"):
        exps[hp] = build_experiment(compiled.with_hot_path(cfg, hp))
        simulate(exps[hp])
    for pa, ca in zip(exps["python"].arms, exps["compiled"].arms):
        for attr in ("raw_state", "theta_used", "_err", "_now"):
            assert getattr(pa.controller, attr) == getattr(ca.controller, attr), attr
        assert pa.controller.adaptation.theta_hat == ca.controller.adaptation.theta_hat
        assert pa.controller.coupling.eps_int == ca.controller.coupling.eps_int
        assert pa.estimator.state(0.0) == ca.estimator.state(0.0)
    for ps, cs in zip(exps["python"].sensors, exps["compiled"].sensors):
        assert (ps.sensor._prev, ps.sensor._rate) == (cs.sensor._prev, cs.sensor._rate)  # type: ignore[attr-defined]
    pl, cl = exps["python"].link, exps["compiled"].link
    assert pl._latest == cl._latest
    for e in pl.endpoints:
        a, b = pl.lines[e], cl.lines[e]
        assert (a.sent, a.delivered, a.dropped, a._seq) == (b.sent, b.delivered, b.dropped, b._seq)
        assert sorted(a._queue) == sorted(b._queue) and len(a._queue) == 4  # 4 ms in flight


def test_compiled_refused_with_the_reason_and_the_fallback() -> None:
    """`compiled` asked for where it cannot run: one line naming why and the fallback; nothing runs."""
    exp = build_experiment(compiled.with_hot_path(_short("pot_carry_vision", 0.1), "compiled"))
    with pytest.raises(ConfigError, match=r"^timing.hot_path = 'compiled' cannot run 'pot_carry_vision': "
                       r"sensors\[side\]: kind 'camera' .*; use timing.hot_path = 'python' or "
                       r"'auto'") as info:
        simulate(exp)
    assert "\n" not in str(info.value)
    assert exp.scene.data.time == 0.0


def test_auto_falls_back_with_one_info_line(caplog: pytest.LogCaptureFixture) -> None:
    cfg = _with(_short("pot_carry_encoder", 0.1), link__loss=0.1)
    with caplog.at_level(logging.INFO, logger="visionsync.experiment.compiled"):
        r = simulate(build_experiment(cfg))
    lines = [rec.getMessage() for rec in caplog.records if rec.name == "visionsync.experiment.compiled"]
    assert len(lines) == 1
    assert "the Python loop (timing.hot_path = 'auto': a link with jitter or loss" in lines[0]
    _assert_same(r, _run(cfg, "python"))


def test_missing_build_refused_or_fallen_back(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the extension `compiled` is refused naming the build, `auto` runs the Python loop."""
    monkeypatch.setattr(compiled, "_ext", None)
    monkeypatch.setattr(compiled, "_ext_error", "the compiled hot path is not built (test)")
    cfg = _short("pot_carry_encoder", 0.1)
    with pytest.raises(ConfigError, match=r"is not built \(test\); use timing.hot_path = 'python'"):
        simulate(build_experiment(compiled.with_hot_path(cfg, "compiled")))
    assert simulate(build_experiment(cfg)).status == "ok"


def test_hot_path_key_is_checked() -> None:
    with pytest.raises(ConfigError, match="hot_path"):
        _with(_short("pot_carry_encoder"), timing__hot_path="fast")
    with pytest.raises(ConfigError, match="unknown hot path 'fast'; valid: python, compiled, auto"):
        compiled.with_hot_path(_short("pot_carry_encoder"), "fast")


REFERENCE = Path(__file__).parent / "data" / "reproduce_reference.json"


@needs_ext
@pytest.mark.slow
def test_every_reproduction_run_compiled_matches_the_reference() -> None:
    """Every run of `reproduce` and `reproduce --sensitivity` the compiled path takes gives the
    portable reference's digest (where this environment wrote it; the Python loop is held to the
    same digests by tests/test_bit_for_bit.py), and the runs it cannot take are the coupled pot's."""
    import importlib
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    script = importlib.import_module("reproduce_digest")
    record = json.loads(REFERENCE.read_text())
    if script.environment_differences(record["environment"], script.environment()):
        pytest.skip("the reference was written in another environment (tests/test_bit_for_bit.py "
                    "checks the tolerance there)")
    skipped = []
    for key, cfg in script._configs("compiled").items():
        exp = build_experiment(cfg)
        why = compiled.unsupported(exp)
        if why is not None:
            skipped.append(key)
            assert "coupled pot" in why, (key, why)
            continue
        r = simulate(exp)
        n = len(r.arrays["t"])
        assert f"{r.status}:{n}:{script.digest_of(r.arrays, n)}" == record["runs"][key], key
    assert all(k.startswith("coupled_pot/") for k in skipped) and len(skipped) <= 6


def _c_enums() -> dict[str, int]:
    """Every enumerator of hotloop.c with its value (C's rule: one more than the previous)."""
    import re

    text = (Path(compiled.__file__).with_name("hotloop.c")).read_text()
    out: dict[str, int] = {}
    for body in re.findall(r"enum\s*\{([^}]*)\}", re.sub(r"/\*.*?\*/", "", text, flags=re.S)):
        value = -1
        for item in (i.strip() for i in body.split(",")):
            if not item:
                continue
            name, _, expr = item.partition("=")
            value = _c_value(expr, out) if expr.strip() else value + 1
            out[name.strip()] = value
    return out


def _c_value(expr: str, known: dict[str, int]) -> int:
    """An enumerator's value: an integer, or a sum or difference of those before it."""
    import ast

    def value(node: ast.expr) -> int:
        if isinstance(node, ast.Constant) and isinstance(node.value, int):
            return node.value
        if isinstance(node, ast.Name):
            return known[node.id]
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)):
            a, b = value(node.left), value(node.right)
            return a + b if isinstance(node.op, ast.Add) else a - b
        raise ValueError(f"hotloop.c: enumerator value {expr!r} is not a sum of integers and names")

    return value(ast.parse(expr.strip(), mode="eval").body)


def test_the_array_layout_is_the_c_loops() -> None:
    """compiled.py packs the arrays with hotloop.c's layout: every shared name has one value."""
    enums = _c_enums()
    strides = {"_G_NI": "G_NI", "_GF_NF": "GF_NF", "_AI": "AI_STRIDE", "_AF": "AF_STRIDE", "_S": "S_STRIDE",
               "_SG": "SG_ARMS", "_Q": "Q_STRIDE", "_L": "L_STRIDE"}
    for py, c in strides.items():
        assert getattr(compiled, py) == enums[c], (py, c)
    # the controller's raw state, as its channels declare it, fills the slots hotloop.c gives it
    assert enums["S_HASRAW"] - enums["S_RAW"] == enums["W_RAW"] == compiled.RAW_WIDTH == 15
    assert enums["W_JOINT"] == compiled.JOINT_WIDTH == 4
    # the recorded row's widths are the slots' own, not literals that could drift from them
    source = re.sub(r"/\*.*?\*/", "", Path(compiled.__file__).with_name("hotloop.c").read_text(), flags=re.S)
    row = source[source.index("double *r = rec + row * width;"):source.index("row++;")]
    assert "W_JOINT + W_RAW + np" in row and "j < W_RAW" in row, "the recorded row's widths are the slots'"
    assert not re.search(r"< *\d|\b\d+ *\+", row), "a literal width of the recorded row in hotloop.c"
    shared = [n for n in enums if n.startswith(("AI_", "AF_", "S_", "SG_")) and hasattr(compiled, n)]
    assert len(shared) == 68  # 22 arm ints, 22 arm floats, 23 state slots, the log's row count
    for n in shared:
        assert getattr(compiled, n) == enums[n], n
    assert (compiled.OK, compiled.NONFINITE, compiled.TORQUE, compiled.SINGULAR) == (
        enums["HL_OK"], enums["HL_NONFINITE"], enums["HL_TORQUE"], enums["HL_SINGULAR"])


@pytest.mark.skipif(os.environ.get("CI") != "true", reason="CI installs with a C compiler; elsewhere "
                    "the Python loop is a valid install")
def test_ci_installs_the_compiled_hot_path() -> None:
    """Under CI (``CI=true``, scripts/install.sh with gcc) the extension is built, so the tests of
    the compiled path above run and do not skip."""
    assert compiled.available() is None, compiled.available()


# ------------------------------------------------------------------ what the C loop was taught
def test_an_option_value_it_was_not_taught_runs_in_python_with_the_reason(
        caplog: pytest.LogCaptureFixture) -> None:
    """A third ``link.missing`` (a value the schema does not hold, set past the config's own
    check as a new option would come): ``auto`` takes the Python loop and says why, ``compiled``
    refuses in one line; no C run as ``hold``."""
    cfg = _short("pot_carry_encoder", 0.05)
    exp = build_experiment(dc.replace(cfg, link=dc.replace(cfg.link)))  # a link of its own to change
    object.__setattr__(exp.config.link, "missing", "zero")  # the Python loop's link taught it
    why = "link.missing = 'zero' (the C loop was taught 'hold', 'extrapolate')"
    assert compiled.unsupported(exp) == why
    with caplog.at_level(logging.INFO, logger="visionsync.experiment.compiled"):
        assert not compiled.use_compiled(exp)
    assert [r.getMessage() for r in caplog.records] == [
        f"pot_carry_encoder: the Python loop (timing.hot_path = 'auto': {why})"]
    strict = build_experiment(compiled.with_hot_path(dc.replace(cfg, link=dc.replace(cfg.link)), "compiled"))
    object.__setattr__(strict.config.link, "missing", "zero")
    with pytest.raises(ConfigError, match=r"^timing.hot_path = 'compiled' cannot run 'pot_carry_encoder': "
                       r"link.missing = 'zero' \(the C loop was taught 'hold', 'extrapolate'\); use "):
        compiled.use_compiled(strict)


def test_a_field_added_since_runs_in_python_with_the_reason() -> None:
    """A field the adaptation law gained after the C loop was written (any value, even its
    default): the C loop would run the old law, so it is refused by name."""
    from visionsync.config import AdaptationConfig

    grown = dc.make_dataclass("GrownAdaptation", [("rate_limit", float, 0.0)], bases=(AdaptationConfig,),
                              frozen=True)
    cfg = _short("pot_carry_encoder", 0.05)
    cfg = dc.replace(cfg, controller=dc.replace(cfg.controller))  # a controller of its own to change
    old = cfg.controller.adaptation
    object.__setattr__(cfg.controller, "adaptation",
                       grown(**{f.name: getattr(old, f.name) for f in dc.fields(AdaptationConfig)}))
    assert compiled.unsupported(build_experiment(cfg)) == (
        "controller.adaptation.rate_limit: a field the C loop was not taught")
    assert compiled.untaught_option(_short("pot_carry_encoder")) is None


def _draw(rng: np.random.Generator) -> dict[str, Any]:
    """A random config mapping over the options the C loop was taught (:data:`compiled.C_SCHEMA`)."""
    preset = str(rng.choice(["pot_carry_encoder", "dual_arm", "joint_space", "task_space"]))
    base = load_preset(preset)
    data = to_dict(dc.replace(base, duration=0.02 if base.timing.control_dt < 1e-3 else 0.05))
    dt = base.timing.control_dt
    c = data["controller"]
    p = 5 if rng.random() < 0.3 else 3
    c["model"] = "planar5" if p == 5 else "planar3"
    for gain in ("lambda", "k_d"):  # the preset's gain scaled: stable mostly, a runaway at times
        c[gain] = (np.asarray(c[gain], dtype=float) * rng.uniform(0.5, 1.5)).tolist()
    ad = {"law": str(rng.choice(["gradient", "none"])),
          "theta_hat0": [float(v) for v in rng.uniform(0, 0.1, p)],
          "gamma": [float(v) for v in rng.uniform(0.01, 0.2, p)]}
    if rng.random() < 0.3:
        ad["dead_zone"] = float(rng.uniform(0.0, 0.01))
    if rng.random() < 0.3:
        ad["theta_min"], ad["theta_max"] = [0.0] * p, [float(v) for v in rng.uniform(0.05, 0.5, p)]
    c["adaptation"] = ad
    robust = str(rng.choice(["none", "sign", "saturation"]))
    c["robust"] = {"kind": robust, "k": [float(v) for v in rng.uniform(0.0, 3.0, 2)],
                   "phi": [float(v) for v in rng.uniform(0.01, 0.2, 2)]}
    if len(base.arms) == 2 and rng.random() < 0.7:
        windup = str(rng.choice(["none", "leak", "clamp"]))
        c["coupling"] = {"kind": "cross", "k_eps": [float(v) for v in rng.uniform(0.0, 10.0, 2)],
                         "beta": [float(v) for v in rng.uniform(0.0, 75.0, 2)], "antiwindup": windup,
                         "leak": float(rng.uniform(1.0, 30.0)), "eps_int_max": float(rng.uniform(1e-6, 1e-3))}
    else:
        c["coupling"] = {"kind": "none"}
    k = int(rng.integers(1, 4))
    sensor: dict[str, Any] = {"kind": str(rng.choice(["ideal", "encoder"])), "period": k * dt,
                              "phase": int(rng.integers(0, k)) * dt}
    if sensor["kind"] == "encoder":
        sensor["counts_per_rev"] = int(2.0 ** rng.uniform(8.0, 20.0))  # coarse ones too: a zero count
        sensor["velocity_cutoff_hz"] = float(rng.uniform(30.0, 400.0))
    data["sensors"] = [sensor]
    data["estimator"] = {"kind": "passthrough"}
    if len(base.arms) == 2:
        data["link"] = {"delay": int(rng.integers(0, 5)) * dt if rng.random() < 0.5 else 0.0,
                        "missing": str(rng.choice(["hold", "extrapolate"]))}
    for arm in data["arms"]:
        arm["q0_offset_deg"] = [float(v) for v in rng.uniform(-1.0, 1.0, 2)]
        if base.controller.space == "task" and rng.random() < 0.5:
            arm["base_error"] = [float(rng.uniform(-2e-3, 2e-3)), float(rng.uniform(-2e-3, 2e-3)),
                                 float(rng.uniform(-1.0, 1.0))]
    return data


@needs_ext
def test_random_configs_that_auto_sends_to_c_run_bit_for_bit() -> None:
    """200 configs drawn at random over every option the C loop was taught (controller parts,
    sensors, link, arms, short runs): each one ``auto`` sends to the C loop gives the Python
    loop's every array bit for bit (and the same end)."""
    from visionsync.errors import TrajectoryError

    rng = np.random.default_rng(20261224)
    taken = tries = 0
    while taken < 200:
        tries += 1
        assert tries < 600, f"only {taken} of {tries} draws ran on the C loop"
        try:
            cfg = from_dict(ExperimentConfig, _draw(rng))
            exp = build_experiment(cfg)
        except (ConfigError, TrajectoryError):
            continue
        if not compiled.use_compiled(exp):
            continue
        taken += 1
        _assert_same(simulate(build_experiment(compiled.with_hot_path(cfg, "python"))), simulate(exp))


def test_the_c_loop_packs_declared_state_not_private_attributes() -> None:
    """compiled.py reads and writes the parts through their declared state (``filter_state``,
    ``measured``, ``trig``, ``posted``, ``queue``/``resume``, ...), never another class's private
    attribute (MuJoCo's ``_address`` pointers aside)."""
    import re

    text = Path(compiled.__file__).read_text()
    private = sorted({m for m in re.findall(r"\b(?!self\b)[a-z_][a-z0-9_]*(?:\.[a-z_][a-z0-9_]*)*\._[a-z]\w*",
                                            text) if not m.endswith("._address")})
    assert private == []
