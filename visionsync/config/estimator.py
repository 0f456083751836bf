"""The ``[estimator]`` section: how each arm's controller turns delivered measurements into its state."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Union

from visionsync.config.kinds import estimator_kind, estimator_kinds, estimator_kinds_line
from visionsync.config.reader import meta
from visionsync.errors import ConfigError

__all__ = ["DEFAULT_GATE", "EstimatorConfig", "BASE_SURVEYS", "validate_outliers"]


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
    * ``alpha_beta`` — a fixed-gain α-β tracker per camera point, its gains the steady state of
      ``kalman``'s ``cv`` filter for ``q`` and σ (:mod:`visionsync.estimation.alpha_beta`);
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
    (``passthrough``, ``finite_difference``, ``alpha_beta``, which refuse any other).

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

    #: One of the registry's estimator kinds (:mod:`visionsync.config.kinds`, :mod:`visionsync.kinds`).
    kind: str = "passthrough"
    model: Literal["cv", "ca"] = "cv"
    q: float = field(default=1.0, metadata=meta("white-noise spectral density", positive=True))
    R: Union[Literal["auto", "measured", "pipeline"], float] = "auto"  # noqa: UP007 - evaluated at runtime
    window: float = field(default=0.5, metadata=meta("history for late measurements [s]", positive=True))
    max_coast: float = field(default=0.25, metadata=meta("coasting before lost [s]", positive=True))
    gate: float = field(
        default=DEFAULT_GATE,
        metadata=meta("chi-square gate probability; 1: none", probability=True, positive=True),
    )
    robust: Literal["auto", "reject", "huber", "mixture", "none"] = "auto"
    #: ``dynamics`` with R measured: the part of each camera point's error that is correlated
    #: between frames (by the marker's image motion) is a state of the filter, a Gauss-Markov
    #: process of the measured correlation length; false: every frame's error taken as white.
    error_states: bool = True
    base_survey: int = field(default=9, metadata=meta("start-up configurations per arm for the bases",
                                                       positive=True))
    fallback: Literal["encoder", "hold", "stop"] = "encoder"
    cutoff_hz: float = field(default=5.0, metadata=meta("baseline low-pass [Hz]", positive=True))
    q_bias: float = field(default=1e-10, metadata=meta("fused: bias random walk [m²/s]", positive=True))
    #: ``vision``: where the end effector's velocity comes from: ``filter`` (the camera point's
    #: filter) or ``encoder`` (J(q) q̇: the camera gives the position, the encoders its rate).
    velocity: Literal["filter", "encoder"] = "filter"
    compensate_latency: bool = True
    q_torque: float = field(default=0.03, metadata=meta("dynamics: disturbance random walk [N² m²/s]",
                                                        positive=True))
    torque_sigma0: float = field(default=0.2, metadata=meta("dynamics: prior 1-σ of d [N m]", positive=True))
    encoder_period: float = field(default=0.01, metadata=meta("dynamics: least time between encoder "
                                                                "readings folded in [s]", nonneg=True))
    model_error: float = field(default=0.0, metadata=meta("dynamics: relative error of every inertial "
                                                           "parameter (0.1: 10 % heavy)"))
    gravity: bool = True
    #: Camera modes: the encoders' kinematics placed on the hand-measured base pose every tick and
    #: the cameras, in one filter that also estimates the bias between the two (the ``fused`` mode);
    #: false: the cameras give the end effector, the bases are measured by the cameras at start-up
    #: (``vision``). A choice of estimation, not of sensors: both read an encoder and a camera.
    base_bias: bool = False

    def __post_init__(self) -> None:
        kinds = estimator_kinds()
        if self.kind not in kinds:
            raise ConfigError(f"estimator.kind must be one of {', '.join(map(repr, kinds))}; got "
                              f"{self.kind!r} (what each accepts: {estimator_kinds_line()})")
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
        return estimator_kind(self.kind).robust[0]

    @property
    def constant_sigma(self) -> float | None:
        """σ [m] of every camera point when ``R`` is a number, else None (each measurement's own)."""
        return None if isinstance(self.R, str) else float(self.R)


#: The start-up surveys of the bases: configurations per arm (a grid about the start-up pose).
BASE_SURVEYS = (1, 4, 9, 16, 25, 36, 49, 64, 81)


def __getattr__(name: str) -> Any:
    if name == "ROBUST_BY_KIND":  # what each estimator kind does with an innovation beyond the gate
        return {n: k.robust for n, k in estimator_kinds().items()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def validate_outliers(est: EstimatorConfig) -> None:
    """``robust`` and ``gate`` only where they act: a kind without an innovation (or ``robust``
    ``none``) takes no other gate than the default or 1 (none)."""
    valid = estimator_kind(est.kind).robust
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

