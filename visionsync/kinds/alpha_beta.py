"""The α-β tracker's kind (``estimator.kind = "alpha_beta"``): each arm's
:class:`~visionsync.estimation.arm.CameraArmEstimator` of an
:class:`~visionsync.estimation.alpha_beta.AlphaBetaTracker` per tracked point, the fixed-gain
steady state of the ``kalman`` kind's constant-velocity filter for its ``q`` and σ (``estimator.R``
a number, or each frame's own 1-σ). No gate, no bias state, the C loop does not run it.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING

from visionsync.config.kinds import register_estimator_kind
from visionsync.errors import ConfigError
from visionsync.kinds.point_filters import PointFilterKind

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig
    from visionsync.estimation.kalman import PointFilter

__all__ = ["ALPHA_BETA", "AlphaBetaKind"]


class AlphaBetaKind(PointFilterKind):
    """The α-β tracker per tracked point, each arm's :class:`~visionsync.estimation.arm.
    CameraArmEstimator`: the point filters' kind with its own filter."""

    def validate(self, cfg: ExperimentConfig) -> None:
        super().validate(cfg)
        e = cfg.estimator
        if e.model != "cv":
            raise ConfigError(f"estimator.kind 'alpha_beta' is the constant-velocity model's tracker: "
                              f"estimator.model must be 'cv', got {e.model!r}")

    def factory(self, cfg: ExperimentConfig, sigma_enc: float) -> Callable[[], PointFilter]:
        from visionsync.estimation.alpha_beta import AlphaBetaTracker

        e = cfg.estimator
        return partial(AlphaBetaTracker, q=e.q, sigma=e.constant_sigma, max_coast=e.max_coast)


ALPHA_BETA = register_estimator_kind(AlphaBetaKind(
    "alpha_beta", False, "an α-β tracker per point (the steady-state gains of the cv Kalman filter)", 4,
    ("none",), encoder_velocity=True))
