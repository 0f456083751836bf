"""Motion capture's kind: ``kind = "mocap"``, an optical motion-capture system in the loop,
measuring ``"points"``.

What such a system gives a robotics lab (OptiTrack, Vicon, Qualisys): each reflective marker's
position in the world at 100-360 Hz, 2-5 ms after the exposure, with a sub-millimetre error, a
marker now and then lost for a frame (occluded, merged with another). Here every arm's elbow and
end-effector points (the sites ``{arm}/elbow``, ``{arm}/ee`` the cameras' markers sit over) are
read from the scene at the system's rate, each axis with a seeded Gaussian error of ``noise``
[m] (one stream per entry, ``mocap/<name>``), a point dropped with probability ``dropout``; the
measurements reach every arm's estimator ``latency`` s later. What a point filter or the dynamics
filter makes of them is theirs: the kind measures points as a camera does, without rendering.

Where the estimator asks for measured bases (not ``estimator.base_bias``), each arm's base is
measured by the system too, as a rigid body of markers :data:`BASE_SPAN` apart: its position with
the markers' error, its heading with that error over the span (so a hand-measured
``arms[].base_error`` is not what the arm believes). Before the run the estimators are seeded
with one frame of the arms at rest.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from visionsync.config.kinds import register_sensor_kind
from visionsync.config.reader import meta
from visionsync.config.sensors import Framed
from visionsync.delay import DelayLine, DelayModel, component_rng
from visionsync.errors import ConfigError, SceneError
from visionsync.kinds.base import BuildContext, PointSource, SensorGroup, SensorSetup, stamp
from visionsync.measurements import PointMeasurement

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig
    from visionsync.estimation.base import Estimator
    from visionsync.geometry.base_pose import BasePose
    from visionsync.sim.view import PlantView

__all__ = ["MOCAP", "MocapConfig", "MocapKind", "MocapSensor", "MocapGroup", "MOCAP_POINTS", "BASE_SPAN"]

#: The points of each arm a motion-capture system reports.
MOCAP_POINTS = ("elbow", "ee")
#: How far apart the markers of a base's rigid body are [m] (its heading's error: noise / span).
BASE_SPAN = 0.1


@dataclass(frozen=True)
class MocapConfig(Framed):
    """``[[sensors]]`` kind ``mocap``: an optical motion-capture system (see the module).

    Attributes:
        name: its name (``PointMeasurement.sensor``).
        rate: frame rate [Hz] (1/rate a whole number of physics steps); systems run 100-360 Hz.
        phase: time of the first frame [s].
        latency: exposure to arrival at the controllers [s] (2-5 ms as labs report).
        noise: 1-σ of each axis of a marker's position [m] (sub-mm: 0.2 mm by default).
        dropout: probability that a marker is missing from a frame.
    """

    kind: Literal["mocap"] = "mocap"
    name: str = "mocap"
    rate: float = field(default=200.0, metadata=meta("frame rate [Hz]", positive=True))
    phase: float = field(default=0.0, metadata=meta("first frame [s]", nonneg=True))
    latency: float = field(default=0.003, metadata=meta("exposure to arrival [s]", nonneg=True))
    noise: float = field(default=2e-4, metadata=meta("1-σ per axis [m]", nonneg=True))
    dropout: float = field(default=0.0, metadata=meta("marker loss probability", probability=True))

    def __post_init__(self) -> None:
        if not self.name:
            raise ConfigError("sensors: a mocap entry needs a name")
        if not math.isfinite(self.noise) or self.noise > 0.01:
            raise ConfigError(f"{self.key}.noise = {self.noise!r} m: a motion-capture error is sub-mm to a "
                              "few mm (0..0.01 m)")


class MocapSensor:
    """Every arm's elbow and end-effector points as a motion-capture system reports them."""

    def __init__(self, cfg: MocapConfig, view: PlantView, arms: Sequence[str],
                 rng: np.random.Generator) -> None:
        self.name, self.period, self.phase, self.latency = cfg.name, cfg.period, cfg.phase, cfg.latency
        self.noise, self.dropout, self._rng = cfg.noise, cfg.dropout, rng
        self.points = [f"{a}/{p}" for a in arms for p in MOCAP_POINTS]
        missing = [p for p in self.points if p not in view.site_names]
        if missing:
            raise SceneError(f"{cfg.key}: the scene has no site {missing[0]!r} (a mocap marker sits on each "
                             f"arm's {' and '.join(MOCAP_POINTS)} sites)")

    def sample(self, t: float, view: PlantView) -> tuple[PointMeasurement, ...]:
        """One frame at capture time ``t`` [s]: each point with its error, or missing (p None)."""
        return self.frame(t, view, self._rng)

    def frame(self, t: float, view: PlantView, rng: np.random.Generator) -> tuple[PointMeasurement, ...]:
        """One frame at ``t`` [s], its errors drawn from ``rng``."""
        truth = view.site_positions(self.points)  # the markers' true positions [m], (P, 3)
        err = np.zeros(truth.shape)
        if self.noise > 0:
            err = np.asarray(rng.normal(0.0, self.noise, truth.shape))
        n = len(self.points)
        lost = rng.random(n) < self.dropout if self.dropout > 0 else np.zeros(n, bool)
        sigma = max(self.noise, 1e-6)  # a filter's R of an exact system: a micrometre
        out = []
        for i, point in enumerate(self.points):
            if lost[i]:
                out.append(PointMeasurement(t, self.name, point, None, math.inf))
                continue
            p = truth[i] + err[i]
            out.append(PointMeasurement(t, self.name, point, (float(p[0]), float(p[1]), float(p[2])), sigma))
        return tuple(out)


class MocapGroup(SensorGroup):
    """The loop's motion-capture systems; the estimators seeded with one sample of each."""

    def __init__(self, entries: Sequence[MocapConfig], ctx: BuildContext) -> None:
        everyone = tuple(range(len(ctx.arms)))
        self.ctx = ctx
        self.sensors = [MocapSensor(e, ctx.view, ctx.arms, component_rng(ctx.config.seed, f"mocap/{e.name}"))
                        for e in entries]
        setups = [SensorSetup(e.key, s, DelayLine(DelayModel(e.latency), stamp), everyone)
                  for e, s in zip(entries, self.sensors)]
        super().__init__(setups, points=[PointSource(e.name, False) for e in entries])

    def base_poses(self, ctx: BuildContext) -> dict[str, BasePose]:
        """Each base as the first system measures its rigid body (see the module), drawn from the
        stream ``mocap/<name>/bases``."""
        from visionsync.kinds.camera import world_pose

        first = self.sensors[0]
        rng = component_rng(ctx.config.seed, f"mocap/{first.name}/bases")
        out = {}
        for n in ctx.arms:
            x0, y0, h = ctx.scene.arms[n].base_in_task
            dx, dy = rng.normal(0.0, first.noise, 2)
            dh = rng.normal(0.0, first.noise / BASE_SPAN)
            out[n] = world_pose(ctx.scene, (x0 + float(dx), y0 + float(dy), h + float(dh)))
        return out

    def seed(self, estimators: Sequence[Estimator], correlated: bool) -> None:
        """Feed every estimator one frame of the arms at rest before the run starts (its errors
        from a stream of its own, ``mocap/<name>/startup``): the loop starts with its points known."""
        t0 = self.ctx.scene.data.time
        for s in self.sensors:
            rng = component_rng(self.ctx.config.seed, f"mocap/{s.name}/startup")
            for m in s.frame(t0, self.ctx.view, rng):
                for est in estimators:
                    est.update(m)


class MocapKind:
    """``kind = "mocap"`` (see the module)."""

    name = "mocap"
    order = 3
    config = MocapConfig
    measures = "points"
    #: The C loop does not run it.
    compiled = None

    def ticks(self, entry: Any, control_dt: float) -> Mapping[str, tuple[float, float]]:
        return {entry.key: (entry.period, entry.phase)}

    def delays(self, entry: Any) -> list[tuple[str, float]]:
        return [("phase", entry.phase), ("latency", entry.latency)]

    def check_sampling(self, entry: Any, duration: float) -> None:
        if entry.period >= duration:
            raise ConfigError(f"{entry.key}.rate = {entry.rate:g} Hz gives a frame every {entry.period:g} s, "
                              f"not shorter than the run ({duration:g} s); raise the rate")

    def validate(self, entries: Sequence[Any], cfg: ExperimentConfig) -> None:
        return None

    def describe(self, entry: Any, cfg: ExperimentConfig) -> str:
        return (f"motion capture {entry.name!r} ({entry.rate:g} Hz, {1e3 * entry.latency:.3g} ms late, "
                f"{1e3 * entry.noise:.2g} mm per axis)")

    def build(self, entries: Sequence[Any], ctx: BuildContext) -> MocapGroup:
        return MocapGroup(entries, ctx)


MOCAP = register_sensor_kind(MocapKind())
