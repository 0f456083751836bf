"""The multi-rate loop: the plant advanced between control ticks, one :mod:`~visionsync.experiment.tick` each.

:func:`simulate` drives a :class:`~visionsync.experiment.tick.ControlTick` over a
:class:`~visionsync.experiment.plant.Plant` (a :class:`~visionsync.experiment.plant.MujocoPlant`
by default, a :class:`~visionsync.experiment.plant.ReplayPlant` to play a recorded run back)::

    for each control tick k (physics step n = k * control_steps, time t):
        τ = tick.step(k, n, t)            # sensors due, deliver, estimators, link, controllers, record
        plant.apply(τ)                    # zero-order hold
        plant.advance_to(next event)      # a sensor tick between control ticks, or the next control tick

Every rate is a whole number of physics steps (:class:`~visionsync.schedule.Schedule`), counted
as integers. What is recorded is what each part declares (:func:`~visionsync.experiment.tick.control_layout`;
the ``control`` stream is preallocated, the event streams are those the parts that
:class:`~visionsync.measurements.Logs` declare). A run that diverges (non-finite state or torque,
torque above ``controller.torque_limit``, a singular Jacobian) stops at once and returns what it
recorded — the tick that stopped it included — with ``status = "diverged"`` and the time and
cause in ``message``; an estimator that lost its arm with fallback ``stop`` gives ``"stopped"``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from visionsync.config import ExperimentConfig
from visionsync.control.surface import TaskSurface
from visionsync.dynamics.arm import jacobian_inverse_entries
from visionsync.errors import SingularityError
from visionsync.estimation.base import Counted, EstimatorLost, LosesPoints
from visionsync.experiment import compiled
from visionsync.experiment.estimates import nees_arrays
from visionsync.experiment.plant import MujocoPlant, Plant, PotProbe
from visionsync.experiment.recorder import Channel, Recorder, Stream, event_streams
from visionsync.experiment.setup import Experiment, build_experiment
from visionsync.experiment.stops import (
    Stop,
    nonfinite,
    nonfinite_state,
    point_lost,
    runaway_torque,
    singular_jacobian,
)
from visionsync.experiment.tick import (
    ControlTick,
    LoopStop,
    SensorBus,
    control_layout,
    failure_row,
    nonfinite_arm,
    nonfinite_part,
    torque_failure,
)
from visionsync.sensors.joint import Sensing
from visionsync.trajectories import sample

__all__ = ["RunResult", "run_experiment", "simulate", "control_channels", "mujoco_plant"]

log = logging.getLogger(__name__)


@dataclass
class RunResult:
    """What a run produced.

    Attributes:
        config: the resolved config.
        arrays: recorded time series by name (see :func:`simulate` for the names and shapes).
        status: ``"ok"``, ``"diverged"`` or ``"stopped"``.
        message: the cause and time of a divergence ("" when ok).
        info: scene facts (true parameters, base poses) for metrics and plots.
        channels: the recorded channels (stream, name, shape, unit), for ``channels.json``.
        stop: why and when it stopped, as a record (None when it finished).
        hot_path: the loop it ran on (``"python"`` or ``"compiled"``) and, for the Python loop
            under ``timing.hot_path = 'auto'``, why the C loop could not take it.
    """

    config: ExperimentConfig
    arrays: dict[str, NDArray[np.float64]]
    status: str = "ok"
    message: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    channels: list[dict[str, object]] = field(default_factory=list)
    stop: Stop | None = None
    hot_path: tuple[str, str | None] = ("python", None)


def run_experiment(cfg: ExperimentConfig, progress: bool = False) -> RunResult:
    """Build (all checks first) and simulate an experiment; its cameras are closed afterwards."""
    exp = build_experiment(cfg)
    try:
        return simulate(exp, progress=progress)
    finally:
        exp.close()


def mujoco_plant(exp: Experiment) -> MujocoPlant:
    """The experiment's scene behind the plant seam, stepped by MuJoCo."""
    return MujocoPlant(exp.scene, exp.view, [a.config.name for a in exp.arms])


def _probe(exp: Experiment) -> PotProbe | None:
    return PotProbe(exp.scene, [a.config.name for a in exp.arms]) if exp.scene.coupled else None


def control_channels(exp: Experiment) -> list[Channel]:
    """The row layout of the ``control`` stream of ``exp`` (what its parts declare)."""
    return control_layout(mujoco_plant(exp), exp.arms, _probe(exp))


def simulate(exp: Experiment, progress: bool = False, plant: Plant | None = None) -> RunResult:
    """Run ``exp`` to its duration on ``plant`` (None: its MuJoCo scene); returns the recorded arrays.

    Arrays (N samples at ``timing.record_dt``, plus the stopping tick of a diverged run; P is an
    arm name):

    * ``t`` (N,) [s]; ``qpos`` (N, nq), ``qvel`` (N, nv): the whole MuJoCo state (replays, videos);
    * ``P/q``, ``P/q_dot`` (N, 2): true joint state [rad, rad/s];
    * ``P/q_meas``, ``P/q_dot_meas`` (N, 2): the joint state the controller acted on;
    * ``P/x_est``, ``P/x_dot_est`` (N, 2): the end effector the estimator gave (NaN: computed
      by the controller from q; camera estimators only);
    * ``P/x`` (N, 2): true end-effector position in the base frame [m];
    * ``P/ref`` (N, 2): desired position in the controller's space (q_d [rad] or x_d [m]);
    * ``P/error`` (N, 2): true tracking error q − q_d or x − x_d; ``P/error_meas``,
      ``P/error_dot_meas``: the controller's own;
    * ``P/x_task``, ``P/x_d_task`` (N, 2): actual and desired end effector in the task frame;
    * ``P/tau`` (N, 2) [N m]; ``P/theta_hat`` (N, p); ``P/s`` (N, 2) [rad/s]; ``P/q_r_dot``;
    * ``P/eps``, ``P/eps_int`` (N, 2): the controller's synchronization error and its integral;
      ``P/peer_age`` (N,) [s]: age of the peer message used (NaN without one);
    * ``sync_error`` (N, 2): true ε = x̃_1 − x̃_2 (task frame; two-arm runs);
    * ``object``, ``object_d`` (N, 2): carried object centre, actual and desired (task frame);
    * ``P/grasp_force`` (N, 2), ``internal_force`` (N,): coupled pot scenes [N];
    * ``link/…``, ``frames/…``, ``nis/…``, ``estimates/…``: the event streams the parts log.

    ``timing.hot_path`` picks the loop on the MuJoCo plant: this one, or its compiled twin
    (:func:`_simulate_compiled`).
    """
    if plant is None and compiled.use_compiled(exp):
        return _simulate_compiled(exp, progress)
    why = compiled.why_python(exp) if plant is None else "a plant other than MuJoCo's"
    cfg = exp.config
    plant = plant or mujoco_plant(exp)
    n_ticks = int(round(cfg.duration / cfg.timing.control_dt))
    probe = _probe(exp)
    layout = control_layout(plant, exp.arms, probe)
    rows = n_ticks // cfg.timing.record_every + 2  # the stopping tick of a diverged run included
    Recorder.check_memory(rows, sum(c.width for c in layout), cfg.name)
    control = Stream("control", layout, prefix="", rows=rows)
    recorder = Recorder([control, *event_streams([exp.link, *(s.sensor for s in exp.sensors),
                                                  *(a.estimator for a in exp.arms)])])
    tick = ControlTick(exp.arms, SensorBus(exp.sensors, exp.schedule, exp.arms), exp.link, plant, control,
                       exp.actors, cfg.timing.control_dt, cfg.controller.torque_limit,
                       cfg.timing.record_every, probe)
    status, message, k, stop = _drive(exp, plant, tick, n_ticks, progress)
    return RunResult(cfg, _derive(exp, recorder.arrays()), status, message, run_info(exp, k),
                     recorder.table(), stop, ("python", why))


def _drive(exp: Experiment, plant: Plant, tick: ControlTick, n_ticks: int, progress: bool
           ) -> tuple[str, str, int, Stop | None]:
    """Ticks 0 .. ``n_ticks`` with the plant advanced in between; (status, message, last tick,
    the stop's record)."""
    sched, view = exp.schedule, plant.view
    step, apply, advance = tick.step, plant.apply, plant.advance_to
    c, h = sched.control_steps, sched.physics_dt
    between = None if sched.aligned else tick.bus.sample_due
    bar = _progress_bar(exp.config.name, n_ticks) if progress else None
    chunk = max(1, n_ticks // 200)
    k, status, message = 0, "ok", ""
    stop: Stop | None = None
    try:
        for k in range(n_ticks + 1):
            n = k * c
            apply(step(k, n, view.t))
            if k == n_ticks:
                break
            if between is None:
                advance((n + c) * h)
            else:
                _advance(plant, sched, n, n + c, between)
            if bar is not None and k % chunk == 0:
                bar.update(chunk)
    except LoopStop as loop_stop:
        tick.failure_row(loop_stop.ran)
        status, message = "diverged", f"stopped at t = {view.t:.4f} s: {loop_stop.cause}"
        stop = loop_stop.stop
    except EstimatorLost as exc:  # a lost point with fallback 'stop': a clean stop, not a divergence
        tick.failure_row([])
        status, message = "stopped", f"stopped at t = {view.t:.4f} s: {exc}"
        stop = _lost_stop(exp, view.t)
    except (FloatingPointError, OverflowError, SingularityError) as exc:  # raised inside a part
        tick.failure_row([])
        status, message = "diverged", f"stopped at t = {view.t:.4f} s: {exc}"
        stop = (_singular_stop(exp, tick.states, view.t) if isinstance(exc, SingularityError)
                else nonfinite(view.t, type(exc).__name__))
    finally:
        if bar is not None:
            bar.close()
    if status != "ok":
        log.warning("%s: %s", exp.config.name, message)
    return status, message, k, stop


def _singular_stop(exp: Experiment, states: Any, t: float) -> Stop:
    """The record of a singular Jacobian: the first arm (the order the tick runs them in) whose
    state is within its controller's singularity margin."""
    for a, st in zip(exp.arms, states):
        surf = a.controller.surface
        if st is not None and isinstance(surf, TaskSurface):
            s2 = abs(math.sin(st.q[1]))
            if not s2 > surf.min_abs_sin_q2:
                return singular_jacobian(t, a.config.name, s2, surf.min_abs_sin_q2)
    return singular_jacobian(t, None, None, exp.config.controller.singularity_margin)


def _lost_stop(exp: Experiment, t: float) -> Stop:
    """The record of a point lost with fallback ``stop``: the arm and point its estimator lost last."""
    for a in exp.arms:
        est = a.estimator
        if isinstance(est, LosesPoints):
            lost = [p._asdict() for p in est.lost_points if p._asdict().get("fallback") == "stop"]
            if lost:
                return point_lost(t, a.config.name, str(lost[-1]["point"]), exp.config.estimator.max_coast)
    return point_lost(t, None, None, exp.config.estimator.max_coast)


def _advance(plant: Plant, sched: Any, n: int, end: int, sample_due: Any) -> None:
    """The plant from step ``n`` to ``end``, sampling the sensors whose ticks fall in between."""
    view, h = plant.view, sched.physics_dt
    while True:
        nxt = min(sched.next_event(n), end)
        plant.advance_to(nxt * h)
        n = nxt
        if n >= end:
            return
        sample_due(n, view.t, view)


def _progress_bar(name: str, n_ticks: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=n_ticks, desc=name, unit="tick", unit_scale=True, leave=False, mininterval=0.5)


def run_info(exp: Experiment, ticks: int) -> dict[str, Any]:
    """Scene facts and the parts' counts of a run (``RunResult.info``)."""
    link = exp.link
    return {
        "arms": {
            a.config.name: {
                "params": a.handle.params.__dict__,
                "theta_true": a.model.theta(a.handle.params).tolist(),
                "model": a.model.name,
                "base_in_task": list(a.handle.base_in_task),
                "believed_base_in_task": list(a.base_in_task),
                "q0": [float(v) for v in a.q0],
                "gravity_base": a.handle.gravity_base.tolist(),
                "sign_q2": a.sign_q2,
            }
            for a in exp.arms
        },
        "scene": str(exp.scene.path),
        "coupled": exp.scene.coupled,
        "ticks": ticks,
        "link": {e: link.counts(e) for e in link.endpoints},
        "sensors": {
            s.sensor.name: (
                {"latency_s": 0.0, "every_sample_delivered": True} if s.line.ideal else
                {"sent": s.line.sent, "dropped": s.line.dropped, "in_flight": s.line.in_flight,
                 "latency_s": s.line.model.fixed}
            ) | ({"sensing": s.sensor.sensing} if isinstance(s.sensor, Sensing) else {})
            for s in exp.sensors if not s.key.count("#")
        },
        "estimators": {
            a.config.name: {p: c._asdict() for p, c in a.estimator.counters.items()}
            for a in exp.arms if isinstance(a.estimator, Counted)
        },
        "lost_points": [
            {"arm": a.config.name} | lost._asdict()
            for a in exp.arms if isinstance(a.estimator, LosesPoints) for lost in a.estimator.lost_points
        ],
    }


def _derive(exp: Experiment, raw: dict[str, NDArray[np.float64]]) -> dict[str, NDArray[np.float64]]:
    """The recorded channels plus derived signals: kinematics and references, vectorized."""
    arrays = dict(raw)
    t, ql, vl = raw["t"], raw["qpos"], raw["qvel"]
    errors_task = []
    for a in exp.arms:
        P = a.config.name
        h = a.handle
        q, q_dot = ql[:, list(h.qpos)], vl[:, list(h.dof)]
        arrays[f"{P}/q"], arrays[f"{P}/q_dot"] = q, q_dot
        x = a.kinematics.fk_array(q)
        arrays[f"{P}/x"] = x
        ref = sample(a.trajectory, t)[0] if t.size else np.zeros((0, 2))
        arrays[f"{P}/ref"] = ref
        if a.controller.surface.space == "task":
            err = x - ref
            x_d_base = ref
        else:
            err = q - ref
            x_d_base = a.kinematics.fk_array(ref)
        arrays[f"{P}/x_task"] = a.handle.to_task(x)
        if a.base_in_task != h.base_in_task and a.config.trajectory.kind == "grasp" and exp.object_path:
            # The path was planned from a believed base pose: the task defines the target in the
            # task frame (object path + grasp offset), so the true error is taken there.
            grasp = np.asarray(a.config.trajectory.grasp, dtype=float)
            x_d_task = sample(exp.object_path, t)[0] + grasp
            arrays[f"{P}/x_d_task"] = x_d_task
            d = arrays[f"{P}/x_task"] - x_d_task
            c0, s0 = math.cos(h.base_in_task[2]), math.sin(h.base_in_task[2])
            err = np.stack([c0 * d[:, 0] + s0 * d[:, 1], -s0 * d[:, 0] + c0 * d[:, 1]], -1)  # true base
        else:
            arrays[f"{P}/x_d_task"] = a.handle.to_task(x_d_base)
        arrays[f"{P}/error"] = err
        heading = h.base_in_task[2]
        c, s = math.cos(heading), math.sin(heading)
        errors_task.append(np.stack([c * err[:, 0] - s * err[:, 1], s * err[:, 0] + c * err[:, 1]], -1))
    if len(exp.arms) == 2:
        arrays["sync_error"] = errors_task[0] - errors_task[1]
    arrays.update(nees_arrays(arrays, [a.config.name for a in exp.arms]))  # a joint filter's NEES
    if exp.object_path is not None:
        arrays["object_d"] = sample(exp.object_path, t)[0] if t.size else np.zeros((0, 2))
        if not exp.scene.coupled:
            grasps = [np.asarray(a.config.trajectory.grasp or (0.0, 0.0)) for a in exp.arms]
            centre = sum(arrays[f"{a.config.name}/x_task"] - g for a, g in zip(exp.arms, grasps))
            arrays["object"] = np.asarray(centre) / len(exp.arms)
    return arrays


# ---------------------------------------------------------------- the compiled hot path's runner
def _simulate_compiled(exp: Experiment, progress: bool = False) -> RunResult:
    """:func:`simulate` on the compiled loop (:mod:`visionsync.experiment.compiled`): the same
    arrays bit for bit, the same failure rows and messages (built here from the parts' state that
    the C loop writes back)."""
    cfg = exp.config
    control = Stream("control", control_channels(exp), prefix="")
    n_ticks = int(round(cfg.duration / cfg.timing.control_dt))
    Recorder.check_memory(n_ticks // cfg.timing.record_every + 2, control.width, cfg.name)
    loop = compiled.CompiledLoop(exp, control.width)
    chunk = max(1, loop.n_ticks // 200) if progress else loop.n_ticks + 1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=loop.n_ticks, desc=cfg.name, unit="tick", unit_scale=True, leave=False,
                   mininterval=0.5)
    try:
        code, arm = compiled.OK, -1
        while code == compiled.OK and loop.k <= loop.n_ticks:
            k0 = loop.k
            code, arm = loop.run(min(loop.n_ticks + 1, k0 + chunk))
            if bar is not None:
                bar.update(min(loop.k, loop.n_ticks) - k0)
    finally:
        if bar is not None:
            bar.close()
    loop.sync()
    raw = loop.rec[:loop.rows]  # the rows as the C loop wrote them (no round trip through a list)
    status, message, stop = "ok", "", None
    if code != compiled.OK:
        row: list[float] = []
        exc, stop = _compiled_failure(exp, code, arm, row)
        raw = np.vstack([raw, np.asarray(row, dtype=float).reshape(1, -1)])
        status, message = "diverged", f"stopped at t = {exp.scene.data.time:.4f} s: {exc}"
        log.warning("%s: %s", cfg.name, message)
    raw_arrays, table = compiled.stream_arrays(control, raw), control.table()
    if loop.delayed:  # the link stream, as simulate() declares it
        link = Stream("link", [Channel("t", (), "s"), Channel("receiver", (), "arm index"),
                               Channel("t_capture", (), "s"), Channel("e", (2,), "m or rad")])
        raw_arrays.update(compiled.stream_arrays(link, loop.log[:loop.log_rows]))
        table += link.table()
    arrays = _derive(exp, raw_arrays)
    info = run_info(exp, min(loop.k, loop.n_ticks))
    return RunResult(cfg, arrays, status, message, info, table, stop, ("compiled", None))


def _compiled_failure(exp: Experiment, code: int, arm: int, buf: list[float]) -> tuple[Exception, Stop]:
    """The error that stopped a compiled run, as the Python loop words it, and its record; its
    failure row into ``buf``."""
    names = [a.config.name for a in exp.arms]
    ctrls = [a.controller for a in exp.arms]
    plant = mujoco_plant(exp)  # its view refreshed to the state the C loop left
    view = plant.view
    states = [a.estimator.state(view.t) for a in exp.arms]
    exc: Exception
    limit, t = exp.config.controller.torque_limit, view.t
    if code == compiled.NONFINITE:
        exc = FloatingPointError(f"non-finite state of {nonfinite_part(view, names)}")
        stop = nonfinite_state(t, nonfinite_arm(view, names))
        states, ran = [None] * len(names), []
    elif code == compiled.TORQUE:
        raw = ctrls[arm].raw_state
        assert raw is not None
        exc = torque_failure(names[arm], (raw[12], raw[13]), limit, states[arm], ctrls[arm])
        stop = runaway_torque(t, names[arm], (raw[12], raw[13]), limit)
        ran = [j for j in range(arm + 1) if states[j] is not None]
    else:  # a singular Jacobian: the Python check words it
        st, surf = states[arm], ctrls[arm].surface
        assert st is not None and isinstance(surf, TaskSurface)
        try:
            jacobian_inverse_entries(surf.l1, surf.l2, st.q[0], st.q[1], surf.min_abs_sin_q2)
        except SingularityError as e:
            exc, ran = e, []
            stop = singular_jacobian(t, names[arm], abs(math.sin(st.q[1])), surf.min_abs_sin_q2)
        else:
            raise RuntimeError("compiled loop: a singular Jacobian that the Python check passes")
    buf.extend(failure_row(plant, exp.arms, states, ran, _probe(exp)))
    return exc, stop
