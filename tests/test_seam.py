"""The sensor seam: delay lines, the link, the schedule, joint sensors, estimators, the recorder.

Each property follows from the definitions: arrival = sent + delay whatever the posting order;
one seeded stream per component; rates on the physics grid; a missing or non-finite measurement
leads to the stated policy and never to a non-finite torque.
"""

from __future__ import annotations

import dataclasses as dc
import json
import math
import re

import numpy as np
import pytest

from visionsync.config import ExperimentConfig, config_feedback, from_dict, replace_config, to_dict
from visionsync.control.link import Link
from visionsync.delay import DelayLine, DelayModel, component_rng
from visionsync.errors import ConfigError, SceneError
from visionsync.estimation.base import PassThrough
from visionsync.experiment.runner import run_experiment, simulate
from visionsync.experiment.setup import build_experiment
from visionsync.measurements import ArmState, JointMeasurement
from visionsync.messages import SyncMessage
from visionsync.presets import load_preset
from visionsync.schedule import Schedule
from visionsync.sensors.joint import EncoderSensor, IdealSensor
from visionsync.sim.scene import Scene
from visionsync.sim.view import SimView


def _stamp(x: tuple[float, str]) -> float:
    return x[0]


# ------------------------------------------------------------------ delay lines
def test_arrival_is_sent_plus_delay_under_reordering() -> None:
    line: DelayLine[tuple[float, str]] = DelayLine(DelayModel(0.05), _stamp)
    assert line.post((0.2, "b"), 0.25) == pytest.approx(0.30)  # captured 0.2, sent late at 0.25
    assert line.post((0.1, "a"), 0.26) == pytest.approx(0.31)  # captured earlier, sent later
    assert line.deliver(0.2999) == []
    assert line.deliver(0.30) == [(0.2, "b")]
    line.post((0.15, "c"), 0.20)  # arrives at 0.25: already due
    assert line.deliver(0.31) == [(0.1, "a"), (0.15, "c")]  # by capture time
    assert (line.sent, line.delivered, line.dropped, line.in_flight) == (3, 3, 0, 0)


def test_a_receiver_that_stamps_on_arrival_restamps_every_delivered_item() -> None:
    """``restamp``: items leave with the time they were delivered, in capture order."""
    line: DelayLine[tuple[float, str]] = DelayLine(DelayModel(0.05), _stamp, restamp=lambda x, t: (t, x[1]))
    line.post((0.2, "b"), 0.21)  # arrives 0.26
    line.post((0.1, "a"), 0.22)  # arrives 0.27
    line.post((0.15, "c"), 0.23)  # arrives 0.28
    assert line.deliver(0.2599) == []
    assert line.deliver(0.265) == [(0.265, "b")]
    assert line.deliver(0.30) == [(0.30, "a"), (0.30, "c")]  # capture order, delivery stamps


def test_latencies_add_across_stages() -> None:
    """A camera's processing latency and the network delay add (arrival from the send time)."""
    camera: DelayLine[tuple[float, str]] = DelayLine(DelayModel(0.033), _stamp)
    network: DelayLine[tuple[float, str]] = DelayLine(DelayModel(0.020), _stamp)
    arrival = camera.post((1.0, "frame"), 1.0)
    assert arrival is not None
    (item,) = camera.deliver(arrival)
    assert network.post(item, arrival) == pytest.approx(1.053, abs=1e-12)


def _draws(seed: int, component: str, n: int = 200) -> list[float | None]:
    model = DelayModel(0.01, jitter=0.004, loss=0.1)
    line: DelayLine[tuple[float, str]] = DelayLine(model, _stamp, component_rng(seed, component))
    return [line.post((k * 1e-3, ""), k * 1e-3) for k in range(n)]


def test_jitter_and_drops_reproducible_and_independent_per_component() -> None:
    a = _draws(3, "link/left")
    assert a == _draws(3, "link/left")  # same seed, same draws, bit for bit
    assert a != _draws(4, "link/left")
    assert a != _draws(3, "link/right")  # another component, another stream
    # Adding components (built in any order) never changes a component's own draws.
    component_rng(3, "camera/side"), component_rng(3, "camera/top")
    assert a == _draws(3, "link/left")
    delays = np.array([d - k * 1e-3 for k, d in enumerate(a) if d is not None])
    assert np.all(delays > 0.01)  # fixed + a positive log-normal jitter


def test_loss_rate_and_burst_length_follow_the_channel() -> None:
    n = 20000
    rng = component_rng(0, "loss")
    line: DelayLine[tuple[float, str]] = DelayLine(DelayModel(0.0, loss=0.2), _stamp, rng)
    lost = sum(line.post((k, ""), k) is None for k in range(n))
    sd = math.sqrt(n * 0.2 * 0.8)
    assert abs(lost - 0.2 * n) < 4 * sd  # binomial, 4 sigma
    # Gilbert–Elliott with total loss in the bad state: bursts are geometric, mean 1/p_bg.
    ge = DelayModel(0.0, loss=0.0, burst_loss=1.0, p_good_bad=0.02, p_bad_good=0.25)
    line = DelayLine(ge, _stamp, component_rng(0, "burst"))
    lost_flags = [line.post((k, ""), k) is None for k in range(n)]
    bursts, run = [], 0
    for f in lost_flags:
        if f:
            run += 1
        elif run:
            bursts.append(run)
            run = 0
    mean = float(np.mean(bursts))
    assert abs(mean - 4.0) < 4 * math.sqrt(0.75 / 0.25**2 / len(bursts))  # geometric: var (1-p)/p²
    stationary = 0.02 / (0.02 + 0.25)
    assert abs(sum(lost_flags) / n - stationary) < 0.02


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"fixed": -0.001}, r"delay must be a finite number >= 0 s, got -0.001"),
        ({"fixed": math.inf}, r"delay must be a finite number >= 0 s, got inf"),
        ({"jitter": math.nan}, r"jitter must be a finite number >= 0 s, got nan"),
        ({"loss": 1.5}, r"loss must be a probability in \[0, 1\], got 1.5"),
        ({"p_good_bad": -0.1}, r"p_good_bad must be a probability in \[0, 1\], got -0.1"),
    ],
)
def test_delay_model_rejects_bad_values(kw: dict[str, float], msg: str) -> None:
    with pytest.raises(ConfigError, match=msg):
        DelayModel(**kw)


def test_random_line_needs_a_generator() -> None:
    with pytest.raises(ConfigError, match="needs a random generator"):
        DelayLine(DelayModel(0.0, loss=0.1), _stamp)


# ------------------------------------------------------------------ link
def _msg(sender: str, t: float, e: float = 0.0, e_dot: float = 0.0) -> SyncMessage:
    return SyncMessage(sender, t, e, -e, e_dot, -e_dot)


def test_link_delivers_newest_by_capture_time() -> None:
    link = Link(("a", "b"), DelayModel(0.05))
    link.post(_msg("a", 0.2, 2.0), 0.2)
    link.post(_msg("a", 0.1, 1.0), 0.1)
    assert link.latest("b", 0.1499) is None
    assert link.latest("a", 10.0) is None  # a sender never receives its own messages
    got = link.latest("b", 0.15)
    assert got is not None and got.t_capture == 0.1
    assert link.latest("b", 0.25).t_capture == 0.2  # type: ignore[union-attr]
    link.post(_msg("a", 0.15, 1.5), 0.15)  # a stale message arriving after a newer one
    assert link.latest("b", 0.3).t_capture == 0.2  # type: ignore[union-attr]


def test_ideal_link_delivers_at_once() -> None:
    link = Link(("a", "b"))
    link.post(_msg("b", 0.3), 0.3)
    assert link.latest("a", 0.3).t_capture == 0.3  # type: ignore[union-attr]
    assert link.counts("a") == {"sent": 1, "dropped": 0, "delivered": 1}
    assert link.counts("b") == {"sent": 0, "dropped": 0, "delivered": 0}


def test_link_missing_policy_extrapolates_with_the_rate() -> None:
    hold = Link(("a", "b"), DelayModel(0.01))
    ext = Link(("a", "b"), DelayModel(0.01), missing="extrapolate")
    for link in (hold, ext):
        link.post(_msg("a", 0.0, e=0.002, e_dot=0.1), 0.0)
    h, x = hold.latest("b", 0.03), ext.latest("b", 0.03)
    assert h is not None and x is not None
    assert h.e1 == 0.002
    assert x.e1 == pytest.approx(0.002 + 0.03 * 0.1, abs=1e-15)
    assert x.e2 == pytest.approx(-(0.002 + 0.03 * 0.1), abs=1e-15)
    with pytest.raises(ConfigError, match=r"missing-message policy 'guess'; valid: hold, extrapolate"):
        Link(("a", "b"), missing="guess")  # type: ignore[arg-type]


# ------------------------------------------------------------------ schedule
def test_schedule_counts_sensor_ticks_on_the_physics_grid() -> None:
    s = Schedule.build(1e-4, 1e-3, {"camera": (1 / 60 - (1 / 60) % 1e-4, 0.0)})
    assert s.sensors["camera"] == (166, 0)
    s = Schedule.build(1 / 6000, 1e-3, {"camera": (1 / 60, 0.002)})
    assert s.control_steps == 6 and s.sensors["camera"] == (100, 12)
    assert not s.aligned
    events, n = [], 0
    while n < 120:
        n = s.next_event(n)
        events.append(n)
    assert 12 in events and 112 in events and all(e % 6 == 0 or (e - 12) % 100 == 0 for e in events)
    assert Schedule.build(1e-4, 1e-3, {"enc": (2e-3, 1e-3)}).aligned


@pytest.mark.parametrize(
    "period, phase, msg",
    [
        (1 / 60, 0.0, r"^cam.period = 0.0166667 s \(60 Hz\) is not an integer multiple of the physics step "
                      r"0.0001 s; nearest valid: 0.0166 s \(60.241 Hz\) or 0.0167 s \(59.8802 Hz\)$"),
        (0.0, 0.0, r"^cam.period must be > 0 s, got 0.0$"),
        (1e-3, 5e-5, r"^cam.phase = 5e-05 s .* nearest valid: 0.0001 s"),
        (1e-3, -1.0, r"^cam.phase must be >= 0 s, got -1.0$"),
    ],
)
def test_schedule_errors_name_the_rate_and_the_nearest_valid(period: float, phase: float, msg: str) -> None:
    with pytest.raises(ConfigError, match=msg):
        Schedule.build(1e-4, 1e-3, {"cam": (period, phase)})


def _load_with(table: str, **values: object) -> object:
    """The task_space preset through the config loader, with ``values`` set in ``[table]``
    (``sensors``: its one entry, the ideal joint sensor; ``feedback``: the old section, the
    preset's ``[[sensors]]`` left out)."""
    data = to_dict(load_preset("task_space"))
    if table == "sensors":
        data["sensors"][0].update(values)
    else:
        if table == "feedback":
            del data["sensors"]
        data.setdefault(table, {}).update(values)
    return from_dict(ExperimentConfig, data)


@pytest.mark.parametrize(
    "table, values, msg",
    [
        ("sensors", {"period": 0.00125},
         r"^sensors\[ideal\].period = 0.00125 s .* valid: 0.0012 s .* 0.0013"),
        ("sensors", {"latency": -0.01}, r"^sensors\[ideal\].latency must be >= 0, got -0.01$"),
        ("sensors", {"latency": 20.0},
         r"^sensors\[ideal\].latency = 20 s is not shorter than the run \(10 s\)$"),
        ("link", {"loss": 2.0}, r"^link.loss must be a probability in \[0, 1\], got 2.0$"),
        ("link", {"delay": -1e-3}, r"^link.delay must be >= 0, got -0.001$"),
        ("link", {"missing": "guess"}, r"^link.missing must be one of 'hold', 'extrapolate'; got 'guess'$"),
        ("estimator", {"kind": "magic"},  # the registry's kinds, whichever are registered
         r"^estimator.kind must be one of 'passthrough', 'kalman', 'finite_difference', 'dynamics'"
         r"(, '\w+')*; got 'magic' \(what each accepts: passthrough \(joint\), kalman \(points \+ joint\), "
         r"finite_difference \(points \+ joint\), dynamics \(points \+ joint\)(, \w+ \([a-z +]+\))*\)$"),
        ("estimator", {"kind": "kalman"},
         r"^estimator.kind 'kalman' filters camera points; \[\[sensors\]\] has no camera"),
        ("sensors", {"kind": "radar"},
         r"^sensors\[ideal\].kind must be one of 'encoder', 'ideal', 'camera', 'mocap'; got 'radar' "
         r"\(what each measures: "
         r"encoder \(joint\), ideal \(joint\), camera \(points\), mocap \(points\)\)$"),
        # the old [feedback] section: its own checks, then the translated list's
        ("feedback", {"kind": "vision"}, r"^feedback 'vision' needs at least one \[\[cameras\]\] table$"),
        ("feedback", {"kind": "radar"},
         r"^feedback.kind must be one of 'ideal', 'encoder', 'vision', 'vision_only', 'fused'; got 'radar'$"),
        ("feedback", {"period": 0.00125},
         r"^sensors\[ideal\].period = 0.00125 s .* valid: 0.0012 s .* 0.0013"),
    ],
)
def test_config_rejects_bad_sensor_link_and_estimator_values(
    table: str, values: dict[str, object], msg: str
) -> None:
    with pytest.raises(ConfigError, match=msg):
        _load_with(table, **values)


# ------------------------------------------------------------------ joint sensors
@pytest.fixture()
def view() -> tuple[Scene, SimView]:
    plant = Scene("single_arm", ("arm",), timestep=1e-4)
    return plant, SimView(plant)


def _set(plant: Scene, view: SimView, q: tuple[float, float], qd: tuple[float, float] = (0.0, 0.0)) -> None:
    plant.set_joint_state("arm", np.array(q), np.array(qd))
    view.refresh()


def test_sensor_on_a_missing_arm_names_what_exists(view: tuple[Scene, SimView]) -> None:
    with pytest.raises(SceneError, match=r"^no arm 'lefty' in the run; arms: arm$"):
        IdealSensor("ideal/lefty", "lefty", view[1], 1e-3, 0.0, 0.0)


def test_ideal_sensor_is_the_true_state(view: tuple[Scene, SimView]) -> None:
    plant, v = view
    _set(plant, v, (1.0, 2.0), (3.0, 4.0))
    (m,) = IdealSensor("ideal/arm", "arm", v, 1e-3, 0.0, 0.0).sample(0.5, v)
    assert m == JointMeasurement(0.5, "ideal/arm", "arm", (1.0, 2.0), (3.0, 4.0))


def test_encoder_quantizes_to_resolution(view: tuple[Scene, SimView]) -> None:
    plant, v = view
    rng = np.random.default_rng(43)
    counts = 4096
    enc = EncoderSensor("enc", "arm", v, counts, 50.0, 1e-3)
    res = 2 * math.pi / counts
    assert enc.resolution == res
    for k, q in enumerate(rng.uniform(-3, 3, (200, 2))):
        _set(plant, v, (q[0], q[1]))
        (m,) = enc.sample(k * 1e-3, v)
        assert m.q is not None
        for meas, true in zip(m.q, q):
            n = meas / res
            assert abs(n - round(n)) < 1e-9  # an integer number of counts
            assert abs(meas - true) <= res / 2 * (1 + 1e-12)


def test_encoder_rate_converges_to_true_constant_rate(view: tuple[Scene, SimView]) -> None:
    """For q = ω t the filtered backward difference tends to ω.

    The difference of quantized angles has error (n_k − n_{k−1})/T with |n| <= Δ/2; through the
    low-pass r_k = r_{k−1} + α (d_k − r_{k−1}) that leaves |r_k − ω| <= α Δ / T, plus the start
    transient (1 − α)^k |ω| from r_0 = 0.
    """
    plant, v = view
    T, counts, fc = 1e-3, 4096, 5.0
    res = 2 * math.pi / counts
    omega = (1.3, -0.7)
    enc = EncoderSensor("enc", "arm", v, counts, fc, T)
    alpha = 1 - math.exp(-2 * math.pi * fc * T)
    _set(plant, v, (0.1, 0.2), omega)
    (first,) = enc.sample(0.0, v)
    assert first.q_dot == (0.0, 0.0)  # the first sample reports zero rate
    for k in range(1, 3000):
        t = k * T
        _set(plant, v, (0.1 + omega[0] * t, 0.2 + omega[1] * t), omega)
        (m,) = enc.sample(t, v)
        assert m.q_dot is not None
        for r, w in zip(m.q_dot, omega):
            assert abs(r - w) <= alpha * res / T + (1 - alpha) ** k * abs(w) + 1e-9
    assert abs(m.q_dot[0] - omega[0]) < 0.05 * abs(omega[0])


def test_encoder_rejects_bad_arguments(view: tuple[Scene, SimView]) -> None:
    v = view[1]
    with pytest.raises(ConfigError, match=r"counts_per_rev must be an integer >= 1, got 0"):
        EncoderSensor("e", "arm", v, 0, 100.0, 1e-3)
    with pytest.raises(ConfigError, match=r"counts_per_rev must be an integer >= 1, got 1.5"):
        EncoderSensor("e", "arm", v, 1.5, 100.0, 1e-3)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"velocity_cutoff_hz must be > 0, got 0.0"):
        EncoderSensor("e", "arm", v, 1024, 0.0, 1e-3)
    with pytest.raises(ConfigError, match=r"sensor 'e': period must be > 0 s, got 0.0"):
        EncoderSensor("e", "arm", v, 1024, 10.0, 0.0)


# ------------------------------------------------------------------ multi-rate loop
def _short(name: str, duration: float = 0.05, **feedback: object) -> object:
    cfg = load_preset(name)
    fb = dc.replace(config_feedback(cfg), kind="ideal", **feedback)
    return replace_config(cfg, duration=duration, feedback=fb)


def test_sensor_latency_delays_what_the_controller_sees() -> None:
    """An ideal joint sensor 2 ms late: q_meas(t) = q(t − 2 ms) exactly; no torque before it."""
    cfg = _short("task_space", latency=2e-3)
    cfg = dc.replace(cfg, timing=dc.replace(cfg.timing, record_dt=1e-4))  # type: ignore[arg-type]
    r = run_experiment(cfg)  # type: ignore[arg-type]
    assert r.status == "ok"
    A = r.arrays
    lag = 20
    np.testing.assert_array_equal(A["arm/q_meas"][lag:], A["arm/q"][:-lag])
    assert np.all(np.isnan(A["arm/q_meas"][:lag])) and np.all(np.isnan(A["arm/tau"][:lag]))
    assert np.all(np.isfinite(A["arm/tau"][lag:]))


def test_slow_sensor_samples_only_at_its_ticks() -> None:
    """Encoder every 4 control ticks from phase 1 tick: the measurement holds in between."""
    cfg = _short("task_space", period=4e-4, phase=1e-4)
    cfg = dc.replace(cfg, timing=dc.replace(cfg.timing, record_dt=1e-4))  # type: ignore[arg-type]
    r = run_experiment(cfg)  # type: ignore[arg-type]
    A = r.arrays
    assert r.status == "ok"
    q_meas, q = A["arm/q_meas"], A["arm/q"]
    assert np.all(np.isnan(q_meas[0]))
    for k in range(1, 40):
        last = 1 + 4 * ((k - 1) // 4)  # the newest sensor tick at or before k
        np.testing.assert_array_equal(q_meas[k], q[last])


def test_sensor_between_control_ticks_reads_the_state_at_its_own_time() -> None:
    """A sensor whose ticks fall between control ticks samples mid-interval (physics is split)."""
    base = load_preset("task_space")
    cfg = replace_config(
        base, duration=0.02,
        timing=dc.replace(base.timing, physics_dt=1e-4, control_dt=1e-3, record_dt=1e-3),
        feedback=dc.replace(config_feedback(base), kind="ideal", period=1e-3, phase=5e-4),
    )
    exp = build_experiment(cfg)
    seen: list[tuple[float, tuple[float, float]]] = []
    sensor = exp.sensors[0].sensor
    inner = sensor.sample

    def spy(t: float, view: SimView) -> tuple[JointMeasurement, ...]:
        out = tuple(inner(t, view))
        seen.append((t, out[0].q))  # type: ignore[arg-type]
        return out

    sensor.sample = spy  # type: ignore[method-assign]
    exp.sensors[0] = dc.replace(exp.sensors[0], sensor=sensor)
    r = simulate(exp)
    assert r.status == "ok"
    times = np.array([t for t, _ in seen])
    assert len(seen) == 20
    np.testing.assert_allclose(times, 5e-4 + 1e-3 * np.arange(len(times)), atol=1e-12)
    # The state seen half-way lies half-way between the control ticks' states, to O(Δt² q̈ / 8).
    q = r.arrays["arm/q"]
    seen_q = np.array([v for _, v in seen])
    mid = 0.5 * (q[:-1] + q[1:])
    assert np.abs(seen_q - mid).max() < 1e-5
    assert np.abs(seen_q - q[:-1]).min() > 0  # not the state of either tick


# ------------------------------------------------------------------ estimator and NaN policy
def test_passthrough_holds_last_on_missing_or_non_finite() -> None:
    est = PassThrough()
    assert est.state(0.0) is None
    est.update(JointMeasurement(0.0, "enc", "arm", (0.1, 0.2), (1.0, 2.0)))
    est.update(JointMeasurement(0.001, "enc", "arm", None, None))
    assert est.state(0.001) == ArmState(0.0, (0.1, 0.2), (1.0, 2.0))
    est.update(JointMeasurement(0.002, "enc", "arm", (math.nan, 0.2), (1.0, 2.0)))
    assert est.state(0.002) == ArmState(0.0, (0.1, 0.2), (1.0, 2.0))
    est.update(JointMeasurement(0.003, "enc", "arm", (0.3, 0.4), None))
    assert est.state(0.003) == ArmState(0.003, (0.3, 0.4), (1.0, 2.0))  # rates held


def test_nan_measurements_never_reach_the_plant_as_torque() -> None:
    """A sensor that returns NaN every 7th sample: the estimator holds, the run completes."""
    cfg = _short("dual_arm", duration=0.1)
    exp = build_experiment(cfg)  # type: ignore[arg-type]
    for s in exp.sensors:
        inner = s.sensor.sample
        count = {"n": 0}

        def flaky(t: float, view: SimView, inner=inner, count=count) -> tuple[JointMeasurement, ...]:
            (m,) = inner(t, view)
            count["n"] += 1
            return (m._replace(q=(math.nan, math.nan)),) if count["n"] % 7 == 0 else (m,)

        s.sensor.sample = flaky  # type: ignore[method-assign]
    r = simulate(exp)
    assert r.status == "ok", r.message
    for P in ("left", "right"):
        assert np.all(np.isfinite(r.arrays[f"{P}/tau"]))
        assert np.all(np.isfinite(r.arrays[f"{P}/q_meas"]))


def test_a_non_finite_state_stops_the_run_naming_its_cause() -> None:
    """An estimator that hands a NaN end-effector position: the run stops before any NaN torque."""
    cfg = _short("task_space", duration=0.05)
    exp = build_experiment(cfg)  # type: ignore[arg-type]
    est = exp.arms[0].estimator
    inner = est.state

    def bad(t: float) -> ArmState | None:
        st = inner(t)
        return st._replace(x=(math.nan, 0.3)) if st is not None and t > 0.01 else st

    est.state = bad  # type: ignore[method-assign]
    r = simulate(exp)
    assert r.status == "diverged"
    assert re.search(r"non-finite torque on arm 'arm' from a non-finite estimator state \(x = \(nan, 0.3\)\)",
                     r.message), r.message
    tau = r.arrays["arm/tau"]
    assert np.all(np.isfinite(tau[:-1])) and not np.all(np.isfinite(tau[-1]))  # the stopping tick kept


# ------------------------------------------------------------------ controller with x given
def test_controller_with_state_x_equals_the_one_computing_it_from_q() -> None:
    """TaskSurface with x, ẋ given (equal to fk(q), J q̇) gives the same torques as from q alone."""
    cfg = dc.replace(load_preset("task_space"), duration=0.2)
    a, b = build_experiment(cfg), build_experiment(cfg)
    ca, cb = a.arms[0].controller, b.arms[0].controller
    kin = a.arms[0].kinematics
    rng = np.random.default_rng(5)
    q0 = a.arms[0].q0
    for k in range(500):
        t = k * 1e-4
        q = q0 + rng.normal(0, 0.01, 2)
        qd = rng.normal(0, 0.1, 2)
        x = kin.fk(q)
        xd = kin.jacobian(q) @ qd
        s_q = ArmState(t, (float(q[0]), float(q[1])), (float(qd[0]), float(qd[1])))
        s_x = s_q._replace(x=(float(x[0]), float(x[1])), x_dot=(float(xd[0]), float(xd[1])))
        ma, mb = ca.measure(s_q, t), cb.measure(s_x, t)
        np.testing.assert_allclose(ma[2:], mb[2:], rtol=0, atol=1e-14)
        np.testing.assert_allclose(ca.torque(None, 1e-4), cb.torque(None, 1e-4), rtol=1e-12, atol=1e-9)


# ------------------------------------------------------------------ recorder
def test_run_folder_reads_back_by_channel_name(tmp_path: object) -> None:
    from pathlib import Path

    from visionsync.experiment.recorder import read_channels
    from visionsync.experiment.store import load_arrays, write_run

    cfg = dc.replace(load_preset("dual_arm"), duration=0.05)
    cfg = dc.replace(cfg, link=dc.replace(cfg.link, delay=2e-3))
    r = run_experiment(cfg)
    out = Path(str(tmp_path)) / "run"
    write_run(r, out, figures=False)
    ch = read_channels(out)
    assert ch["left/tau"] == {"stream": "control", "name": "left/tau", "shape": [2], "unit": "N m"}
    assert ch["link/t_capture"]["stream"] == "link"
    arrays = load_arrays(out / "timeseries.npz")
    for name, meta in ch.items():
        assert arrays[name].shape[1:] == tuple(meta["shape"]), name  # type: ignore[arg-type]
    header = (out / "control.csv").read_text().splitlines()[0].split(",")
    assert "left/tau[1] [N m]" in header and header[0] == "t [s]"
    table = np.loadtxt(out / "control.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table[:, header.index("left/tau[1] [N m]")], arrays["left/tau"][:, 1])
    link = np.loadtxt(out / "link.csv", delimiter=",", skiprows=1)
    # Messages arrive 2 ms after they were sent (= captured, for joint sensors without latency).
    np.testing.assert_allclose(link[:, 0] - link[:, 2], 2e-3, atol=1e-9)
    assert json.loads((out / "metrics.json").read_text())["info"]["link"]["left"]["dropped"] == 0


def test_a_recording_that_would_not_fit_in_memory_is_refused_before_the_run() -> None:
    """Recorder.check_memory: rows x values x 32 B against half the available memory."""
    cfg = load_preset("task_space")
    cfg = dc.replace(cfg, duration=1e7, timing=dc.replace(cfg.timing, record_dt=1e-4))
    exp = build_experiment(cfg)
    with pytest.raises(ConfigError, match=r"^task_space: recording 1000000000\d\d samples x \d+ values needs "
                                          r"~\d+\.\d GiB, more than half the \d+\.\d GiB available"):
        simulate(exp)
    assert exp.scene.data.time == 0.0  # refused before the first step


def test_same_seed_same_run_with_a_jittery_lossy_link() -> None:
    """Jitter and losses are drawn from the run's seed: same seed, same arrays; another, others."""
    base = dc.replace(load_preset("dual_arm"), duration=0.1)
    cfg = dc.replace(base, link=dc.replace(base.link, delay=1e-3, jitter=5e-4, loss=0.2))
    a, b = run_experiment(cfg), run_experiment(cfg)
    c = run_experiment(dc.replace(cfg, seed=1))
    assert a.status == b.status == c.status == "ok"
    for key in a.arrays:
        assert np.array_equal(a.arrays[key], b.arrays[key], equal_nan=True), key
    assert not np.array_equal(a.arrays["left/eps"], c.arrays["left/eps"])
    lost = a.info["link"]["left"]["dropped"] / a.info["link"]["left"]["sent"]
    assert abs(lost - 0.2) < 4 * math.sqrt(0.2 * 0.8 / a.info["link"]["left"]["sent"])  # binomial, 4 sigma
