"""The dynamics filter's kind: one :class:`~visionsync.estimation.dynamics.DynamicsKalman` of each
arm's joint state, driven by the torque applied, fed every point and the encoders
(:class:`~visionsync.estimation.dynamics_arm.DynamicsArmEstimator`); its nominal model the scene's
arm table (:func:`nominal_arm_model`)."""

from __future__ import annotations

import dataclasses as dc
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from visionsync.config.kinds import (
    encoder_carriers,
    entries_measuring,
    kind_of,
    measured,
    register_estimator_kind,
)
from visionsync.errors import ConfigError
from visionsync.kinds.base import ArmFacts, BuildContext, Sources
from visionsync.kinds.point_filters import check_fallback, gate_of

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig
    from visionsync.dynamics.arm import ArmParams
    from visionsync.dynamics.transition import NominalModel
    from visionsync.estimation.dynamics import DynamicsKalman
    from visionsync.estimation.dynamics_arm import DynamicsArmEstimator
    from visionsync.sim.scene import Scene

__all__ = ["DYNAMICS", "DynamicsKind", "nominal_arm_model", "carrying", "dynamics_filter"]


def nominal_arm_model(cfg: ExperimentConfig, scene: Scene, arm: str) -> NominalModel:
    """What a dynamics estimator believes of ``arm``: the scene's arm table (the parameters the
    scene was generated from, :data:`~visionsync.sim.scenes.SCENES`) with ``estimator.model_error``
    on every inertial parameter, and the gravity of the arm's plane when ``estimator.gravity``.

    Raises:
        ConfigError: the scene has no arm table (a hand-written MJCF), or none for ``arm``.
    """
    from visionsync.dynamics.transition import nominal_model
    from visionsync.sim.scenes import POT_MASS, SCENE_DIR, SCENES

    name = cfg.scene
    if name not in SCENES and scene.path.resolve().parent == SCENE_DIR.resolve():
        name = scene.path.stem  # a shipped scene given by its path
    table = {a.prefix: a.params for a in SCENES[name].arms} if name in SCENES else {}
    if arm not in table:
        with_tables = ", ".join(sorted(SCENES))
        raise ConfigError(
            f"estimator.kind 'dynamics' needs a nominal dynamics table for arm {arm!r}; scene "
            f"{cfg.scene!r} has none (scenes with one: {with_tables})"
        )
    h = scene.arms[arm]
    gravity = (float(h.gravity_base[0]), float(h.gravity_base[1])) if cfg.estimator.gravity else (0.0, 0.0)
    params = table[arm]
    if name in SCENES and SCENES[name].pot == "coupled":  # the arm holds its share of the pot
        params = carrying(params, POT_MASS / len(SCENES[name].arms))
    return nominal_model(params, gravity, cfg.estimator.model_error)


def carrying(params: ArmParams, mass: float) -> ArmParams:
    """``params`` with a point ``mass`` [kg] held at the end effector: link 2's mass, centre of
    mass and inertia about it (parallel axes)."""
    m2 = params.m2 + mass
    lc2 = (params.m2 * params.lc2 + mass * params.l2) / m2
    I2 = params.I2 + params.m2 * (lc2 - params.lc2) ** 2 + mass * (params.l2 - lc2) ** 2
    return dc.replace(params, m2=m2, lc2=lc2, I2=I2)


def dynamics_filter(cfg: ExperimentConfig, model: NominalModel, q0: tuple[float, float],
                    sigma_enc: float, slots: Sequence[tuple[str, int]] = ()) -> DynamicsKalman:
    """The joint-state filter of ``[estimator]`` for one arm starting at rest at ``q0`` [rad]
    (``sigma_enc``: the encoder angle's 1-σ [rad]); a point beyond ``estimator.gate`` is
    weighted down (``estimator.robust``, :class:`~visionsync.estimation.dynamics.DynamicsKalman`);
    with ``estimator.error_states`` the correlated part of each point of ``slots``
    ((sensor, 0 elbow or 1 end effector)) is a state of the filter."""
    from visionsync.estimation.dynamics import DynamicsKalman

    e = cfg.estimator
    return DynamicsKalman(
        model, q_torque=e.q_torque, q0=q0, d0_sigma=e.torque_sigma0, bias=cfg.estimator.base_bias,
        q_bias=e.q_bias, sigma=e.constant_sigma, sigma_enc=sigma_enc, window=e.window,
        max_coast=e.max_coast, encoder_period=e.encoder_period, gate=gate_of(cfg), robust=e.outliers,
        error_slots=slots if e.error_states else (),
    )


class DynamicsKind:
    """``estimator.kind = "dynamics"`` (see the module): accepts points and joint angles, needs
    points; with the points alone it measures the elbow too."""

    name = "dynamics"
    accepts = frozenset({"points", "joint"})
    needs = frozenset({"points"})
    #: It estimates the bias of a hand-measured base (``estimator.base_bias``) as a state.
    bias = True
    order = 3
    #: What ``estimator.robust`` it acts on (``"auto"``: the first).
    robust = ("mixture", "huber", "reject", "none")
    encoder_velocity = False
    #: The C loop does not run the dynamics filter.
    compiled = None

    def validate(self, cfg: ExperimentConfig) -> None:
        """Its numbers, and a window that holds every late measurement of points."""
        est = cfg.estimator
        check_fallback(cfg, "joint" in measured(cfg.sensors))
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
            raise ConfigError(f"estimator.encoder_period must be a number >= 0 [s], got "
                              f"{est.encoder_period!r}")
        if est.velocity != "filter":
            raise ConfigError(
                f"estimator.velocity {est.velocity!r} needs estimator.kind {encoder_carriers()} (the "
                "dynamics filter gives its own rates); use 'filter'"
            )
        for s in entries_measuring(cfg.sensors, "points"):
            late = [(k, v) for k, v in kind_of(s).delays(s) if k != "phase"]
            need = sum(v for _, v in late) + s.period
            if est.window < need:
                named = [(k, v) for k, v in late if v > 0]
                delay = (f"{' + '.join(k for k, _ in named)} {' + '.join(f'{v:g}' for _, v in named)} s"
                         if named else "latency 0 s")
                raise ConfigError(
                    f"estimator.window = {est.window:g} s is shorter than {s.key}'s {delay} plus its "
                    f"period {s.period:g} s: its frames would all be too late; set window >= {need:g} s"
                )

    def describe(self, cfg: ExperimentConfig) -> str:
        return "the dynamics filter (the arm's model driven by the torque applied)"

    def measures_bases(self, cfg: ExperimentConfig) -> bool:
        return not cfg.estimator.base_bias

    def correlated_errors(self, cfg: ExperimentConfig) -> bool:
        return cfg.estimator.error_states

    def prepare(self, cfg: ExperimentConfig, scene: Scene) -> None:
        """Every arm's nominal table, checked before any sensor is built (a camera renders)."""
        for arm in scene.arms:
            nominal_arm_model(cfg, scene, arm)

    def build(self, ctx: BuildContext, arm: ArmFacts, sources: Sources) -> DynamicsArmEstimator:
        from visionsync.estimation.dynamics_arm import DynamicsArmEstimator

        cfg = ctx.config
        which = (1,) if sources.joint else (0, 1)
        slots = [(p.name, w) for p in sources.points if p.correlated for w in which]
        joint = dynamics_filter(cfg, nominal_arm_model(cfg, ctx.scene, arm.name),
                                (float(arm.q0[0]), float(arm.q0[1])),
                                sigma_enc=sources.resolution / math.sqrt(12.0), slots=slots)
        joint.nis_arm = arm.index  # its rows of the nis and estimates streams; an estimate every 10 ms
        joint.estimate_every = max(1, round(0.01 / cfg.timing.control_dt))
        points = ("ee",) if sources.joint else ("elbow", "ee")
        return DynamicsArmEstimator(arm.name, arm.base, joint, points=points, encoders=sources.joint,
                                    fallback=cfg.estimator.fallback)


DYNAMICS = register_estimator_kind(DynamicsKind())
