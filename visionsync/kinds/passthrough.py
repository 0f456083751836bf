"""The pass-through's kind: each arm's newest joint measurement as it is (the thesis's loop)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from visionsync.config.estimator import EstimatorConfig
from visionsync.config.kinds import register_estimator_kind
from visionsync.config.taught import ANY, fields_of
from visionsync.kinds.base import ArmFacts, BuildContext, Sources

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig
    from visionsync.estimation.base import PassThrough
    from visionsync.sim.scene import Scene

__all__ = ["PASSTHROUGH", "PassThroughKind"]


class PassThroughKind:
    """``estimator.kind = "passthrough"``: accepts and needs joint measurements; hold last when one
    is missing. The C loop runs it (:data:`~visionsync.estimation.base.PassThrough`'s twin)."""

    name = "passthrough"
    accepts = frozenset({"joint"})
    needs = frozenset({"joint"})
    #: It estimates no bias of a hand-measured base.
    bias = False
    order = 0
    #: What ``estimator.robust`` it acts on (``"auto"``: the first).
    robust = ("none",)
    encoder_velocity = False
    #: The C loop was taught it (hold the newest joint measurement): it reads none of
    #: ``[estimator]``'s other fields, each named here so that a field added since is refused.
    compiled = {**fields_of(EstimatorConfig, ANY), "kind": ("passthrough",)}

    def validate(self, cfg: ExperimentConfig) -> None:
        return None

    def describe(self, cfg: ExperimentConfig) -> str:
        return "passed through"

    def measures_bases(self, cfg: ExperimentConfig) -> bool:
        return False

    def correlated_errors(self, cfg: ExperimentConfig) -> bool:
        return False

    def prepare(self, cfg: ExperimentConfig, scene: Scene) -> None:
        return None

    def build(self, ctx: BuildContext, arm: ArmFacts, sources: Sources) -> PassThrough:
        from visionsync.estimation.base import PassThrough  # the estimators' stack, at build

        return PassThrough()


PASSTHROUGH = register_estimator_kind(PassThroughKind())
