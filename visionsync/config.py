"""Experiment configuration: frozen dataclasses loaded from TOML and validated at once.

Loading rejects unknown keys (naming the valid ones), wrong types, non-positive gains and rates
that do not divide, each with a one-line :class:`~visionsync.errors.ConfigError` that names the
offending key by its dotted path. Checks that need the scene (named elements, reachability of the
trajectories) run when the experiment is set up, still before any simulation step.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import re
import sys
import types
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import numpy as np
import tomli_w

from visionsync.errors import ConfigError
from visionsync.gains import lyapunov_gain_check, mat2
from visionsync.inputs import (
    CAMERA_BLUR_PX,
    CAMERA_MULTISAMPLE,
    MAX_BLUR_PX,
    MAX_IMAGE_SIDE,
    MAX_MULTISAMPLE,
    MAX_POSES,
    MAX_SUBFRAMES,
    read_text,
)
from visionsync.schedule import Schedule, steps_of

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "TimingConfig",
    "AdaptationConfig",
    "RobustConfig",
    "CouplingConfig",
    "ControllerConfig",
    "FeedbackConfig",
    "IdealSensorConfig",
    "EncoderConfig",
    "SensorConfig",
    "JointSensorConfig",
    "SENSOR_KINDS",
    "feedback_of",
    "sensors_from_feedback",
    "replace_config",
    "upgrade_legacy",
    "legacy_sections",
    "LEGACY_SECTIONS",
    "EstimatorConfig",
    "LoopCameraConfig",
    "OccluderConfig",
    "FEEDBACK_KINDS",
    "CAMERA_FEEDBACK",
    "subframe_offsets",
    "TrajectoryConfig",
    "ObjectConfig",
    "ArmConfig",
    "LinkConfig",
    "ExperimentConfig",
    "load_config",
    "loads_config",
    "from_dict",
    "to_dict",
    "dumps_config",
    "anchor_paths",
    "unused_parts",
]

log = logging.getLogger(__name__)

T = TypeVar("T")
Vector = tuple[float, ...]
Gain = Union[tuple[float, ...], tuple[tuple[float, ...], ...]]  # noqa: UP007 - evaluated at runtime on 3.10


def _meta(doc: str, **kw: Any) -> dict[str, Any]:
    return {"doc": doc, **kw}


@dataclass(frozen=True)
class TimingConfig:
    """Rates: physics step, digital control period and recording period [s].

    ``control_dt`` must be an integer multiple of ``physics_dt``, and ``record_dt`` of
    ``control_dt``. ``hot_path`` chooses the loop (:mod:`visionsync.experiment.compiled`):
    ``python`` (the reference), ``compiled`` (the C loop, refused where it cannot run) or ``auto``
    (the C loop where it can run, else the Python loop; bit for bit the same arrays).
    """

    physics_dt: float = field(default=1e-4, metadata=_meta("physics step [s]", positive=True))
    control_dt: float = field(default=1e-4, metadata=_meta("control period [s]", positive=True))
    record_dt: float = field(default=1e-3, metadata=_meta("recording period [s]", positive=True))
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
    gamma: Gain = field(default=(0.03, 0.05, 0.1), metadata=_meta("Γ, diagonal or matrix"))
    theta_hat0: Vector = (0.0, 0.0, 0.0)
    dead_zone: float = field(default=0.0, metadata=_meta("‖s‖ below which Θ̂ is frozen [rad/s]", nonneg=True))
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
    leak: float = field(default=0.0, metadata=_meta("anti-wind-up leak σ [1/s]", nonneg=True))
    eps_int_max: float = field(default=0.0, metadata=_meta("anti-wind-up clamp of ∫ε per axis [m s]",
                                                           nonneg=True))


@dataclass(frozen=True)
class ControllerConfig:
    """The composed controller, shared by every arm of the experiment."""

    space: Literal["joint", "task"] = "task"
    model: Literal["planar3", "planar5"] = "planar3"
    lam: Gain = field(default=(200.0, 200.0), metadata=_meta("Λ [1/s]", toml="lambda"))
    k_d: Gain = (800.0, 800.0)
    singularity_margin: float = field(default=0.05, metadata=_meta("min |sin q2|", positive=True))
    torque_limit: float = field(default=1.0e6, metadata=_meta("divergence guard [N m]", positive=True))
    adaptation: AdaptationConfig = AdaptationConfig()
    robust: RobustConfig = RobustConfig()
    coupling: CouplingConfig = CouplingConfig()


#: Feedback modes: what each controller measures of its arm (a sensor list and ``base_bias``).
FEEDBACK_KINDS = ("ideal", "encoder", "vision", "vision_only", "fused")
#: Modes whose ``[[sensors]]`` hold cameras.
CAMERA_FEEDBACK = ("vision", "vision_only", "fused")


@dataclass(frozen=True)
class FeedbackConfig:
    """What each controller measures of its own arm: the feedback mode, as the loop reads the
    ``[[sensors]]`` list (:attr:`ExperimentConfig.feedback`), and the table of the old ``[feedback]``
    section, which still loads (translated into ``[[sensors]]``, :func:`sensors_from_feedback`).

    * ``ideal`` — the true joint state (the reference);
    * ``encoder`` — quantized joint angles with a filtered difference for the rates; positions
      in the task frame come from the hand-measured base poses (``arms[].base_error``);
    * ``vision`` — the cameras give the end effectors' world positions (tracking and
      synchronization errors), the encoders the joint angles the model needs;
    * ``vision_only`` — the joint angles too come from the elbow and end-effector markers;
    * ``fused`` — encoder kinematics every tick (fast, biased by the hand-measured base pose)
      and the cameras (slow, late, unbiased) in one filter that also estimates the bias.

    In ``[[sensors]]``: ``ideal`` and ``encoder`` are that joint sensor alone, ``vision`` and
    ``fused`` an encoder and the cameras (``fused`` with ``estimator.base_bias``: the same sensors,
    another estimate), ``vision_only`` the cameras alone.

    The joint sensor of each arm (encoders, or the ideal one) samples every ``period`` s (0: the
    control period) from ``phase``; its measurements reach the estimator ``latency`` s later.
    """

    kind: Literal["ideal", "encoder", "vision", "vision_only", "fused"] = "ideal"
    counts_per_rev: int = field(default=1 << 19, metadata=_meta("encoder counts", positive=True))
    velocity_cutoff_hz: float = field(default=200.0, metadata=_meta("rate filter [Hz]", positive=True))
    period: float = field(default=0.0, metadata=_meta("sampling period [s]; 0: control period", nonneg=True))
    phase: float = field(default=0.0, metadata=_meta("time of the first sample [s]", nonneg=True))
    latency: float = field(default=0.0, metadata=_meta("capture to arrival [s]", nonneg=True))


#: Kinds of ``[[sensors]]`` entry.
SENSOR_KINDS = ("encoder", "ideal", "camera")


@dataclass(frozen=True)
class IdealSensorConfig:
    """``[[sensors]]`` kind ``ideal``: the true joint state of each arm (the reference).

    It samples every ``period`` s (0: the control period) from ``phase``; its measurements reach
    the estimator ``latency`` s later.
    """

    kind: Literal["ideal"] = "ideal"
    name: str = "ideal"
    period: float = field(default=0.0, metadata=_meta("sampling period [s]; 0: control period", nonneg=True))
    phase: float = field(default=0.0, metadata=_meta("time of the first sample [s]", nonneg=True))
    latency: float = field(default=0.0, metadata=_meta("capture to arrival [s]", nonneg=True))

    @property
    def key(self) -> str:
        """Its name on the run's schedule (and in the messages about its timing)."""
        return f"sensors[{self.name}]"


@dataclass(frozen=True)
class EncoderConfig:
    """``[[sensors]]`` kind ``encoder``: each arm's joint angles quantized to ``counts_per_rev``
    counts, the rates a filtered difference (first-order low-pass of ``velocity_cutoff_hz``).
    Positions in the task frame come from the hand-measured base poses (``arms[].base_error``).

    Timing as :class:`IdealSensorConfig`'s.
    """

    kind: Literal["encoder"] = "encoder"
    name: str = "encoder"
    period: float = field(default=0.0, metadata=_meta("sampling period [s]; 0: control period", nonneg=True))
    phase: float = field(default=0.0, metadata=_meta("time of the first sample [s]", nonneg=True))
    latency: float = field(default=0.0, metadata=_meta("capture to arrival [s]", nonneg=True))
    counts_per_rev: int = field(default=1 << 19, metadata=_meta("encoder counts", positive=True))
    velocity_cutoff_hz: float = field(default=200.0, metadata=_meta("rate filter [Hz]", positive=True))

    @property
    def key(self) -> str:
        """Its name on the run's schedule (and in the messages about its timing)."""
        return f"sensors[{self.name}]"


#: The chi-square probability of a camera estimator's gate by default.
DEFAULT_GATE = 0.9999


@dataclass(frozen=True)
class EstimatorConfig:
    """How each arm's controller turns delivered measurements into its state.

    * ``passthrough`` — the newest joint measurement as it is (hold last when one is missing);
      joint feedback only;
    * ``kalman`` — a Kalman filter per tracked camera point (``model`` ``cv``: constant
      velocity, ``ca``: constant acceleration; white-noise spectral density ``q`` [m²/s³ or
      m²/s⁵]), predicted to the control time (latency compensation), late measurements
      re-filtered from a ``window`` [s] of history, outliers gated at the chi-square
      probability ``gate``; a point that coasts longer than ``max_coast`` [s] is lost and
      ``fallback`` acts (``encoder``: joint kinematics; ``hold``: last estimate; ``stop``: the run
      stops with its cause);
    * ``finite_difference`` — the baseline: newest camera point, its rate by a backward
      difference through a first-order low-pass of ``cutoff_hz``;
    * ``dynamics`` — one extended Kalman filter per arm of [q, q̇, d] (and, for ``fused``, the
      camera's bias from the hand-measured base) whose process model is the arm's nominal
      rigid-body dynamics driven by the torque the controller applied, d a joint-torque
      disturbance (random walk of spectral density ``q_torque`` [N² m²/s], prior 1-σ
      ``torque_sigma0`` [N m]); the nominal model is the scene's arm table with every inertial
      parameter off by ``model_error`` (0.1: 10 % heavy) and the plane's gravity when
      ``gravity``. The camera points (end effector; elbow too for ``vision_only``) and the
      encoders' angles (at most one every ``encoder_period`` s) are folded in at their capture
      times, late frames by re-filtering the ticks of the last ``window`` s with their stored
      torques (``sigma``, ``max_coast``, ``fallback`` as for ``kalman``; every frame is folded
      in: ``gate`` is the point filters', since a model error shows as innovations a gate would
      refuse until the arm is lost).

    ``R``: the camera points' measurement noise, R = σ² I per point: ``"measured"`` (each point's
    expected error at its pose and the camera's pixel noise, from the camera's measured error
    model, ``calibration/<scene>_<camera>.error.json``, which must hold the camera's setup),
    ``"pipeline"`` (each measurement's expected error from the pipeline's formula), ``"auto"``
    (measured where the camera has a model for its setup, else the pipeline's) or a number, σ
    [m] for every point.

    ``robust``: what the filter does with a measurement whose normalized innovation squared
    exceeds the chi-square quantile ``gate`` (1: none): ``"reject"`` it (the point coasts),
    ``"huber"`` weight it down (its innovation and covariance reduction scaled by
    sqrt(threshold / NIS): an outlier moves the estimate as one at the threshold would), or
    ``"none"``; ``dynamics`` also ``"mixture"``: a point weighted by the probability that its
    error is not from the tail the camera's measured error model gives for its pixel noise (no
    tail, as at 0 grey levels: no weight; without a model: as ``huber``); ``"auto"``: ``reject`` for
    ``kalman``, ``mixture`` for ``dynamics`` (a model error shows as innovations beyond a gate:
    refusing those frames lets the prediction drift until the arm is lost, while the tail's weight
    acts only where the camera has a tail), ``none`` where there is no innovation
    (``passthrough``, ``finite_difference``, which refuse any other).

    ``base_survey``: how many known joint configurations of each arm the cameras measure the
    bases from at start-up (a 3 x 3 grid about the start-up pose for 9; 1: the start-up pose
    alone): the base pose is the weighted least-squares fit of every base, elbow and end-effector
    marker seen, with its covariance (``vision``, ``vision_only``).

    ``compensate_latency``: the estimators know each camera frame's capture time, and filter it
    there (``kalman``: re-filtered at its capture time and predicted to the control time;
    ``velocity = "encoder"`` and ``fused``: carried to the control time by the encoders). With
    ``false`` a frame is stamped when it arrives, as by a receiver that cannot know the capture
    time: the camera's latency goes uncompensated.
    """

    kind: Literal["passthrough", "kalman", "finite_difference", "dynamics"] = "passthrough"
    model: Literal["cv", "ca"] = "cv"
    q: float = field(default=1.0, metadata=_meta("white-noise spectral density", positive=True))
    R: Union[Literal["auto", "measured", "pipeline"], float] = "auto"  # noqa: UP007 - evaluated at runtime
    window: float = field(default=0.5, metadata=_meta("history for late measurements [s]", positive=True))
    max_coast: float = field(default=0.25, metadata=_meta("coasting before lost [s]", positive=True))
    gate: float = field(
        default=DEFAULT_GATE,
        metadata=_meta("chi-square gate probability; 1: none", probability=True, positive=True),
    )
    robust: Literal["auto", "reject", "huber", "mixture", "none"] = "auto"
    #: ``dynamics`` with R measured: the part of each camera point's error that is correlated
    #: between frames (by the marker's image motion) is a state of the filter, a Gauss-Markov
    #: process of the measured correlation length; false: every frame's error taken as white.
    error_states: bool = True
    base_survey: int = field(default=9, metadata=_meta("start-up configurations per arm for the bases",
                                                       positive=True))
    fallback: Literal["encoder", "hold", "stop"] = "encoder"
    cutoff_hz: float = field(default=5.0, metadata=_meta("baseline low-pass [Hz]", positive=True))
    q_bias: float = field(default=1e-10, metadata=_meta("fused: bias random walk [m²/s]", positive=True))
    #: ``vision``: where the end effector's velocity comes from: ``filter`` (the camera point's
    #: filter) or ``encoder`` (J(q) q̇: the camera gives the position, the encoders its rate).
    velocity: Literal["filter", "encoder"] = "filter"
    compensate_latency: bool = True
    q_torque: float = field(default=0.03, metadata=_meta("dynamics: disturbance random walk [N² m²/s]",
                                                        positive=True))
    torque_sigma0: float = field(default=0.2, metadata=_meta("dynamics: prior 1-σ of d [N m]", positive=True))
    encoder_period: float = field(default=0.01, metadata=_meta("dynamics: least time between encoder "
                                                                "readings folded in [s]", nonneg=True))
    model_error: float = field(default=0.0, metadata=_meta("dynamics: relative error of every inertial "
                                                           "parameter (0.1: 10 % heavy)"))
    gravity: bool = True
    #: Camera modes: the encoders' kinematics placed on the hand-measured base pose every tick and
    #: the cameras, in one filter that also estimates the bias between the two (the ``fused`` mode);
    #: false: the cameras give the end effector, the bases are measured by the cameras at start-up
    #: (``vision``). A choice of estimation, not of sensors: both read an encoder and a camera.
    base_bias: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.R, str) and not (math.isfinite(self.R) and self.R > 0):
            raise ConfigError(f"estimator.R must be 'auto', 'measured', 'pipeline' or a camera 1-σ > 0 [m], "
                              f"got {self.R!r}")
        if self.base_survey not in BASE_SURVEYS:
            raise ConfigError(f"estimator.base_survey must be one of {', '.join(map(str, BASE_SURVEYS))} "
                              f"(configurations per arm at start-up), got {self.base_survey!r}")

    @property
    def outliers(self) -> str:
        """What ``robust`` resolves to for this estimator kind (see the class)."""
        if self.robust != "auto":
            return self.robust
        return {"kalman": "reject", "dynamics": "mixture"}.get(self.kind, "none")

    @property
    def constant_sigma(self) -> float | None:
        """σ [m] of every camera point when ``R`` is a number, else None (each measurement's own)."""
        return None if isinstance(self.R, str) else float(self.R)


#: The start-up surveys of the bases: configurations per arm (a grid about the start-up pose).
BASE_SURVEYS = (1, 4, 9, 16, 25, 36, 49, 64, 81)


@dataclass(frozen=True)
class LinkConfig:
    """The link between the two controllers: delay, jitter and losses of their messages.

    The delay is ``delay`` + a log-normal jitter of median ``jitter`` (shape ``jitter_sigma``);
    messages are lost independently with probability ``loss``, or in bursts when
    ``p_good_bad`` > 0 (Gilbert–Elliott: loss ``burst_loss`` in the bad state). ``missing``: what
    a controller assumes of its peer while no newer message has arrived (``hold`` the last one,
    or ``extrapolate`` it with its rate). Ideal when all are zero.
    """

    delay: float = field(default=0.0, metadata=_meta("one-way delay [s]", nonneg=True))
    jitter: float = field(default=0.0, metadata=_meta("median extra delay [s]", nonneg=True))
    jitter_sigma: float = field(default=0.5, metadata=_meta("log-normal shape", positive=True))
    loss: float = field(default=0.0, metadata=_meta("loss probability", probability=True))
    burst_loss: float = field(default=1.0, metadata=_meta("loss in the bad state", probability=True))
    p_good_bad: float = field(default=0.0, metadata=_meta("good -> bad per message", probability=True))
    p_bad_good: float = field(default=1.0, metadata=_meta("bad -> good per message", probability=True))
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
    t_f: float = field(default=5.0, metadata=_meta("[s]", positive=True))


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
    start: float = field(default=2.0, metadata=_meta("[s]", nonneg=True))
    duration: float = field(default=0.5, metadata=_meta("[s]", positive=True))
    blocks: tuple[str, ...] = ()
    distance: float = field(default=0.4, metadata=_meta("[m]", positive=True))


# ------------------------------------------------------------------ cameras
#: Where a camera model may come from (besides the path of a calibration file).
CAMERA_MODEL_SOURCES = ("auto", "truth", "pinhole", "calibration")




@dataclass(frozen=True)
class CameraConfig:
    """One scene camera as the vision pipeline renders and models it.

    The lens distortion travels with the camera: every frame of the camera is rendered through
    it (``DistortingRenderer``), and the ground-truth model carries the same coefficients.

    Attributes:
        name: camera name in the scene.
        width: image width [px].
        height: image height [px].
        shadows: render shadows (slow on a CPU).
        distortion: OpenCV lens distortion (k1, k2, p1, p2, k3) of the rendered frames, shape (5,),
            dimensionless; zeros for MuJoCo's ideal pinhole.
        model: where the pipeline's camera model comes from: ``"truth"`` (MuJoCo's camera with
            ``distortion``), ``"pinhole"`` (the same without the lens: an uncalibrated camera that
            ignores its distortion), ``"calibration"`` (``calibration/<scene>_<camera>.yaml``, which
            must exist), ``"auto"`` (that file when present, else truth) or the path of a
            calibration file.
        multisample: samples per pixel of the offscreen buffer (MuJoCo's ``offsamples``; 0: none).
            A machine-vision sensor has optics, not multisampling: 4 samples cost 2-4x the render
            and left the detector's error as it was (docs/camera_loop.md, "Rendering").
        blur: 1-sigma of the lens's Gaussian point-spread function [px] (0: none), applied to
            the frame as rendered (after the lens distortion, before pixel noise).
    """

    name: str = field(default="overhead", metadata=_meta("camera name in the scene", required=True))
    width: int = field(default=640, metadata=_meta("image width [px]", positive=True,
                                                   maximum=MAX_IMAGE_SIDE))
    height: int = field(default=480, metadata=_meta("image height [px]", positive=True,
                                                    maximum=MAX_IMAGE_SIDE))
    shadows: bool = False
    distortion: Vector = (0.0, 0.0, 0.0, 0.0, 0.0)
    model: str = "auto"
    multisample: int = field(default=CAMERA_MULTISAMPLE, metadata=_meta("offscreen samples per pixel",
                                                                         nonneg=True))
    blur: float = field(default=CAMERA_BLUR_PX, metadata=_meta("lens PSF 1-σ [px]", nonneg=True))

    @property
    def where(self) -> str:
        """How the messages name it."""
        return f"cameras[{self.name}]"

    def __post_init__(self) -> None:
        where = self.where
        if not self.name:
            raise ConfigError("cameras: a camera needs a name")
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"{where}: width and height must be > 0, got {self.width}x{self.height}")
        if len(self.distortion) != 5:
            raise ConfigError(
                f"{where}.distortion must have 5 entries k1, k2, p1, p2, k3; got {len(self.distortion)}"
            )
        if not all(math.isfinite(v) for v in self.distortion):
            raise ConfigError(f"{where}.distortion must be finite, got {list(self.distortion)}")
        if not self.model:
            raise ConfigError(
                f"{where}.model must be one of {', '.join(CAMERA_MODEL_SOURCES)} or a calibration "
                "file path; got an empty string"
            )
        if self.multisample > MAX_MULTISAMPLE:
            raise ConfigError(f"{where}.multisample must be 0..{MAX_MULTISAMPLE} samples per pixel, "
                              f"got {self.multisample}")
        if not self.blur <= MAX_BLUR_PX:
            raise ConfigError(f"{where}.blur must be a PSF 1-σ of 0..{MAX_BLUR_PX:g} px, got {self.blur!r}")

    @property
    def distorted(self) -> bool:
        """Whether the frames are rendered through a non-ideal lens."""
        return any(v != 0.0 for v in self.distortion)


@dataclass(frozen=True)
class LoopCameraConfig(CameraConfig):
    """A camera in the control loop (``[[cameras]]`` of an experiment): a scene camera rendered
    at its own rate, its measurements late by its processing latency.

    Attributes (besides :class:`CameraConfig`'s):
        rate: frame rate [Hz]; 1/rate must be a whole number of physics steps.
        phase: time of the first frame [s].
        latency: capture to arrival at the controllers [s] (processing + transport), fixed part.
        jitter: median of an extra log-normal latency [s] (0: none).
        frame_loss: probability that a frame is lost on the way.
        pixel_noise: Gaussian noise added to every pixel, σ in grey levels (0–255 scale).
        exposure: exposure time [s]; > 0 averages ``subframes`` renders over it (motion blur).
        subframes: renders averaged over an exposure (>= 2 when ``exposure`` > 0).
        sensing: ``"rendered"`` (offscreen render, pixel noise, ArUco pipeline) or ``"fast"``
            (no rendering: marker corners projected through the camera model with a detector
            noise and bias fitted on rendered frames, dropout, occlusion by the occluder plate;
            :class:`~visionsync.sensors.fast_camera.FastCameraSensor`). Exposure blur is not
            modelled in ``"fast"``.
    """

    model: str = "truth"
    rate: float = field(default=60.0, metadata=_meta("frame rate [Hz]", positive=True))
    phase: float = field(default=0.0, metadata=_meta("first frame [s]", nonneg=True))
    latency: float = field(default=1.0 / 60.0, metadata=_meta("capture to arrival [s]", nonneg=True))
    jitter: float = field(default=0.0, metadata=_meta("median extra latency [s]", nonneg=True))
    frame_loss: float = field(default=0.0, metadata=_meta("frame loss probability", probability=True))
    pixel_noise: float = field(default=0.0, metadata=_meta("σ [grey levels]", nonneg=True))
    exposure: float = field(default=0.0, metadata=_meta("exposure [s]", nonneg=True))
    subframes: int = field(default=4, metadata=_meta("renders per exposure", positive=True,
                                                     maximum=MAX_SUBFRAMES))
    sensing: Literal["rendered", "fast"] = "rendered"
    kind: Literal["camera"] = "camera"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.exposure > 0 and self.subframes < 2:
            raise ConfigError(
                f"{self.key}.subframes must be >= 2 with an exposure, got {self.subframes}"
            )
        if self.exposure >= 1.0 / self.rate:
            raise ConfigError(
                f"{self.key}.exposure = {self.exposure:g} s must be shorter than the frame "
                f"period {1.0 / self.rate:g} s"
            )

    @property
    def period(self) -> float:
        """Frame period [s]."""
        return 1.0 / self.rate

    @property
    def key(self) -> str:
        """Its name on the run's schedule (and in the messages about its timing)."""
        return f"sensors[{self.name}]"

    @property
    def where(self) -> str:
        """How the messages name it."""
        return self.key

    def subframe_key(self, k: int) -> str:
        """The schedule's name of the ``k``-th sub-frame tick of an exposure."""
        return f"{self.key}#{k}"


#: One ``[[sensors]]`` entry, its class chosen by its ``kind``.
SensorConfig = Union[IdealSensorConfig, EncoderConfig, LoopCameraConfig]  # noqa: UP007 - evaluated at runtime on 3.10
JointSensorConfig = Union[IdealSensorConfig, EncoderConfig]  # noqa: UP007


@dataclass(frozen=True)
class ExperimentConfig:
    """A whole experiment (one run of ``visionsync run``)."""

    name: str = "experiment"
    description: str = ""
    scene: str = field(default="single_arm", metadata=_meta("scene name or MJCF path", required=True))
    duration: float = field(default=10.0, metadata=_meta("[s]", positive=True))
    #: Seed of the run: every stochastic part (pixel noise, jitter, losses of the link and of the
    #: camera frames) draws its own stream from it (:func:`visionsync.delay.component_rng`).
    seed: int = field(default=0, metadata=_meta("seed of the run, >= 0 (as --seed)", nonneg=True))
    timing: TimingConfig = TimingConfig()
    controller: ControllerConfig = ControllerConfig()
    #: What the controllers measure: at most one joint sensor (``encoder`` or ``ideal``) and any
    #: number of cameras; what they make of it is the ``[estimator]``'s.
    sensors: tuple[SensorConfig, ...] = field(default=(IdealSensorConfig(),), metadata=_meta("[[sensors]]"))
    estimator: EstimatorConfig = EstimatorConfig()
    occluder: OccluderConfig | None = None
    link: LinkConfig = LinkConfig()
    object: ObjectConfig | None = None
    arms: tuple[ArmConfig, ...] = field(default=(ArmConfig(),), metadata=_meta("[[arms]]", required=True))

    def __post_init__(self) -> None:
        _validate_experiment(self)

    @property
    def joint_sensor(self) -> IdealSensorConfig | EncoderConfig | None:
        """The joint sensor of the list (each arm's encoders, or the ideal one), None without."""
        return next((s for s in self.sensors if not isinstance(s, LoopCameraConfig)), None)

    @property
    def cameras(self) -> tuple[LoopCameraConfig, ...]:
        """The cameras of the list, in its order."""
        return tuple(s for s in self.sensors if isinstance(s, LoopCameraConfig))

    @property
    def has_cameras(self) -> bool:
        """Whether a camera closes the loop (a camera mode: vision, vision_only or fused)."""
        return any(isinstance(s, LoopCameraConfig) for s in self.sensors)

    @property
    def has_encoders(self) -> bool:
        """Whether each arm's encoders are read (encoder, vision, fused)."""
        return any(isinstance(s, EncoderConfig) for s in self.sensors)

    @property
    def feedback(self) -> FeedbackConfig:
        """The feedback mode the sensor list and ``estimator.base_bias`` make, with the joint
        sensor's options (:class:`FeedbackConfig`; defaults where the list has none)."""
        return feedback_of(self.sensors, self.estimator.base_bias)


# ------------------------------------------------------------------ semantic validation
def _validate_experiment(cfg: ExperimentConfig) -> None:
    c = cfg.controller
    _check_fields(cfg)
    if not cfg.arms:
        raise ConfigError("arms: at least one arm is needed")
    names = [a.name for a in cfg.arms]
    if len(set(names)) != len(names):
        raise ConfigError(f"arms: names must be unique, got {names}")
    mat2(c.lam, "controller.lambda")
    mat2(c.k_d, "controller.k_d")
    n_params = 3 if c.model == "planar3" else 5
    ad = c.adaptation
    if len(ad.theta_hat0) != n_params:
        raise ConfigError(
            f"controller.adaptation.theta_hat0 must have {n_params} entries for model "
            f"{c.model!r}, got {len(ad.theta_hat0)}"
        )
    if ad.law == "gradient":
        _check_spd(ad.gamma, n_params, "controller.adaptation.gamma")
    for key in ("theta_min", "theta_max"):
        v = getattr(ad, key)
        if v and len(v) != n_params:
            raise ConfigError(f"controller.adaptation.{key} must be empty or have {n_params} entries")
    r = c.robust
    if len(r.k) != 2 or any(k < 0 for k in r.k):
        raise ConfigError(f"controller.robust.k must be 2 numbers >= 0, got {list(r.k)}")
    if len(r.phi) != 2 or any(not p > 0 for p in r.phi):
        raise ConfigError(f"controller.robust.phi must be 2 numbers > 0, got {list(r.phi)}")
    cp = c.coupling
    if cp.kind == "cross":
        if len(cfg.arms) != 2:
            raise ConfigError(f"controller.coupling 'cross' needs exactly 2 arms, got {len(cfg.arms)}")
        why = lyapunov_gain_check(
            mat2(c.lam, "controller.lambda"),
            mat2(cp.k_eps, "controller.coupling.k_eps", allow_zero=True),
            mat2(cp.beta, "controller.coupling.beta", allow_zero=True),
        )
        if why:
            raise ConfigError(f"controller.coupling: {why}")
    if cp.antiwindup == "leak" and not cp.leak > 0:
        raise ConfigError(f"controller.coupling.leak must be > 0 with antiwindup = 'leak', got {cp.leak:g}")
    if cp.antiwindup == "clamp" and not cp.eps_int_max > 0:
        raise ConfigError("controller.coupling.eps_int_max must be > 0 with antiwindup = 'clamp', got "
                          f"{cp.eps_int_max:g}")
    for arm in cfg.arms:
        _validate_arm(arm, cfg)
    # Each stream against the run first: a rate, latency or jitter far beyond the run is named as
    # that, not as what it would take of a part that depends on it (the dynamics filter's window).
    _validate_streams(cfg)
    _validate_feedback(cfg)
    schedule(cfg)


def _validate_streams(cfg: ExperimentConfig) -> None:
    """Every stream delivers something before the run ends: its first item (sent at its phase, 0
    for the link) arrives after its fixed delay and the median of its jitter. A stream that would
    deliver nothing is refused, naming each part of the sum that is not zero."""
    link = cfg.link
    streams: list[tuple[str, list[tuple[str, float]]]] = []
    for s in cfg.sensors:
        _sampled_within_the_run(s, cfg.duration)
        parts = [("phase", s.phase), ("latency", s.latency)]
        if isinstance(s, LoopCameraConfig):
            parts.append(("jitter", s.jitter))
        streams.append((s.key, parts))
    streams.append(("link", [("delay", link.delay), ("jitter", link.jitter)]))
    for where, parts in streams:
        total = sum(v for _, v in parts)
        if total < cfg.duration:
            continue
        named = [(k, v) for k, v in parts if v > 0]
        if len(named) == 1:
            (k, v), = named
            raise ConfigError(f"{where}.{k} = {v:g} s is not shorter than the run ({cfg.duration:g} s)")
        raise ConfigError(
            f"{where}.{' + '.join(k for k, _ in named)} = {' + '.join(f'{v:g}' for _, v in named)} = "
            f"{total:g} s is not shorter than the run ({cfg.duration:g} s): it would deliver nothing"
        )


def _sampled_within_the_run(s: SensorConfig, duration: float) -> None:
    """A sensor samples more than once in the run: its period (a camera's 1 / rate) is shorter."""
    if isinstance(s, LoopCameraConfig):
        if s.period >= duration:
            raise ConfigError(f"{s.key}.rate = {s.rate:g} Hz gives a frame every {s.period:g} s, not "
                              f"shorter than the run ({duration:g} s): the camera would see one frame "
                              "at most; raise the rate")
    elif s.period >= duration:
        raise ConfigError(f"{s.key}.period = {s.period:g} s is not shorter than the run ({duration:g} s): "
                          "the sensor would sample once at most; shorten the period (0: the control period)")


def unused_parts(cfg: ExperimentConfig) -> list[str]:
    """Parts of a valid config that the run will not use, each a sentence naming it and why: an
    ``[occluder]`` (it hides points from cameras) when no camera is in ``[[sensors]]``."""
    if cfg.has_cameras or cfg.occluder is None:
        return []
    return [f"[occluder] moves, but hides nothing any controller measures: [[sensors]] "
            f"{', '.join(repr(s.name) for s in cfg.sensors)} has no camera"]


def schedule(cfg: ExperimentConfig, sensors_of: Sequence[SensorConfig] | None = None) -> Schedule:
    """The run's :class:`~visionsync.schedule.Schedule` (every rate checked on the physics grid),
    one entry per ``[[sensors]]`` entry under its :attr:`~LoopCameraConfig.key`
    (``sensors[NAME]``), and one per sub-frame of a camera's exposure
    (:meth:`LoopCameraConfig.subframe_key`, ``sensors[NAME]#k``); ``sensors_of`` in place of
    ``cfg.sensors`` (e.g. a camera that only watches a run)."""
    t = cfg.timing
    sensors: dict[str, tuple[float, float]] = {}
    for s in (cfg.sensors if sensors_of is None else sensors_of):
        if isinstance(s, LoopCameraConfig):
            sensors[s.key] = (s.period, s.phase)
            for k, offset in enumerate(subframe_offsets(s)):
                sensors[s.subframe_key(k)] = (s.period, s.phase + s.period - offset)
        else:
            sensors[s.key] = (s.period or t.control_dt, s.phase)
    return Schedule.build(t.physics_dt, t.control_dt, sensors)


def subframe_offsets(cam: LoopCameraConfig) -> list[float]:
    """How long before each frame's capture its earlier sub-frames are rendered [s] (exposure
    split evenly; the last sub-frame is the frame's own tick)."""
    if cam.exposure <= 0:
        return []
    n = cam.subframes
    return [cam.exposure * (n - 1 - k) / (n - 1) for k in range(n - 1)]


# ------------------------------------------------------------------ the sensor list
def feedback_of(sensors: tuple[SensorConfig, ...], base_bias: bool = False) -> FeedbackConfig:
    """The feedback mode a (valid) sensor list makes, with its joint sensor's options.

    ``ideal`` or ``encoder`` alone: that joint feedback; cameras alone: ``vision_only``; an encoder
    and cameras: ``vision``, or ``fused`` with ``estimator.base_bias``.
    """
    joint = next((s for s in sensors if not isinstance(s, LoopCameraConfig)), None)
    cameras = any(isinstance(s, LoopCameraConfig) for s in sensors)
    if joint is None:
        return FeedbackConfig(kind="vision_only")
    if isinstance(joint, IdealSensorConfig):
        return FeedbackConfig(kind="ideal", period=joint.period, phase=joint.phase, latency=joint.latency)
    kind: Literal["encoder", "vision", "fused"] = (
        ("fused" if base_bias else "vision") if cameras else "encoder")
    return FeedbackConfig(kind=kind, counts_per_rev=joint.counts_per_rev,
                          velocity_cutoff_hz=joint.velocity_cutoff_hz, period=joint.period,
                          phase=joint.phase, latency=joint.latency)


def sensors_from_feedback(fb: FeedbackConfig, cameras: tuple[LoopCameraConfig, ...] = ()
                          ) -> tuple[tuple[SensorConfig, ...], bool]:
    """The ``[[sensors]]`` list and ``estimator.base_bias`` of a feedback mode and its cameras (the
    translation of the old ``[feedback]`` and ``[[cameras]]`` sections; :func:`feedback_of`'s
    inverse). A joint mode drops the cameras: it never measured them.

    Raises:
        ConfigError: a camera mode without cameras.
    """
    joint: list[SensorConfig] = []
    if fb.kind == "ideal":
        joint = [IdealSensorConfig(period=fb.period, phase=fb.phase, latency=fb.latency)]
    elif fb.kind != "vision_only":
        joint = [EncoderConfig(counts_per_rev=fb.counts_per_rev, velocity_cutoff_hz=fb.velocity_cutoff_hz,
                               period=fb.period, phase=fb.phase, latency=fb.latency)]
    if fb.kind not in CAMERA_FEEDBACK:
        return tuple(joint), False
    if not cameras:
        raise ConfigError(f"feedback {fb.kind!r} needs at least one [[cameras]] table")
    return (*joint, *cameras), fb.kind == "fused"


def replace_config(cfg: ExperimentConfig, *, feedback: FeedbackConfig | None = None,
                   cameras: tuple[LoopCameraConfig, ...] | None = None, **changes: Any) -> ExperimentConfig:
    """``dataclasses.replace`` that also takes the feedback mode and the cameras: ``feedback``
    (a :class:`FeedbackConfig`) and ``cameras`` become the ``[[sensors]]`` list and
    ``estimator.base_bias`` (:func:`sensors_from_feedback`); the rest is replaced as it is."""
    if feedback is not None or cameras is not None:
        fb = cfg.feedback if feedback is None else feedback
        sensors, bias = sensors_from_feedback(fb, cfg.cameras if cameras is None else tuple(cameras))
        estimator = changes.pop("estimator", cfg.estimator)
        changes.update(sensors=sensors, estimator=dataclasses.replace(estimator, base_bias=bias))
    return dataclasses.replace(cfg, **changes)


#: The old sensor sections, translated when a config is read.
LEGACY_SECTIONS = ("feedback", "cameras")


@functools.cache
def _warn_legacy(source: str, sections: tuple[str, ...], dropped: str) -> None:
    log.warning("%s: %s %s the old form, read as [[sensors]] (the feedback mode's joint sensor and its "
                "cameras; 'fused' is estimator.base_bias = true)%s; `visionsync presets show` prints the new "
                "form", source, " and ".join(f"[[{k}]]" if k == "cameras" else f"[{k}]" for k in sections),
                "is" if len(sections) == 1 else "are", dropped)


@functools.cache
def _warn_sigma(source: str, sigma: float, R: Any) -> None:
    log.warning("%s: estimator.sigma = %g is the old form, read as estimator.R = %r (the camera's "
                "measurement noise: 'auto', 'measured', 'pipeline' or a 1-σ [m])", source, sigma, R)


def _upgrade_sigma(data: dict[str, Any], source: str | None) -> dict[str, Any]:
    """``estimator.sigma`` (old): a number > 0 is ``estimator.R``, 0 (each measurement's own expected
    error) is ``R = "pipeline"``, what it meant."""
    est = data.get("estimator")
    if not isinstance(est, dict) or "sigma" not in est:
        return data
    sigma = est["sigma"]
    if "R" in est:
        raise ConfigError("estimator.sigma (old) and estimator.R (new) in one config; keep estimator.R")
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not (
            math.isfinite(sigma) and sigma >= 0):
        raise ConfigError(f"estimator.sigma must be a number >= 0 [m] (0: each measurement's own), "
                          f"got {sigma!r}")
    R: Any = float(sigma) if sigma > 0 else "pipeline"
    if source is not None:
        _warn_sigma(source, float(sigma), R)
    return {**data, "estimator": {**{k: v for k, v in est.items() if k != "sigma"}, "R": R}}


def upgrade_legacy(data: dict[str, Any], source: str | None = None) -> dict[str, Any]:
    """A config mapping with its old ``[feedback]`` and ``[[cameras]]`` sections translated into
    ``[[sensors]]`` and ``estimator.base_bias`` (the same run bit for bit); the mapping itself when
    it has neither. ``source`` names the file in the one deprecation line logged per file (None:
    nothing logged, the mapping comes from code, e.g. a sweep's dotted keys).

    Raises:
        ConfigError: old and new sensor sections together; an old section that does not validate.
    """
    data = _upgrade_sigma(data, source)
    old = [k for k in LEGACY_SECTIONS if k in data]
    if not old:
        return data
    estimator = data.get("estimator")
    if "sensors" in data:
        raise ConfigError(
            f"{' and '.join(f'[[{k}]]' if k == 'cameras' else f'[{k}]' for k in old)} (old) and [[sensors]] "
            "(new) in one config: the old "
            "sections are read as [[sensors]]; keep the [[sensors]] list only")
    cams = data.get("cameras", [])
    cameras = _convert(tuple[LoopCameraConfig, ...], cams, "cameras")
    fb = from_dict(FeedbackConfig, data.get("feedback", {}), "feedback")
    sensors, bias = sensors_from_feedback(fb, cameras)
    given = estimator.get("base_bias") if isinstance(estimator, dict) else None
    if given is not None and given is not bias:
        raise ConfigError(
            f"estimator.base_bias = {str(given).lower()} (new) contradicts [feedback] kind {fb.kind!r} "
            "(old): 'fused' is base_bias = true, the other modes false; keep the [[sensors]] form only")
    if source is not None:
        unread = [c.name for c in cameras if fb.kind not in CAMERA_FEEDBACK]
        dropped = (f"; [[cameras]] {', '.join(map(repr, unread))} left out: feedback {fb.kind!r} never "
                   "measured them" if unread else "")
        _warn_legacy(source, tuple(old), dropped)
    out = {k: v for k, v in data.items() if k not in LEGACY_SECTIONS}
    out["sensors"] = [to_dict(s) for s in sensors]
    if bias:
        out["estimator"] = {**(estimator if isinstance(estimator, dict) else {}), "base_bias": True}
    return out


def legacy_sections(data: dict[str, Any]) -> dict[str, Any]:
    """The old ``feedback`` and ``cameras`` sections of a config mapping in the new form (what
    sweeps and ``--set`` still name as ``feedback.kind``, ``cameras.0.rate``):
    :func:`upgrade_legacy`'s inverse on the sensor part."""
    sensors = data.get("sensors")
    entries = tuple(_sensor_entries(sensors if sensors is not None else [to_dict(IdealSensorConfig())]))
    est = data.get("estimator") or {}
    fb = feedback_of(entries, bool(est.get("base_bias", False)))
    cameras = [to_dict(c) for c in entries if isinstance(c, LoopCameraConfig)]
    return {"feedback": to_dict(fb),
            "cameras": [{k: v for k, v in c.items() if k != "kind"} for c in cameras]}


def _sensor_entries(items: Any) -> list[SensorConfig]:
    return list(_convert(tuple[SensorConfig, ...], items, "sensors"))


def _validate_sensors(cfg: ExperimentConfig) -> None:
    """The list itself: a sensor at least, unique names, one joint sensor at most, an encoder
    beside the cameras, ``base_bias`` only where there is a bias to estimate."""
    if not cfg.sensors:
        raise ConfigError(f"sensors: at least one sensor is needed (kinds: {', '.join(SENSOR_KINDS)})")
    names = [s.name for s in cfg.sensors]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"sensors: duplicate name {dup[0]!r}; every entry needs its own name, got "
                          f"{', '.join(names)}")
    joint = [s for s in cfg.sensors if not isinstance(s, LoopCameraConfig)]
    if len(joint) > 1:
        raise ConfigError(f"sensors: one joint sensor (encoder or ideal) at most, got "
                          f"{', '.join(f'{s.name!r} ({s.kind})' for s in joint)}")
    if cfg.has_cameras and joint and isinstance(joint[0], IdealSensorConfig):
        raise ConfigError(f"sensors: the cameras' loop reads its joint angles from an encoder; "
                          f"{joint[0].name!r} is kind 'ideal' (use kind 'encoder', or no joint sensor)")
    if cfg.estimator.base_bias and not (cfg.has_cameras and cfg.has_encoders):
        raise ConfigError("estimator.base_bias estimates the bias between the encoders' kinematics and the "
                          "cameras: [[sensors]] needs an encoder and a camera")


def _validate_feedback(cfg: ExperimentConfig) -> None:
    est = cfg.estimator
    _validate_sensors(cfg)
    _validate_outliers(est)
    if cfg.has_cameras:
        valid = ("kalman", "dynamics") if est.base_bias else ("kalman", "finite_difference", "dynamics")
        if est.kind not in valid:
            what = "estimator.base_bias" if est.base_bias else "a camera in [[sensors]]"
            raise ConfigError(
                f"{what} needs estimator.kind {' or '.join(map(repr, valid))}, got {est.kind!r}")
        if not cfg.has_encoders and est.fallback == "encoder":
            raise ConfigError(
                "estimator.fallback 'encoder' needs encoders; [[sensors]] has none "
                "(use 'hold' or 'stop')"
            )
        for cam in cfg.cameras:
            if cam.exposure > 0:
                steps_of(cam.exposure / (cam.subframes - 1), cfg.timing.physics_dt,
                         f"{cam.key}.exposure / (subframes - 1)")
        if est.kind == "dynamics":
            _validate_dynamics(cfg)
    elif est.kind != "passthrough":
        raise ConfigError(
            f"estimator.kind {est.kind!r} filters camera points; [[sensors]] has no camera "
            f"(use 'passthrough', or add a [[sensors]] entry of kind 'camera')"
        )


#: What each estimator kind does with an innovation beyond the gate (``estimator.robust``).
ROBUST_BY_KIND = {"kalman": ("reject", "huber", "none"), "dynamics": ("mixture", "huber", "reject", "none"),
                  "finite_difference": ("none",), "passthrough": ("none",)}


def _validate_outliers(est: EstimatorConfig) -> None:
    """``robust`` and ``gate`` only where they act: a kind without an innovation (or ``robust``
    ``none``) takes no other gate than the default or 1 (none)."""
    valid = ROBUST_BY_KIND[est.kind]
    acting = [v for v in valid if v != "none"]
    if est.robust != "auto" and est.robust not in valid:
        raise ConfigError(f"estimator.robust {est.robust!r} acts on an innovation, which estimator.kind "
                          f"{est.kind!r} has not; valid for it: auto, none")
    if est.outliers == "none" and est.gate not in (DEFAULT_GATE, 1.0):
        fix = (f"or set estimator.robust to {' or '.join(map(repr, acting))}" if acting
               else "a gate acts in estimator.kind 'kalman' and 'dynamics'")
        why = ("estimator.robust 'none' ignores it" if acting
               else f"estimator.kind {est.kind!r} has no innovation")
        raise ConfigError(f"estimator.gate = {est.gate:g} acts on nothing ({why}): leave it out, {fix}")


def _validate_dynamics(cfg: ExperimentConfig) -> None:
    """``estimator.kind = "dynamics"``: its numbers, and a window that holds every late frame."""
    est = cfg.estimator
    if not (math.isfinite(est.model_error) and est.model_error > -1.0):
        raise ConfigError(
            f"estimator.model_error must be a finite number > -1 (a relative error of every mass and "
            f"inertia: -1 would make them zero), got {est.model_error!r}"
        )
    for key in ("q_torque", "torque_sigma0"):
        value = getattr(est, key)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"estimator.{key} must be a positive number, got {value!r}")
    if not (math.isfinite(est.encoder_period) and est.encoder_period >= 0):
        raise ConfigError(f"estimator.encoder_period must be a number >= 0 [s], got {est.encoder_period!r}")
    if est.velocity != "filter":
        raise ConfigError(
            f"estimator.velocity {est.velocity!r} needs estimator.kind 'kalman' (the dynamics filter "
            "gives its own rates); use 'filter'"
        )
    for cam in cfg.cameras:
        need = cam.latency + cam.jitter + cam.period
        if est.window < need:
            late = [(k, v) for k, v in (("latency", cam.latency), ("jitter", cam.jitter)) if v > 0]
            delay = (f"{' + '.join(k for k, _ in late)} {' + '.join(f'{v:g}' for _, v in late)} s"
                     if late else "latency 0 s")
            raise ConfigError(
                f"estimator.window = {est.window:g} s is shorter than {cam.key}'s {delay} plus its "
                f"period {cam.period:g} s: its frames would all be too late; set window >= {need:g} s"
            )


def _check_spd(value: Gain, n: int, name: str) -> None:

    a = np.asarray(value, dtype=float)
    if a.shape == (n,):
        a = np.diag(a)
    if a.shape != (n, n):
        raise ConfigError(f"{name} must have {n} entries (a diagonal) or be {n}x{n}, got shape {a.shape}")
    if not np.allclose(a, a.T):
        raise ConfigError(f"{name} must be symmetric")
    if not np.linalg.eigvalsh(a).min() > 0:
        raise ConfigError(f"{name} must be positive definite, got {a.tolist()}")


def _validate_arm(arm: ArmConfig, cfg: ExperimentConfig) -> None:
    where = f"arms[{arm.name}]"
    tr = arm.trajectory
    space = cfg.controller.space
    if len(arm.q0_offset_deg) != 2 or len(arm.q_dot0) != 2:
        raise ConfigError(f"{where}: q0_offset_deg and q_dot0 must have 2 entries")
    if tr.kind == "sinusoid":
        if len(tr.amplitude) != 2:
            raise ConfigError(f"{where}.trajectory: sinusoid needs amplitude = [a1, a2]")
        if tr.offset and len(tr.offset) != 2:
            raise ConfigError(f"{where}.trajectory: offset must have 2 entries")
    elif tr.kind == "cubic":
        if len(tr.start) != 2 or len(tr.end) != 2:
            raise ConfigError(f"{where}.trajectory: cubic needs start = [x, y] and end = [x, y]")
        if not tr.t_f > 0:
            raise ConfigError(f"{where}.trajectory.t_f must be > 0, got {tr.t_f}")
    else:  # grasp
        if space != "task":
            raise ConfigError(f"{where}.trajectory: 'grasp' needs controller.space = 'task'")
        if cfg.object is None:
            raise ConfigError(f"{where}.trajectory: 'grasp' needs an [object] table")
        if len(tr.grasp) != 2:
            raise ConfigError(
                f"{where}.trajectory: grasp needs grasp = [dx, dy] (offset from the object centre)"
            )


# ------------------------------------------------------------------ generic loading
def _toml_name(f: dataclasses.Field[Any]) -> str:
    return f.metadata.get("toml", f.name)


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """``get_type_hints`` of a config class, evaluated once (a sweep builds thousands of configs)."""
    return get_type_hints(cls)


def from_dict(cls: type, data: Any, path: str = "", source: str | None = None) -> Any:
    """Build dataclass ``cls`` from a TOML mapping, rejecting unknown keys and wrong types (an
    experiment's old sensor sections translated first, :func:`upgrade_legacy`; ``source``: the
    file named in its deprecation line)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'} must be a table, got {type(data).__name__}")
    if cls is ExperimentConfig and not path:
        data = upgrade_legacy(data, source)
    hints = _type_hints(cls)
    fields_by_key = {_toml_name(f): f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields_by_key))
    if unknown:
        where = f" in [{path}]" if path else ""
        raise ConfigError(
            f"unknown key {unknown[0]!r}{where}; valid keys: {', '.join(sorted(fields_by_key))}"
        )
    missing = [k for k, f in fields_by_key.items() if f.metadata.get("required") and k not in data]
    if missing:
        where = f" in [{path}]" if path else ""
        empty = " (the config is empty)" if not data else ""
        raise ConfigError(f"missing required key{'s' if len(missing) > 1 else ''} "
                          f"{', '.join(repr(k) for k in missing)}{where}{empty}")
    kwargs = {}
    for key, value in data.items():
        f = fields_by_key[key]
        sub = f"{path}.{key}" if path else key
        kwargs[f.name] = _convert(hints[f.name], value, sub)
        _check_range(f, kwargs[f.name], sub)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path or 'config'}: {exc}") from exc


def _check_fields(obj: Any) -> None:
    """The range checks of ``obj``'s own scalar fields, for a config built in code as for one read
    from TOML (the same bounds as the command line's: a seed >= 0)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            _check_range(f, value, _toml_name(f))


def _check_range(f: dataclasses.Field[Any], value: Any, path: str) -> None:
    top = f.metadata.get("maximum")
    if top is not None and value > top:  # a count: bounded before anything is allocated for it
        raise ConfigError(f"{path} must be at most {top:,} ({f.metadata['doc']}), got {value:,}")
    if f.metadata.get("positive") and not value > 0:
        raise ConfigError(f"{path} must be > 0, got {value}")
    if f.metadata.get("nonneg") and not value >= 0:
        raise ConfigError(f"{path} must be >= 0, got {value}")
    if f.metadata.get("probability") and not 0 <= value <= 1:
        raise ConfigError(f"{path} must be a probability in [0, 1], got {value}")


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin is tuple:
        args = get_args(tp)
        return "array of arrays (a matrix)" if args and get_origin(args[0]) is tuple else "array of numbers"
    return getattr(tp, "__name__", str(tp))


def _fits(tp: Any, value: Any) -> bool:
    """Whether ``value`` has the shape and kinds of ``tp``, its ranges aside (NaN is a number)."""
    origin = get_origin(tp)
    if origin is tuple:
        inner = get_args(tp)[0]
        return isinstance(value, (list, tuple)) and all(_fits(inner, v) for v in value)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return isinstance(value, dict)
    return isinstance(tp, type) and isinstance(value, tp)


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if value is None and type(None) in get_args(tp):
            return None
        fitting = [a for a in args if _fits(a, value)]
        if len(fitting) == 1:  # its shape says which was meant: its own error names the entry
            return _convert(fitting[0], value, path)
        errors = []
        for a in args:
            try:
                return _convert(a, value, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(
            errors[0]
            if len(errors) == 1
            else f"{path}: expected {' or '.join(_type_name(a) for a in args)}, got {value!r}"
        )
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(
                f"{path} must be one of {', '.join(repr(a) for a in get_args(tp))}; got {value!r}"
            )
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return from_dict(tp, value, path)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path} must be an array, got {value!r}")
        inner = get_args(tp)[0]
        kinds = _tagged(inner)
        if kinds:
            return tuple(_tagged_entry(kinds, v, path, i) for i, v in enumerate(value))
        if isinstance(inner, type) and dataclasses.is_dataclass(inner):
            out = []
            for i, v in enumerate(value):
                name = v.get("name", i) if isinstance(v, dict) else i
                out.append(from_dict(inner, v, f"{path}[{name}]"))
            return tuple(out)
        return tuple(_convert(inner, v, f"{path}[{i}]") for i, v in enumerate(value))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{path} must be a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path} must be an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path} must be a string, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path} must be true or false, got {value!r}")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # pragma: no cover


@functools.cache
def _tagged(tp: Any) -> dict[str, type] | None:
    """A union of dataclasses told apart by their ``kind`` (a one-value Literal each): kind -> class."""
    if get_origin(tp) not in (Union, types.UnionType):
        return None
    out = {}
    for a in get_args(tp):
        kind = _type_hints(a).get("kind") if isinstance(a, type) and dataclasses.is_dataclass(a) else None
        if kind is None or get_origin(kind) is not Literal or len(get_args(kind)) != 1:
            return None
        out[get_args(kind)[0]] = a
    return out


def _tagged_entry(kinds: dict[str, type], value: Any, path: str, i: int) -> Any:
    name = value.get("name", i) if isinstance(value, dict) else i
    where = f"{path}[{name}]"
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table, got {type(value).__name__}")
    if "kind" not in value:
        raise ConfigError(f"{where}: missing required key 'kind' (one of {', '.join(map(repr, kinds))})")
    kind = value["kind"]
    if kind not in kinds:
        raise ConfigError(f"{where}.kind must be one of {', '.join(map(repr, kinds))}; got {kind!r}")
    return from_dict(kinds[kind], value, where)


def parse_toml(cls: type[T], text: str, source: str = "<string>") -> T:
    """Parse TOML text into the validated dataclass ``cls``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc
    return from_dict(cls, data, source=source)


def read_toml(cls: type[T], path: str | Path) -> T:
    """Read a TOML file into the validated dataclass ``cls``; the file paths it holds (``scene``,
    a camera's calibration file as its ``model``) are read relative to the file's folder, not the
    working directory, and kept absolute (:func:`anchor_paths`): a config copied into a run folder
    runs from anywhere."""
    p = Path(path)
    text = read_text(p, "config file", ConfigError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    return from_dict(cls, anchor_paths(data, p.absolute().parent), source=str(p))


def _is_path(text: str) -> bool:
    return text.endswith(".xml") or text.endswith((".yaml", ".yml")) or "/" in text


def anchor_paths(data: Any, root: Path) -> Any:
    """``data`` (a config's TOML mapping) with its relative file paths made absolute under ``root``:
    ``scene`` when it is a path (ends in ``.xml`` or has a ``/``; a bare name is a shipped scene) and
    each camera's ``model`` when it is a calibration file's path (not auto, truth, pinhole,
    calibration)."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    scene = out.get("scene")
    if isinstance(scene, str) and _is_path(scene) and not Path(scene).is_absolute():
        out["scene"] = str(root / scene)
    for section in ("cameras", "sensors"):  # the old [[cameras]], the new [[sensors]]
        cams = out.get(section)
        if isinstance(cams, list):
            fixed = []
            for c in cams:
                m = c.get("model") if isinstance(c, dict) else None
                if (isinstance(m, str) and m and m not in CAMERA_MODEL_SOURCES and _is_path(m)
                        and not Path(m).is_absolute()):
                    c = {**c, "model": str(root / m)}
                fixed.append(c)
            out[section] = fixed
    return out


def loads_config(text: str, source: str = "<string>") -> ExperimentConfig:
    """Parse and validate an experiment config from TOML text."""
    return parse_toml(ExperimentConfig, text, source)


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate an experiment config file (TOML)."""
    return read_toml(ExperimentConfig, path)


def to_dict(obj: Any) -> Any:
    """A dataclass as a TOML-ready mapping (TOML key names, None fields dropped)."""
    if dataclasses.is_dataclass(obj):
        out = {}
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if v is None:
                continue
            out[_toml_name(f)] = to_dict(v)
        return out
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


_ARRAY = re.compile(r"\[\n((?:\s+[^\[\]\n]+,\n)+)\s*\]")


def dumps_config(cfg: ExperimentConfig) -> str:
    """TOML text of a config; :func:`loads_config` reads it back to an equal config."""
    data = to_dict(cfg)
    data["sensors"] = [{"kind": e["kind"], **{k: v for k, v in e.items() if k != "kind"}}
                       for e in data["sensors"]]  # each entry's kind first
    text = tomli_w.dumps(data)
    # tomli_w writes one array entry per line; put short arrays of numbers on one line.
    while True:
        new = _ARRAY.sub(
            lambda m: "[" + ", ".join(v.strip().rstrip(",") for v in m.group(1).splitlines()) + "]", text
        )
        if new == text:
            return text
        text = new


# ------------------------------------------------------------------ vision (vision-check)
@dataclass(frozen=True)
class VisionConfig:
    """What ``visionsync vision-check`` renders and scores.

    Attributes:
        scene: scene name or MJCF path.
        cameras: the cameras used; empty: every camera of the scene with :class:`CameraConfig`'s
            defaults (640 x 480, no distortion, model ``"auto"``).
        poses: number of arm poses (half on the pot task, half random in view).
        seed: seed of the pose sampler.
        blobs: also run the colour-blob detector (a second render per camera).
    """

    scene: str = "pot_carry"
    cameras: tuple[CameraConfig, ...] = ()
    poses: int = field(default=60, metadata=_meta("arm poses", positive=True, maximum=MAX_POSES))
    seed: int = field(default=0, metadata=_meta("seed of the pose sampler, >= 0", nonneg=True))
    blobs: bool = True

    def __post_init__(self) -> None:
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ConfigError(f"cameras: names must be unique, got {names}")
        if self.poses < 1:
            raise ConfigError(f"poses must be > 0, got {self.poses}")
        _check_fields(self)


def loads_vision_config(text: str, source: str = "<string>") -> VisionConfig:
    """Parse and validate a ``vision-check`` config from TOML text."""
    return parse_toml(VisionConfig, text, source)


def load_vision_config(path: str | Path) -> VisionConfig:
    """Read and validate a ``vision-check`` config file (TOML)."""
    return read_toml(VisionConfig, path)


__all__ += [
    "CAMERA_MODEL_SOURCES",
    "CameraConfig",
    "VisionConfig",
    "load_vision_config",
    "loads_vision_config",
]
