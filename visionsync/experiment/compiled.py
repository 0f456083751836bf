"""The compiled hot path: the encoder/ideal control loop in C (``hotloop.c``), bit for bit.

``timing.hot_path`` chooses the loop of a run:

* ``"python"`` — the reference loop of :func:`visionsync.experiment.runner.simulate`;
* ``"compiled"`` — the C loop; a run it cannot take (see :func:`unsupported`), or a build without
  the extension, is refused with a one-line :class:`~visionsync.errors.ConfigError` naming why and
  the fallback, before the first step: never something else silently;
* ``"auto"`` (the default) — the C loop where it applies, else the Python loop with one INFO line.

The C loop runs what the Python loop runs for joint sensors (``ideal``, ``encoder``) without
latency on the control ticks, pass-through estimators, an ideal link or one with a fixed delay
(two arms), and no coupled pot:
trajectories, surfaces, regressor, adaptation, robust term, coupling, encoder and link ported
operation for operation (``tests/test_compiled.py`` checks every recorded array of every
supported preset and reproduction run against the Python loop, bit for bit). This module packs the
parts' parameters and state into flat arrays (the layout constants mirror ``hotloop.c``), runs
ticks in chunks and writes the state back into the Python objects, so that after a run the parts
are as the Python loop leaves them (the runner's failure rows and messages are built from them).
"""

from __future__ import annotations

import dataclasses as dc
import glob
import logging
import math
import os
import types
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import ExperimentConfig
from visionsync.config.kinds import estimator_kind, kind_of
from visionsync.config.taught import ANY, Schema, none, untaught
from visionsync.control.adaptation import FixedParameters, GradientAdaptation
from visionsync.control.controller import CHANNELS as CONTROLLER_CHANNELS
from visionsync.control.coupling import CrossCoupling, NoCoupling
from visionsync.control.robust import NoRobust, SaturationRobust, SignRobust
from visionsync.control.surface import JointSurface, TaskSurface
from visionsync.errors import ConfigError
from visionsync.estimation.base import JOINT_CHANNELS, PassThrough
from visionsync.experiment.parts import Experiment
from visionsync.measurements import ArmState
from visionsync.messages import SyncMessage
from visionsync.sensors.joint import EncoderSensor, IdealSensor
from visionsync.trajectories import Cubic, GraspPoint, Sinusoid

__all__ = ["HOT_PATHS", "C_SCHEMA", "CompiledLoop", "available", "unsupported", "untaught_option",
           "use_compiled", "OK", "NONFINITE",
           "TORQUE", "SINGULAR", "with_hot_path", "bare_steps", "stream_arrays", "why_python"]

log = logging.getLogger(__name__)

#: The values of ``timing.hot_path``.
HOT_PATHS = ("python", "compiled", "auto")
#: What a call of the C loop returns as its code: done, a non-finite state at the start of a
#: tick, a torque above the limit (or not finite), a singular Jacobian in the task-space reference.
OK, NONFINITE, TORQUE, SINGULAR = 0, 1, 2, 3

# Layout of the arrays handed to hotloop.c (its enums).
_G_NI, _GF_NF = 10, 3
_AI, _AF, _S, _SG = 24, 96, 72, 8
_Q, _L = 8, 5  # a message in flight on a delayed link; a delivered message's log row
(AI_I1, AI_I2, AI_J1, AI_J2, AI_A1, AI_A2, AI_SENSOR, AI_PERIOD, AI_PHASE, AI_SURFACE, AI_ROTATE, AI_NP,
 AI_ADAPT, AI_GAMMA, AI_LOWER, AI_UPPER, AI_ROBUST, AI_CPL, AI_KEPS, AI_TRAJ, AI_HEAD0, AI_WINDUP) = range(22)
(AF_RES, AF_ALPHA, AF_T, AF_L1, AF_L2, AF_MARGIN, AF_LAM, AF_KD, AF_BETA, AF_KEPS, AF_ROT, AF_GRAV, AF_GDIAG,
 AF_GFULL, AF_LOWER, AF_UPPER, AF_DZ2, AF_RK, AF_RPHI, AF_TRAJ, AF_LEAK, AF_EIMAX) = (
    0, 1, 2, 3, 4, 5, 6, 10, 14, 18, 22, 24, 26, 31, 56, 61, 66, 67, 69, 71, 80, 81)
#: The options of a part that the C loop was taught, by attribute (a value outside is refused, so
#: that a new option runs in Python until hotloop.c implements it bit for bit).
C_OPTIONS = {"antiwindup": ("none", "leak", "clamp")}
(S_HASPREV, S_PREV, S_RATE, S_HASST, S_ST_T, S_ST_Q, S_ST_QD, S_ERR, S_TRIG, S_TH, S_EI, S_RAW, S_HASRAW,
 S_THU, S_HASMSG, S_MSG, S_SENDER, S_OWN, S_NOW, S_QHEAD, S_QCOUNT, S_SENT, S_DELIV) = (
    0, 1, 3, 5, 6, 7, 9, 11, 19, 24, 29, 31, 46, 47, 52, 53, 58, 59, 60, 61, 62, 63, 64)
SG_LOGROWS = 1
#: Widths of an arm's part of the recorded row as the parts declare their channels (hotloop.c
#: writes the same: the estimator's q, q' then the controller's raw state, then Θ̂).
JOINT_WIDTH = sum(c.width for c in JOINT_CHANNELS)
RAW_WIDTH = sum(c.width for c in CONTROLLER_CHANNELS)

_ext: ModuleType | None = None
_ext_error: str | None = None


def _load() -> ModuleType | None:
    """The extension, bound to the loaded libmujoco (once per process); None where it is missing."""
    global _ext, _ext_error
    if _ext is not None or _ext_error is not None:
        return _ext
    try:
        from visionsync.experiment import _hotloop  # type: ignore[attr-defined]
    except ImportError as exc:
        _ext_error = (f"the compiled hot path is not built ({exc}; reinstall with a C compiler: "
                      "bash scripts/install.sh)")
        return None
    libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    if not libs:
        _ext_error = f"no libmujoco.so* beside {mujoco.__file__}"
        return None
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint name='j'/><geom size='0.1'/></body>"
                                       "</worldbody><actuator><motor joint='j'/></actuator></mujoco>")
    d = mujoco.MjData(m)
    try:
        _hotloop.init(libs[0], d._address, d.qpos.ctypes.data, d.qvel.ctypes.data, d.ctrl.ctypes.data)
    except ImportError as exc:
        _ext_error = f"the compiled hot path cannot bind MuJoCo: {exc}"
        return None
    _ext = _hotloop
    return _ext


def available() -> str | None:
    """None when the extension is built and bound; else why not."""
    _load()
    return _ext_error


_TWIN = "the C loop"


def _sensors(entries: Any, where: str) -> str | None:
    """Each ``[[sensors]]`` entry against what the C loop was taught of its kind."""
    for e in entries:
        kind = kind_of(e)
        if kind.compiled is None:
            return (f"{e.key}: kind {e.kind!r} (the C loop was not taught it: sensors of {kind.measures} "
                    "and their estimators run in Python)")
        why = untaught(e, kind.compiled, e.key, _TWIN)
        if why:
            return why
    return None


def _estimator(est: Any, where: str) -> str | None:
    """``[estimator]`` against what the C loop was taught of its kind."""
    kind = estimator_kind(est.kind)
    if kind.compiled is None:
        return f"estimator.kind {est.kind!r} (the C loop was not taught it: it runs in Python)"
    return untaught(est, kind.compiled, where, _TWIN)


def _random_link(value: Any, where: str) -> str | None:
    if value == 0:
        return None
    return f"a link with jitter or loss (its random draws run in Python): {where} = {value!r}"


#: What the C loop (``hotloop.c``) was taught of a config, field by field and option by option
#: (:mod:`visionsync.config.taught`): a field added to a section since, or a value outside an
#: option's list here, sends the run to the Python loop (``auto``) or refuses it (``compiled``)
#: with the field named, until the C loop implements it bit for bit and is taught it here. The
#: sensors and the estimator are their kinds' (``compiled`` of :mod:`visionsync.kinds`).
C_SCHEMA: dict[str, Schema] = {
    "name": ANY, "description": ANY, "scene": ANY, "duration": ANY, "seed": ANY,
    "timing": {"physics_dt": ANY, "control_dt": ANY, "record_dt": ANY, "hot_path": ANY},
    "controller": {
        "space": ("joint", "task"), "model": ("planar3", "planar5"), "lam": ANY, "k_d": ANY,
        "singularity_margin": ANY, "torque_limit": ANY,
        "adaptation": {"law": ("gradient", "none"), "gamma": ANY, "theta_hat0": ANY, "dead_zone": ANY,
                       "theta_min": ANY, "theta_max": ANY},
        "robust": {"kind": ("none", "sign", "saturation"), "k": ANY, "phi": ANY},
        "coupling": {"kind": ("none", "cross"), "k_eps": ANY, "beta": ANY,
                     "antiwindup": C_OPTIONS["antiwindup"], "leak": ANY, "eps_int_max": ANY},
    },
    "sensors": _sensors,
    "estimator": _estimator,
    "occluder": none("a scene actor, moved by the Python loop"),
    "link": {"delay": ANY, "jitter": _random_link, "jitter_sigma": ANY, "loss": _random_link,
             "burst_loss": ANY, "p_good_bad": _random_link, "p_bad_good": ANY,
             "missing": ("hold", "extrapolate")},
    "object": {"start": ANY, "end": ANY, "t_f": ANY},
    "arms": {"name": ANY, "elbow": ("up", "down"), "q0_offset_deg": ANY, "q_dot0": ANY, "base_error": ANY,
             "trajectory": {"kind": ("sinusoid", "cubic", "grasp"), "amplitude": ANY, "offset": ANY,
                            "omega": ANY, "phase": ANY, "start": ANY, "end": ANY, "t_f": ANY, "grasp": ANY}},
}


def untaught_option(cfg: ExperimentConfig) -> str | None:
    """The first field or value of ``cfg`` the C loop was not taught (:data:`C_SCHEMA`); None: every
    one was."""
    return untaught(cfg, C_SCHEMA, "", _TWIN)


def unsupported(exp: Experiment) -> str | None:
    """Why the C loop cannot run ``exp`` (None: it can): an option it was not taught
    (:func:`untaught_option`), then what the built parts hold that it does not run."""
    cfg = exp.config
    why = untaught_option(cfg)
    if why:
        return why
    link = exp.link.model
    if link.random:
        return "a link with jitter or loss (its random draws run in Python)"
    if not link.ideal and len(exp.arms) != 2:
        return "a delayed link between other than two arms"
    if exp.scene.coupled:
        return "a coupled pot scene (its grasp forces are recorded by the Python loop)"
    if exp.actors:
        return "scene actors (an occluder)"
    if not exp.schedule.aligned:
        return "joint sensors sampling between control ticks"
    if len(exp.sensors) != len(exp.arms):
        return "other than one joint sensor per arm"
    for i, s in enumerate(exp.sensors):
        if type(s.sensor) not in (IdealSensor, EncoderSensor) or s.arms != (i,):
            return f"sensor {s.sensor.name!r} is not a joint sensor of its own arm"
        if not s.line.ideal:
            return "feedback.latency > 0 (the delay line runs in Python)"
    patched = _patched(exp)
    if patched:
        return f"{patched} replaced on the instance (the C loop runs the classes' own code)"
    for a in exp.arms:
        c = a.controller
        why = (
            "an estimator other than the pass-through" if type(a.estimator) is not PassThrough else
            "a surface other than joint or task" if type(c.surface) not in (JointSurface, TaskSurface) else
            "a regressor of other than 3 or 5 parameters" if c.model.n_params not in (3, 5) else
            "an adaptation law other than gradient or none"
            if type(c.adaptation) not in (GradientAdaptation, FixedParameters) else
            "a robust term other than none, sign or saturation"
            if type(c.robust) not in (NoRobust, SignRobust, SaturationRobust) else
            "a coupling other than none or cross" if type(c.coupling) not in (NoCoupling, CrossCoupling) else
            _coupling_unsupported(c.coupling) or
            _trajectory_unsupported(getattr(c.surface, "trajectory", None))
        )
        if why:
            return f"arm {a.config.name!r}: {why}"
    return None


def _patched(exp: Experiment) -> str | None:
    """The first part whose method was replaced on the instance (a test's probe, a wrapper)."""
    parts: list[tuple[str, Any]] = [("the link's method", exp.link)]
    for s in exp.sensors:
        parts.append((f"a method of sensor {s.sensor.name!r}", s.sensor))
    for a in exp.arms:
        c = a.controller
        for what, obj in (("estimator", a.estimator), ("controller", c), ("surface", c.surface),
                          ("adaptation", c.adaptation), ("robust term", c.robust), ("coupling", c.coupling)):
            parts.append((f"a method of arm {a.config.name!r}'s {what}", obj))
    for what, obj in parts:
        if any(isinstance(v, (types.FunctionType, types.MethodType, types.BuiltinFunctionType))
               for v in getattr(obj, "__dict__", {}).values()):
            return what
    return None


def _coupling_unsupported(cp: NoCoupling | CrossCoupling) -> str | None:
    """An option of the cross coupling that :data:`C_OPTIONS` does not hold."""
    if isinstance(cp, CrossCoupling) and cp.antiwindup not in C_OPTIONS["antiwindup"]:
        return (f"controller.coupling.antiwindup {cp.antiwindup!r} (the C loop implements "
                f"{', '.join(C_OPTIONS['antiwindup'])})")
    return None


def _trajectory_unsupported(tr: Any) -> str | None:
    if type(tr) in (Sinusoid, Cubic):
        return None
    if type(tr) is GraspPoint and type(tr.object_path) is Cubic:
        return None
    return f"a trajectory of kind {type(tr).__name__}"


def with_hot_path(cfg: ExperimentConfig, hot_path: str | None) -> ExperimentConfig:
    """``cfg`` with ``timing.hot_path`` set (None: as it is)."""
    if hot_path is None:
        return cfg
    if hot_path not in HOT_PATHS:
        raise ConfigError(f"unknown hot path {hot_path!r}; valid: {', '.join(HOT_PATHS)}")
    return dc.replace(cfg, timing=dc.replace(cfg.timing, hot_path=hot_path))  # type: ignore[arg-type]


def why_python(exp: Experiment) -> str | None:
    """Why ``exp`` runs on the Python loop: what :func:`use_compiled` found (None: the C loop
    takes it); ``timing.hot_path = 'python'`` when the config asks for that loop."""
    if exp.config.timing.hot_path == "python":
        return "timing.hot_path = 'python'"
    return unsupported(exp) or available()


def use_compiled(exp: Experiment) -> bool:
    """Whether ``exp`` runs on the C loop, from ``timing.hot_path``.

    Raises:
        ConfigError: ``"compiled"`` asked for where it cannot run (the one line says why and names
            the fallback).
    """
    choice = exp.config.timing.hot_path
    if choice == "python":
        return False
    why = unsupported(exp) or available()
    if why is None:
        return True
    if choice == "compiled":
        raise ConfigError(f"timing.hot_path = 'compiled' cannot run {exp.config.name!r}: {why}; "
                          "use timing.hot_path = 'python' or 'auto' (the Python loop)")
    log.info("%s: the Python loop (timing.hot_path = 'auto': %s)", exp.config.name, why)
    return False


def _mat(v: Any) -> list[float]:
    return [float(x) for x in v]


@dataclass
class _Arrays:
    gi: NDArray[np.int64]
    gf: NDArray[np.float64]
    ai: NDArray[np.int64]
    af: NDArray[np.float64]
    st: NDArray[np.float64]


class CompiledLoop:
    """``exp`` packed for the C loop (check :func:`unsupported` first).

    Attributes:
        rec: the recorded rows of the ``control`` stream, shape (capacity, width); ``rows`` filled.
        k: the next control tick to run.
    """

    def __init__(self, exp: Experiment, width: int) -> None:
        ext = _load()
        if ext is None:
            raise ConfigError(_ext_error or "the compiled hot path is not available")
        self._ext = ext
        self.exp = exp
        cfg = exp.config
        m = exp.scene.model
        n = len(exp.arms)
        self.n_ticks = int(round(cfg.duration / cfg.timing.control_dt))
        rec_every = cfg.timing.record_every
        expected = 1 + m.nq + m.nv + sum(JOINT_WIDTH + RAW_WIDTH + a.model.n_params for a in exp.arms)
        if expected != width:
            raise RuntimeError(f"compiled loop: control row of {width} values, the C loop writes {expected}")
        gi = np.zeros(_G_NI, dtype=np.int64)
        self.delayed = not exp.link.model.ideal
        # in flight per receiver: the delay's ticks, and those before its own first measurement
        phase = max((exp.schedule.sensors[s.key][1] for s in exp.sensors), default=0)
        qcap = (math.ceil(exp.link.model.fixed / cfg.timing.control_dt) + 4
                + phase // exp.schedule.control_steps
                + max((ln.in_flight for ln in exp.link.lines.values()), default=0))
        gi[:] = (n, self.n_ticks, exp.schedule.control_steps, rec_every, m.nq, m.nv,
                 exp.link.missing == "extrapolate", width, self.delayed, qcap)
        gf = np.array([cfg.timing.control_dt, cfg.controller.torque_limit, exp.link.model.fixed], dtype=float)
        # the delayed link's queues (one per receiver) and its log of delivered messages
        self._q = np.zeros(n * qcap * _Q if self.delayed else _Q, dtype=float)
        # every message sent is delivered at most once: (n - 1) senders a tick, for each receiver
        rows = n * (n - 1) * (self.n_ticks + 1) + n * qcap
        self.log = np.zeros((rows if self.delayed else 1, _L), dtype=float)
        self._qcap = qcap
        ai = np.zeros(n * _AI, dtype=np.int64)
        af = np.zeros(n * _AF, dtype=float)
        st = np.zeros(_SG + n * _S, dtype=float)
        for i, a in enumerate(exp.arms):
            self._pack_arm(i, a, ai[i * _AI:(i + 1) * _AI], af[i * _AF:(i + 1) * _AF])
        self._a = _Arrays(gi, gf, ai, af, st)
        self._pack_state()
        self.rec = np.zeros((self.n_ticks // rec_every + 2, width), dtype=float)
        self.rows = 0
        self.k = 0

    def _pack_arm(self, i: int, a: Any, ai: NDArray[np.int64], af: NDArray[np.float64]) -> None:
        exp = self.exp
        h, c = a.handle, a.controller
        sensor = exp.sensors[i].sensor
        period, phase = exp.schedule.sensors[exp.sensors[i].key]
        ai[AI_I1:AI_A2 + 1] = (h.qpos[0], h.qpos[1], h.dof[0], h.dof[1], h.actuators[0], h.actuators[1])
        ai[AI_SENSOR] = type(sensor) is EncoderSensor
        ai[AI_PERIOD], ai[AI_PHASE] = period, phase
        if isinstance(sensor, EncoderSensor):
            af[AF_RES], af[AF_ALPHA], af[AF_T] = sensor.resolution, sensor.alpha, sensor.period
        surf = c.surface
        ai[AI_SURFACE] = type(surf) is TaskSurface
        if isinstance(surf, TaskSurface):
            af[AF_L1], af[AF_L2], af[AF_MARGIN] = surf.l1, surf.l2, surf.min_abs_sin_q2
        rotate, rot = c.frame
        ai[AI_ROTATE] = rotate
        af[AF_ROT:AF_ROT + 2] = rot
        af[AF_LAM:AF_LAM + 4] = _mat(c.lam)
        af[AF_KD:AF_KD + 4] = _mat(c.k_d)
        p = c.model.n_params
        ai[AI_NP] = p
        af[AF_GRAV:AF_GRAV + 2] = c.model.gravity
        ad = c.adaptation
        if isinstance(ad, GradientAdaptation):
            ai[AI_ADAPT] = 1
            diag3, diag, g_diag, g_rows = ad.gain_form
            ai[AI_GAMMA] = 0 if diag3 else 1 if diag else 2
            af[AF_GDIAG:AF_GDIAG + p] = g_diag
            af[AF_GFULL:AF_GFULL + p * p] = [v for row in g_rows for v in row]
            af[AF_DZ2] = ad.dead_zone2
            if ad.lower is not None:
                ai[AI_LOWER], af[AF_LOWER:AF_LOWER + p] = 1, ad.lower
            if ad.upper is not None:
                ai[AI_UPPER], af[AF_UPPER:AF_UPPER + p] = 1, ad.upper
        rb = c.robust
        if isinstance(rb, SignRobust):
            ai[AI_ROBUST], af[AF_RK:AF_RK + 2] = 1, rb.k
        elif isinstance(rb, SaturationRobust):
            ai[AI_ROBUST], af[AF_RK:AF_RK + 2], af[AF_RPHI:AF_RPHI + 2] = 2, rb.k, rb.phi
        cp = c.coupling
        ai[AI_CPL] = cp.active
        ai[AI_KEPS] = c.k_eps_active
        af[AF_BETA:AF_BETA + 4] = _mat(cp.beta)
        af[AF_KEPS:AF_KEPS + 4] = _mat(cp.k_eps)
        if isinstance(cp, CrossCoupling):
            ai[AI_WINDUP] = C_OPTIONS["antiwindup"].index(cp.antiwindup)
            af[AF_LEAK], af[AF_EIMAX] = cp.leak, cp.eps_int_max
        tr = surf.trajectory
        t = af[AF_TRAJ:]
        if isinstance(tr, Sinusoid):
            ai[AI_TRAJ] = 0
            t[:6] = (*tr.amplitude, tr.omega, tr.phase, *tr.offset)
        elif isinstance(tr, Cubic):
            ai[AI_TRAJ] = 1
            t[:5] = (*tr.start, *tr.end, tr.t_f)
        else:
            path = tr.object_path
            ai[AI_TRAJ], ai[AI_HEAD0] = 2, tr.heading == 0.0
            t[:9] = (*path.start, *path.end, path.t_f, *tr.frame)

    def _arm_state(self, i: int) -> NDArray[np.float64]:
        return self._a.st[_SG + i * _S:_SG + (i + 1) * _S]

    def _pack_state(self) -> None:
        """The parts' current state into the state array (a fresh run: all at their start)."""
        exp = self.exp
        link = exp.link
        posted, own, latest = link.posted
        self._a.st[0] = posted
        index = {a.config.name: j for j, a in enumerate(exp.arms)}
        for i, a in enumerate(exp.arms):
            s = self._arm_state(i)
            sensor, c = exp.sensors[i].sensor, a.controller
            prev, rate = sensor.filter_state if isinstance(sensor, EncoderSensor) else (None, None)
            if prev is not None:
                s[S_HASPREV], s[S_PREV:S_PREV + 2], s[S_RATE:S_RATE + 2] = 1, prev, rate
            est = a.estimator.state(0.0)
            if est is not None:
                s[S_HASST], s[S_ST_T] = 1, est.t
                s[S_ST_Q:S_ST_Q + 2], s[S_ST_QD:S_ST_QD + 2] = est.q, est.q_dot
            _, _, err = c.measured
            if len(err) == 8:
                s[S_ERR:S_ERR + 8] = err
            if isinstance(c.surface, TaskSurface):
                s[S_TRIG:S_TRIG + 5] = c.surface.trig
            p = c.model.n_params
            s[S_TH:S_TH + p] = c.adaptation.theta_hat
            s[S_EI:S_EI + 2] = c.coupling.eps_int
            if c.raw_state is not None:
                s[S_HASRAW], s[S_RAW:S_RAW + RAW_WIDTH] = 1, c.raw_state
                s[S_THU:S_THU + p] = c.theta_used
            msg = latest[a.config.name]
            if msg is not None:
                s[S_HASMSG], s[S_MSG:S_MSG + 5] = 1, msg[1:6]
                s[S_SENDER] = index[msg.sender]
            s[S_OWN] = own[a.config.name]
            s[S_NOW] = c.measured[1]
            line = link.lines[a.config.name]
            s[S_SENT], s[S_DELIV] = line.sent, line.delivered
            if self.delayed:
                queued = line.queue
                s[S_QCOUNT] = len(queued)
                q = self._q[i * self._qcap * _Q:(i + 1) * self._qcap * _Q].reshape(self._qcap, _Q)
                for j, (arrival, _, msg) in enumerate(queued):
                    q[j, 0], q[j, 1:6], q[j, 6] = arrival, msg[1:6], index[msg.sender]

    def run(self, k1: int) -> tuple[int, int]:
        """Control ticks from :attr:`k` up to ``k1`` (at most ``n_ticks`` + 1): (code, arm).

        ``code`` is :data:`OK` or the failure of tick :attr:`k` (``arm``: whose torque or Jacobian).
        """
        a, d = self._a, self.exp.scene.data
        code, arm, k, rows = self._ext.run(self.exp.scene.model._address, d._address, a.gi, a.gf, a.ai, a.af,
                                           a.st, self.rec, self._q, self.log, self.rows, self.k, k1)
        self.k, self.rows = k, rows
        return code, arm

    def sync(self) -> None:
        """Write the state array back into the parts (sensors, estimators, controllers, link)."""
        exp = self.exp
        link = exp.link
        own: dict[str, int] = {}
        latest: dict[str, SyncMessage | None] = {}
        names = [a.config.name for a in exp.arms]
        for i, a in enumerate(exp.arms):
            s = self._arm_state(i).tolist()
            sensor, c = exp.sensors[i].sensor, a.controller
            if isinstance(sensor, EncoderSensor) and s[S_HASPREV]:
                sensor.filter_state = ((s[S_PREV], s[S_PREV + 1]), (s[S_RATE], s[S_RATE + 1]))
            state = None
            if s[S_HASST]:
                q, q_dot = (s[S_ST_Q], s[S_ST_Q + 1]), (s[S_ST_QD], s[S_ST_QD + 1])
                state = ArmState(s[S_ST_T], q, q_dot, None, None)
                assert isinstance(a.estimator, PassThrough)
                a.estimator.hold(state)
                c.measured = (state, s[S_NOW], tuple(s[S_ERR:S_ERR + 8]))
            if isinstance(c.surface, TaskSurface):
                t1, t2, t3, t4, t5 = s[S_TRIG:S_TRIG + 5]
                c.surface.trig = (t1, t2, t3, t4, t5)
            p = c.model.n_params
            c.adaptation.theta_hat[:] = s[S_TH:S_TH + p]
            c.coupling.eps_int[:] = s[S_EI:S_EI + 2]
            if s[S_HASRAW]:
                c.raw_state = tuple(s[S_RAW:S_RAW + RAW_WIDTH])
                c.theta_used = tuple(s[S_THU:S_THU + p])
            if s[S_HASMSG]:
                m = s[S_MSG:S_MSG + 5]
                latest[names[i]] = SyncMessage(names[int(s[S_SENDER])], m[0], m[1], m[2], m[3], m[4])
            own[names[i]] = int(s[S_OWN])
            line = link.lines[names[i]]
            line.sent, line.delivered = int(s[S_SENT]), int(s[S_DELIV])
            if self.delayed:
                head, count = int(s[S_QHEAD]), int(s[S_QCOUNT])
                qa = self._q[i * self._qcap * _Q:(i + 1) * self._qcap * _Q].reshape(self._qcap, _Q).tolist()
                ring = [qa[(head + j) % self._qcap] for j in range(count)]
                line.resume([(e[0], line.sent - count + 1 + j, SyncMessage(names[int(e[6])], *e[1:6]))
                             for j, e in enumerate(ring)],
                            seq=line.sent)  # no loss: one sequence number per message sent
        link.posted = (int(self._a.st[0]), own, latest)

    @property
    def log_rows(self) -> int:
        """Messages the delayed link delivered (rows of :attr:`log`)."""
        return int(self._a.st[SG_LOGROWS])



def stream_arrays(stream: Any, raw: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """``raw`` rows of ``stream``'s layout as its named arrays, shape (N, *channel.shape), as
    :meth:`~visionsync.experiment.recorder.Stream.arrays` gives them from its buffer."""
    out, col = {}, 0
    for c in stream.channels:
        out[stream.prefix + c.name] = raw[:, col:col + c.width].reshape((-1, *c.shape))
        col += c.width
    return out


def bare_steps(model: mujoco.MjModel, data: mujoco.MjData, n: int) -> None:
    """``n`` mj_step calls from C (the benchmark's floor for a compiled loop)."""
    ext = _load()
    if ext is None:
        raise ConfigError(_ext_error or "the compiled hot path is not available")
    ext.bare(model._address, data._address, n)
