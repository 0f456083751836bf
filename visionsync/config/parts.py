"""The parts of an experiment's config besides its sensors and estimator: timing, controller,
link, arms and their trajectories, the carried object, the occluder."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from visionsync.config.reader import Gain, Vector, meta
from visionsync.errors import ConfigError

__all__ = ["TimingConfig", "AdaptationConfig", "RobustConfig", "CouplingConfig", "ControllerConfig",
           "LinkConfig", "TrajectoryConfig", "ObjectConfig", "ArmConfig", "OccluderConfig"]


@dataclass(frozen=True)
class TimingConfig:
    """Rates: physics step, digital control period and recording period [s].

    ``control_dt`` must be an integer multiple of ``physics_dt``, and ``record_dt`` of
    ``control_dt``. ``hot_path`` chooses the loop (:mod:`visionsync.experiment.compiled`):
    ``python`` (the reference), ``compiled`` (the C loop, refused where it cannot run) or ``auto``
    (the C loop where it can run, else the Python loop; bit for bit the same arrays).
    """

    physics_dt: float = field(default=1e-4, metadata=meta("physics step [s]", positive=True))
    control_dt: float = field(default=1e-4, metadata=meta("control period [s]", positive=True))
    record_dt: float = field(default=1e-3, metadata=meta("recording period [s]", positive=True))
    hot_path: Literal["python", "compiled", "auto"] = "auto"

    def __post_init__(self) -> None:
        _divides(self.physics_dt, self.control_dt, "timing.physics_dt", "timing.control_dt")
        _divides(self.control_dt, self.record_dt, "timing.control_dt", "timing.record_dt")

    @property
    def substeps(self) -> int:
        """Physics steps per control tick."""
        return round(self.control_dt / self.physics_dt)

    @property
    def record_every(self) -> int:
        """Control ticks per recorded sample."""
        return round(self.record_dt / self.control_dt)


def _divides(small: float, big: float, small_name: str, big_name: str) -> None:
    ratio = big / small
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise ConfigError(
            f"{big_name} = {big:g} s must be an integer multiple of {small_name} = {small:g} s "
            f"(ratio {ratio:.6g})"
        )


@dataclass(frozen=True)
class AdaptationConfig:
    """Adaptation law of Θ̂ (eq. 3.24): ``gradient`` or ``none`` (Θ̂ fixed at theta_hat0)."""

    law: Literal["gradient", "none"] = "gradient"
    gamma: Gain = field(default=(0.03, 0.05, 0.1), metadata=meta("Γ, diagonal or matrix"))
    theta_hat0: Vector = (0.0, 0.0, 0.0)
    dead_zone: float = field(default=0.0, metadata=meta("‖s‖ below which Θ̂ is frozen [rad/s]", nonneg=True))
    theta_min: Vector = ()
    theta_max: Vector = ()


@dataclass(frozen=True)
class RobustConfig:
    """Robust term: ``none``, ``sign`` (−k sgn s, eq. 3.17) or ``saturation`` (−k sat(s/Φ))."""

    kind: Literal["none", "sign", "saturation"] = "none"
    k: Vector = (0.0, 0.0)
    phi: Vector = (0.05, 0.05)


@dataclass(frozen=True)
class CouplingConfig:
    """Cross-coupling of eqs. (4.2)–(4.5): ``none`` or ``cross`` with K_ε and β; optionally an
    anti-wind-up of the integral ∫ε of (4.2): ``leak`` (d/dt ∫ε = ε − σ ∫ε, σ = ``leak``) or
    ``clamp`` (each axis of ∫ε within ±``eps_int_max``), :mod:`visionsync.control.coupling`."""

    kind: Literal["none", "cross"] = "none"
    k_eps: Gain = (0.0, 0.0)
    beta: Gain = (0.0, 0.0)
    antiwindup: Literal["none", "leak", "clamp"] = "none"
    leak: float = field(default=0.0, metadata=meta("anti-wind-up leak σ [1/s]", nonneg=True))
    eps_int_max: float = field(default=0.0, metadata=meta("anti-wind-up clamp of ∫ε per axis [m s]",
                                                           nonneg=True))


@dataclass(frozen=True)
class ControllerConfig:
    """The composed controller, shared by every arm of the experiment."""

    space: Literal["joint", "task"] = "task"
    model: Literal["planar3", "planar5"] = "planar3"
    lam: Gain = field(default=(200.0, 200.0), metadata=meta("Λ [1/s]", toml="lambda"))
    k_d: Gain = (800.0, 800.0)
    singularity_margin: float = field(default=0.05, metadata=meta("min |sin q2|", positive=True))
    torque_limit: float = field(default=1.0e6, metadata=meta("divergence guard [N m]", positive=True))
    adaptation: AdaptationConfig = AdaptationConfig()
    robust: RobustConfig = RobustConfig()
    coupling: CouplingConfig = CouplingConfig()



@dataclass(frozen=True)
class LinkConfig:
    """The link between the two controllers: delay, jitter and losses of their messages.

    The delay is ``delay`` + a log-normal jitter of median ``jitter`` (shape ``jitter_sigma``);
    messages are lost independently with probability ``loss``, or in bursts when
    ``p_good_bad`` > 0 (Gilbert–Elliott: loss ``burst_loss`` in the bad state). ``missing``: what
    a controller assumes of its peer while no newer message has arrived (``hold`` the last one,
    or ``extrapolate`` it with its rate). Ideal when all are zero.
    """

    delay: float = field(default=0.0, metadata=meta("one-way delay [s]", nonneg=True))
    jitter: float = field(default=0.0, metadata=meta("median extra delay [s]", nonneg=True))
    jitter_sigma: float = field(default=0.5, metadata=meta("log-normal shape", positive=True))
    loss: float = field(default=0.0, metadata=meta("loss probability", probability=True))
    burst_loss: float = field(default=1.0, metadata=meta("loss in the bad state", probability=True))
    p_good_bad: float = field(default=0.0, metadata=meta("good -> bad per message", probability=True))
    p_bad_good: float = field(default=1.0, metadata=meta("bad -> good per message", probability=True))
    missing: Literal["hold", "extrapolate"] = "hold"

    def __post_init__(self) -> None:
        if self.p_good_bad > 0 and self.p_bad_good == 0:
            raise ConfigError(
                "link.p_bad_good must be > 0 when link.p_good_bad > 0 (the link would never recover)"
            )


@dataclass(frozen=True)
class TrajectoryConfig:
    """An arm's desired trajectory, in the controller's space and the arm's base frame.

    * ``sinusoid`` (eq. 3.25): ``amplitude`` sin(``omega`` t + ``phase``) + ``offset``, with
      ``amplitude`` and ``offset`` in degrees in joint space and in metres in task space,
      ``omega`` in rad/s and ``phase`` in rad.
    * ``cubic`` (eqs. 3.30–3.32): rest-to-rest from ``start`` to ``end`` in ``t_f`` s (degrees in
      joint space, metres in task space).
    * ``grasp`` (eqs. 5.1–5.3): follows the ``[object]`` path at offset ``grasp`` [m].
    """

    kind: Literal["sinusoid", "cubic", "grasp"] = "cubic"
    amplitude: Vector = ()
    offset: Vector = ()
    omega: float = math.pi
    phase: float = 0.0
    start: Vector = (0.594, 0.078)
    end: Vector = (0.246, 0.472)
    t_f: float = 10.0
    grasp: Vector = ()


@dataclass(frozen=True)
class ObjectConfig:
    """Path of a carried object's centre in the task frame O_0 (a cubic, eq. 5.1)."""

    start: Vector = (-0.05, 0.4)
    end: Vector = (0.2, 0.4)
    t_f: float = field(default=5.0, metadata=meta("[s]", positive=True))


@dataclass(frozen=True)
class ArmConfig:
    """One arm: its scene prefix, trajectory, elbow branch and initial state.

    The arm starts at rest on its trajectory's start (by inverse kinematics on the ``elbow``
    branch in task space), shifted by ``q0_offset_deg`` [deg], with rates ``q_dot0`` [rad/s].
    """

    name: str = "arm"
    trajectory: TrajectoryConfig = TrajectoryConfig()
    elbow: Literal["up", "down"] = "up"
    q0_offset_deg: Vector = (0.0, 0.0)
    q_dot0: Vector = (0.0, 0.0)
    #: Error of the hand-measured base pose (x [m], y [m], heading [deg], task frame): where the
    #: ``encoder`` and ``fused`` modes believe the base is when they place the arm's path.
    base_error: Vector = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class OccluderConfig:
    """A body that crosses a camera's view during the run (a mocap body moved on a path).

    It enters the line of sight between ``camera`` and the points ``blocks`` at ``start`` and
    hides them for ``duration`` seconds, travelling ``distance`` metres in front of the camera.

    Attributes:
        camera: the camera it blocks.
        start: when the points disappear [s].
        duration: how long they stay hidden [s].
        blocks: tracked points it hides (empty: every arm's end effector).
        distance: distance from the camera along the line of sight [m].
    """

    camera: str = "side"
    start: float = field(default=2.0, metadata=meta("[s]", nonneg=True))
    duration: float = field(default=0.5, metadata=meta("[s]", positive=True))
    blocks: tuple[str, ...] = ()
    distance: float = field(default=0.4, metadata=meta("[m]", positive=True))


