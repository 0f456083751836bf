"""One control tick, ``tick(t) -> τ``, as a function of the loop's parts (DESIGN.md's next seam)::

    scene actors (an occluder on its path) move
    sensors due now ─► sample(t, view) ─► estimator.update, or the delay line (latency)
    delay lines ─► deliver(t) ─► estimator.update
    estimator.predict(t) ─► estimator.state(t) = ArmState
    controller.measure(state, t) ─► link.post(message, t)
    link.latest(t) ─► controller.torque ─► τ ─► estimator.command(t, τ) (the controller → estimator arrow)
    recorded every ``timing.record_every`` ticks: what each part declares (plant, estimator, controller)

The tick sees the physics only through the :class:`~visionsync.experiment.plant.Plant` seam's
read-only view; the driver (:func:`~visionsync.experiment.runner.simulate`) applies the τ it
returns and advances the plant, sampling the sensors whose ticks fall between control ticks
(:meth:`SensorBus.sample_due`). An arm whose estimator has no state yet gets zero torque. A tick
that must not reach the plant (a non-finite state, a torque above ``controller.torque_limit``)
raises :class:`LoopStop` carrying its cause and the controllers that ran; the driver then writes
:meth:`ControlTick.failure_row`.

The tick is a closure over bound methods (:meth:`ControlTick.step`): the 1 kHz loop pays no
attribute lookups (the reason it departs from a method per part).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from visionsync.estimation.base import TakesInput
from visionsync.experiment.parts import ArmSetup, SensorSetup
from visionsync.experiment.plant import Plant
from visionsync.experiment.recorder import Stream
from visionsync.experiment.stops import Stop, nonfinite_state, runaway_torque
from visionsync.measurements import ArmState, Channel, width
from visionsync.schedule import Schedule
from visionsync.sim.view import PlantView

__all__ = ["ControlTick", "SensorBus", "LoopStop", "control_layout", "Recorded", "nonfinite_arm"]

_ZERO2 = (0.0, 0.0)

Torques = list[tuple[float, float]]


class LoopStop(Exception):
    """A tick whose torque must not reach the plant.

    Attributes:
        cause: the error to report (FloatingPointError, OverflowError).
        ran: indices of the arms whose controllers computed a torque this tick.
        stop: the same as a record (:class:`~visionsync.experiment.stops.Stop`).
    """

    def __init__(self, cause: Exception, ran: list[int], stop: Stop) -> None:
        super().__init__(str(cause))
        self.cause, self.ran, self.stop = cause, ran, stop


class SensorBus:
    """The sensors of a run on their schedule: sample those due, deliver what has arrived.

    A sensor without latency hands its measurements to its estimators at once; one with latency
    posts them into its delay line, and :meth:`deliver` hands over what has arrived by ``t``.
    """

    def __init__(self, sensors: Sequence[SensorSetup], schedule: Schedule, arms: Sequence[ArmSetup]) -> None:
        ups = [tuple(arms[i].estimator.update for i in s.arms) for s in sensors]
        at = [schedule.sensors[s.key] for s in sensors]
        self.direct = [(*p, s.sensor.sample, u) for s, p, u in zip(sensors, at, ups) if s.line.ideal]
        self.delayed = [(*p, s.sensor.sample, s.line.post) for s, p in zip(sensors, at) if not s.line.ideal]
        self.arrivals = [(s.line.deliver, u) for s, u in zip(sensors, ups) if not s.line.ideal]

    def sample_due(self, n: int, t: float, view: PlantView) -> None:
        """Sample every sensor whose tick is physics step ``n`` (time ``t`` [s])."""
        for period, phase, sample_fn, updates in self.direct:
            if n >= phase and not (n - phase) % period:
                for meas in sample_fn(t, view):
                    for update in updates:
                        update(meas)
        for period, phase, sample_fn, send in self.delayed:
            if n >= phase and not (n - phase) % period:
                for meas in sample_fn(t, view):
                    send(meas, t)

    def deliver(self, t: float) -> None:
        """Hand every measurement that has arrived by ``t`` [s] to its estimators."""
        for deliver, updates in self.arrivals:
            for meas in deliver(t):
                for update in updates:
                    update(meas)


class Recorded:
    """One arm's recorded parts: what its estimator and controller declare, under its name."""

    def __init__(self, arm: ArmSetup) -> None:
        P = arm.config.name
        est, ctrl = arm.estimator.channels(), arm.controller.channels()
        self.channels = [Channel(f"{P}/{c.name}", c.shape, c.unit) for c in (*est, *ctrl)]
        self.nan_estimator = (math.nan,) * width(est)
        self.nan_controller = (math.nan,) * width(ctrl)


def control_layout(plant: Plant, arms: Sequence[ArmSetup], probe: Any = None) -> list[Channel]:
    """The ``control`` stream: the plant's channels, each arm's (estimator, controller), then the
    probe's (a coupled scene's pot)."""
    out = list(plant.channels())
    for a in arms:
        out += Recorded(a).channels
    if probe is not None:
        out += probe.channels()
    return out


class ControlTick:
    """The control tick of an experiment's parts (see the module).

    Args:
        arms: the wired arms (estimators, controllers).
        bus: the sensors.
        link: the link between the controllers (``post``, ``latest``).
        plant: the plant seam (its view, its recorded channels).
        control: the preallocated ``control`` stream (laid out by :func:`control_layout`).
        actors: called with the time first (scene actors).
        dt: the control period [s]; torque_limit: [N m]; record_every: ticks per recorded row.
        probe: a part recorded last (``channels``, ``record(out)``), or None.
    """

    def __init__(self, arms: Sequence[ArmSetup], bus: SensorBus, link: Any, plant: Plant, control: Stream,
                 actors: Sequence[Callable[[float], None]], dt: float, torque_limit: float,
                 record_every: int, probe: Any = None) -> None:
        self.arms, self.bus, self.link, self.plant = arms, bus, link, plant
        self.control, self.actors, self.probe = control, tuple(actors), probe
        self.dt, self.torque_limit, self.record_every = dt, torque_limit, record_every
        self.names = [a.config.name for a in arms]
        self.recorded = [Recorded(a) for a in arms]
        self.states: list[ArmState | None] = [None] * len(arms)
        ests = [a.estimator for a in arms]
        #: The controller -> estimator arrow: ``command`` of each estimator that takes its input.
        self.commands: list[Callable[[float, tuple[float, float]], None] | None] = [
            e.command if isinstance(e, TakesInput) and e.takes_input else None for e in ests]
        self.step = self._bind()

    def _bind(self) -> Callable[[int, int, float], Torques]:
        """``step(k, n, t) -> τ`` of every arm: control tick ``k`` at physics step ``n``, time ``t``."""
        actors, view = self.actors, self.plant.view
        sample_due, arrivals = self.bus.sample_due, self.bus.arrivals
        ests = [a.estimator for a in self.arms]
        predicting = [e for e in ests if e.predicts]
        state_of = [e.state for e in ests]
        ctrls = [a.controller for a in self.arms]
        measure, torque = [c.measure for c in ctrls], [c.torque for c in ctrls]
        post, latest, commands, names = self.link.post, self.link.latest, self.commands, self.names
        states, dt, limit, every = self.states, self.dt, self.torque_limit, self.record_every
        plant_record, probe_record, est_record, ctrl_record, nan = self._record_parts()
        control = self.control
        buf, w, size = control.buffer, control.width, len(control.buffer)
        row: list[float] = []  # the recorded row, reused every tick
        arms = range(len(ests))

        def step(k: int, n: int, t: float) -> Torques:
            for act in actors:  # scene actors (an occluder on its path) move before anything looks
                act(t)
            if not math.isfinite(sum(view.qpos) + sum(view.qvel)):
                states[:] = [None] * len(states)
                raise LoopStop(FloatingPointError(f"non-finite state of {self._nonfinite()}"), [],
                               nonfinite_state(t, nonfinite_arm(view, names)))
            sample_due(n, t, view)
            for deliver, updates in arrivals:  # SensorBus.deliver, unrolled (no call without latency)
                for meas in deliver(t):
                    for update in updates:
                        update(meas)
            for est in predicting:
                est.predict(t)
            for i in arms:
                st = states[i] = state_of[i](t)
                if st is not None:
                    post(measure[i](st, t), t)
            taus: Torques = []
            for i in arms:
                if states[i] is None:  # nothing measured yet: no torque
                    taus.append(_ZERO2)
                    cmd = commands[i]
                    if cmd is not None:
                        cmd(t, _ZERO2)
                    continue
                tau = torque[i](latest(names[i], t), dt)
                if not (abs(tau[0]) <= limit and abs(tau[1]) <= limit):
                    ran = [j for j in range(i + 1) if states[j] is not None]
                    raise LoopStop(torque_failure(names[i], tau, limit, states[i], ctrls[i]), ran,
                                   runaway_torque(t, names[i], tau, limit))
                taus.append(tau)
                cmd = commands[i]
                if cmd is not None:  # the controller -> estimator arrow: τ as applied
                    cmd(t, tau)
            if not k % every:  # the recorded row: what each part declares, appended by the part
                row.clear()
                plant_record(row)
                for i in arms:
                    st = states[i]
                    if st is None:
                        row.extend(nan[i])
                        continue
                    est_record[i](st, row)
                    ctrl_record[i](row)
                if probe_record is not None:
                    probe_record(row)
                end = control.end  # Stream.row, unrolled (the 1 kHz path: one call fewer)
                if len(row) != w or end + w > size:
                    control.row(row)  # raises, naming what does not fit
                buf[end : end + w] = row
                control.end = end + w
            return taus

        return step

    def _record_parts(self) -> tuple[Any, ...]:
        """What the recorded row is made of: each part appends what it declares (plant, each arm's
        estimator and controller, or their NaN row without a state; the probe)."""
        probe = self.probe
        return (self.plant.record, probe.record if probe is not None else None,
                [a.estimator.record for a in self.arms], [a.controller.record for a in self.arms],
                [r.nan_estimator + r.nan_controller for r in self.recorded])

    def failure_row(self, ran: Sequence[int]) -> None:
        """The row of the tick that stopped a run (:func:`failure_row`) into the control stream."""
        self.control.row(failure_row(self.plant, self.arms, self.states, ran, self.probe))

    def _nonfinite(self) -> str:
        return nonfinite_part(self.plant.view, self.names)


def nonfinite_arm(view: PlantView, names: Sequence[str]) -> str | None:
    """The first arm whose joints hold a non-finite state (None: an unactuated body does)."""
    for name in names:
        i1, i2, j1, j2 = view.joint_index(name)
        ql, vl = view.qpos, view.qvel
        if not all(math.isfinite(v) for v in (ql[i1], ql[i2], vl[j1], vl[j2])):
            return name
    return None


def nonfinite_part(view: PlantView, names: Sequence[str]) -> str:
    """What holds the non-finite state: the first arm whose joints do, else an unactuated body."""
    arm = nonfinite_arm(view, names)
    return f"arm {arm!r}" if arm is not None else "an unactuated body"


def failure_row(plant: Plant, arms: Sequence[ArmSetup], states: Sequence[ArmState | None],
                ran: Sequence[int], probe: Any = None) -> list[float]:
    """The row of the tick that stopped a run: the state as it was, the controllers that ran
    this tick with what they computed (the runaway torque included), NaN for the others."""
    row: list[float] = []
    plant.record(row)
    for i, a in enumerate(arms):
        r, st = Recorded(a), states[i]
        if st is None:
            row.extend(r.nan_estimator)
        else:
            a.estimator.record(st, row)
        if i in ran and a.controller.raw_state is not None:
            a.controller.record(row)
        else:
            row.extend(r.nan_controller)
    if probe is not None:
        probe.record(row)
    return row


def torque_failure(
    name: str, tau: tuple[float, float], limit: float, state: ArmState | None, controller: Any
) -> Exception:
    """The error of a torque that must not reach the plant, naming its real cause."""
    tau1, tau2 = tau
    if math.isfinite(tau1) and math.isfinite(tau2):
        return OverflowError(
            f"runaway torque on arm {name!r}: |tau| = {max(abs(tau1), abs(tau2)):.3g} N m > "
            f"torque_limit {limit:g}"
        )
    cause = "the controller's gains or parameter estimate"
    cs = controller.state
    if state is not None:
        bad = [f for f in ("q", "q_dot", "x", "x_dot") if getattr(state, f) is not None
               and not all(math.isfinite(v) for v in getattr(state, f))]
        if bad:
            cause = f"a non-finite estimator state ({', '.join(bad)} = "
            cause += ", ".join(str(getattr(state, f)) for f in bad) + ")"
        elif not all(math.isfinite(v) for v in controller.theta_used):
            cause = f"a non-finite parameter estimate {controller.theta_used}"
        elif cs is not None and not all(map(math.isfinite, (*cs.eps, *cs.eps_int))):
            cause = "a non-finite peer message (synchronization error)"
    return FloatingPointError(f"non-finite torque on arm {name!r} from {cause}")

