"""The point filters' kinds: ``kalman`` (a Kalman filter per tracked point, or, with
``estimator.base_bias``, the encoders' kinematics and the points fused with the base's bias) and
``finite_difference`` (the baseline: newest point, a low-passed backward difference), each arm's
:class:`~visionsync.estimation.arm.CameraArmEstimator`.

What the arm's state is made of follows from what the sensors measure: with each arm's joint
angles (an encoder) q, q' are the encoders' and x, x' the end effector's filter (``vision``), or
the fused filter's (``fused``, ``estimator.base_bias``); without, q, q' come from the elbow's and
end effector's filters too (``vision_only``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING

from visionsync.config.kinds import register_estimator_kind
from visionsync.errors import ConfigError
from visionsync.kinds.base import ArmFacts, BuildContext, Sources

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig
    from visionsync.estimation.arm import CameraArmEstimator
    from visionsync.estimation.kalman import PointFilter
    from visionsync.sim.scene import Scene

__all__ = ["KALMAN", "FINITE_DIFFERENCE", "PointFilterKind", "point_filter_factory", "gate_of",
           "check_fallback"]


def gate_of(cfg: ExperimentConfig) -> float | None:
    """The chi-square probability of the estimators' gate (None: none, ``gate = 1``)."""
    g = cfg.estimator.gate
    return None if g >= 1.0 else g


def check_fallback(cfg: ExperimentConfig, joint: bool) -> None:
    """``fallback = "encoder"`` needs encoders."""
    if not joint and cfg.estimator.fallback == "encoder":
        raise ConfigError("estimator.fallback 'encoder' needs encoders; [[sensors]] has none "
                          "(use 'hold' or 'stop')")


def point_filter_factory(cfg: ExperimentConfig, sigma_enc: float) -> Callable[[], PointFilter]:
    """The point filter of ``[estimator]`` (``sigma_enc``: the encoder kinematics' 1-σ position
    noise [m], for the fused filter)."""
    from visionsync.estimation.baseline import FiniteDifferenceLowPass
    from visionsync.estimation.fused import FusedKalman
    from visionsync.estimation.kalman import PointKalman

    e = cfg.estimator
    sigma, gate, robust = e.constant_sigma, gate_of(cfg), e.outliers
    if e.kind == "finite_difference":
        return partial(FiniteDifferenceLowPass, f_c=e.cutoff_hz, max_coast=e.max_coast)
    if cfg.estimator.base_bias:
        return partial(FusedKalman, q=e.q, q_bias=e.q_bias, sigma_enc=sigma_enc, sigma=sigma, window=e.window,
                       max_coast=e.max_coast, gate=gate, robust=robust)
    return partial(PointKalman, e.model, q=e.q, sigma=sigma, window=e.window, max_coast=e.max_coast,
                   gate=gate, robust=robust)


class PointFilterKind:
    """A point filter per tracked point (see the module): accepts points and joint angles, needs
    points."""

    accepts = frozenset({"points", "joint"})
    needs = frozenset({"points"})
    #: The C loop does not run the point filters.
    compiled = None

    def __init__(self, name: str, bias: bool, what: str, order: int, robust: tuple[str, ...],
                 encoder_velocity: bool) -> None:
        self.name, self.bias, self._what, self.order, self.robust = name, bias, what, order, robust
        self.encoder_velocity = encoder_velocity

    def validate(self, cfg: ExperimentConfig) -> None:
        from visionsync.config.kinds import encoder_carriers, measured

        check_fallback(cfg, "joint" in measured(cfg.sensors))
        if cfg.estimator.velocity == "encoder" and not self.encoder_velocity:
            raise ConfigError(f"estimator.velocity 'encoder' needs estimator.kind {encoder_carriers()} (a "
                              f"filter whose estimate the encoders carry from its frame's capture time); "
                              f"{self.name!r} gives its own rates: use 'filter'")

    def describe(self, cfg: ExperimentConfig) -> str:
        return self._what

    def measures_bases(self, cfg: ExperimentConfig) -> bool:
        return not cfg.estimator.base_bias

    def correlated_errors(self, cfg: ExperimentConfig) -> bool:
        return False

    def prepare(self, cfg: ExperimentConfig, scene: Scene) -> None:
        return None

    def factory(self, cfg: ExperimentConfig, sigma_enc: float) -> Callable[[], PointFilter]:
        """What builds the filter of one point (:func:`point_filter_factory`; a kind of point filter
        of its own overrides it)."""
        return point_filter_factory(cfg, sigma_enc)

    def build(self, ctx: BuildContext, arm: ArmFacts, sources: Sources) -> CameraArmEstimator:
        from visionsync.estimation.arm import CameraArmEstimator

        cfg = ctx.config
        encoders, bias = sources.joint, sources.joint and cfg.estimator.base_bias
        reach = arm.kinematics.l1 + arm.kinematics.l2
        factory = self.factory(cfg, sigma_enc=max(reach * sources.resolution / math.sqrt(12.0), 1e-7))
        return CameraArmEstimator(
            arm.name, arm.base, factory, encoders=encoders, bias=bias, fallback=cfg.estimator.fallback,
            kinematics=arm.kinematics, velocity=cfg.estimator.velocity if encoders and not bias else "filter",
        )


KALMAN = register_estimator_kind(PointFilterKind("kalman", True, "a Kalman filter per point", 1,
                                                 ("reject", "huber", "none"), encoder_velocity=True))
FINITE_DIFFERENCE = register_estimator_kind(
    PointFilterKind("finite_difference", False, "the newest point, a low-passed finite difference", 2,
                    ("none",), encoder_velocity=False))
