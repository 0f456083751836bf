"""What the loop's cameras establish at start-up, before the first step: that every marker the loop
needs is seen, and where each arm's base is.

Both take one :meth:`~visionsync.sensors.camera.CameraSensor.snapshot` per camera (the current
state through the lens, the pixel noise and the pipeline, every marker including the bases;
its noise is its own stream, so the loop's frames do not depend on it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from visionsync.dynamics.arm import elbow_from_trig, fk_from_trig, trig
from visionsync.errors import ConfigError
from visionsync.geometry.base_pose import BasePose
from visionsync.perception.markers import MarkerLayout
from visionsync.perception.pipeline import FrameObservation
from visionsync.perception.pose import PointMeasurement, fuse_cameras
from visionsync.sim.view import PlantView

__all__ = ["StartupCamera", "startup_observations", "check_initial_visibility", "vision_base_poses",
           "fit_base_pose", "base_error_in_q", "SurveyView"]


class StartupCamera(Protocol):
    """What start-up asks of a camera (a :class:`~visionsync.sensors.camera.CameraSensor`)."""

    name: str
    layout: MarkerLayout

    def snapshot(self, view: PlantView, index: int = 0) -> FrameObservation:
        """One frame of the current state through the pipeline, every marker measured (``index``:
        which frame of a start-up survey, for its noise)."""
        ...

    def measured_sigma(self, point: str, p_world: NDArray[np.float64]) -> float | None:
        """The camera's measured expected error of ``point`` at ``p_world`` (None: no model)."""
        ...


def startup_observations(sensors: Sequence[StartupCamera], view: PlantView) -> dict[str, FrameObservation]:
    """One start-up frame per camera of the current state, by camera name."""
    if not sensors:
        raise ConfigError("no camera to look with: the loop needs a [[sensors]] entry of kind 'camera'")
    return {s.name: s.snapshot(view) for s in sensors}


def check_initial_visibility(
    sensors: Sequence[StartupCamera], view: PlantView, needed_points: Sequence[str],
    observations: Mapping[str, FrameObservation] | None = None,
) -> dict[str, list[str]]:
    """Check that every marker the loop needs is seen, at the current state (t = 0), by at least
    one camera; returns, per needed point, the cameras that see it (the camera-to-point
    assignment: fusion weighs them by their expected errors).

    Args:
        sensors: the loop's cameras.
        view: the simulator at start-up.
        needed_points: e.g. each arm's ``base`` and ``ee`` (and ``elbow`` for ``vision_only``).
        observations: start-up frames already taken (:func:`startup_observations`); None: take them.

    Raises:
        ConfigError: a needed point with no marker, or one that no camera sees (the message names
            the marker and the cameras tried).
    """
    obs = dict(observations) if observations is not None else startup_observations(sensors, view)
    layout = sensors[0].layout
    out: dict[str, list[str]] = {}
    for p in needed_points:
        if p not in layout.by_point:
            raise ConfigError(f"the loop needs point {p!r}, which has no marker in scene "
                              f"{view.scene!r}; markers: {', '.join(layout.points)}")
        out[p] = [c for c, o in obs.items() if o.measurements[p].seen]
        if not out[p]:
            raise ConfigError(
                f"marker {p!r} (id {layout.by_point[p].marker_id}) is seen by no camera at "
                f"t = {view.t:g} s; cameras tried: {', '.join(obs)}"
            )
    return out


def _in_plane_basis(z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors (u, v) spanning the plane normal to ``z``, with u x v = z."""
    e = np.eye(3)[int(np.argmin(np.abs(z)))]
    u = e - (e @ z) * z
    u /= np.linalg.norm(u)
    return u, np.cross(z, u)


def vision_base_poses(
    sensors: Sequence[StartupCamera],
    view: PlantView,
    arms: Sequence[str],
    q0: Mapping[str, tuple[float, float]],
    kinematics: Mapping[str, tuple[float, float]],
    observations: Mapping[str, FrameObservation] | None = None,
) -> dict[str, BasePose]:
    """Each arm's base pose measured by the cameras at start-up, fused over the cameras.

    * Position: the base marker's point (``<arm>/base``, the origin O_i), fused over the cameras by
      inverse variance.
    * Heading (rotation about the plane normal z, the markers' face normal, known from the scene's
      description like the plane itself): with the start-up joint angles q0 known (the encoders
      at start-up) the elbow and end effector sit at a_el = l1 (cos q1, sin q1) and
      a_ee = a_el + l2 (cos(q1 + q2), sin(q1 + q2)) in the base frame; their measured offsets
      b = p - p_base in the plane give the angle by weighted 2-D Procrustes,

          psi = atan2(sum_i w_i (a_i x b_i), sum_i w_i (a_i . b_i)),  w_i = 1 / (sigma_i^2 + sigma_base^2),

      the least-squares rotation of the a_i onto the b_i (each term weighs its vector by |a_i| |b_i|,
      as the angle of a longer vector is better known: error ~ sigma / |a|).

    Args:
        sensors: the loop's cameras.
        view: the simulator at start-up (the arms at ``q0``).
        arms: the arms to locate.
        q0: per arm, the start-up relative joint angles (q1, q2) [rad].
        kinematics: per arm, the link lengths (l1, l2) [m].
        observations: start-up frames already taken; None: take them.

    Returns:
        per arm, the measured :class:`~visionsync.geometry.base_pose.BasePose` (R_world_base with the
        base z axis along the face normal, p_world_base).

    Raises:
        ConfigError: an arm's base marker, or both its elbow and end-effector markers, seen by no
            camera (naming the marker and the cameras tried), or an arm missing from ``q0`` or
            ``kinematics``.
    """
    obs = dict(observations) if observations is not None else startup_observations(sensors, view)
    layout = sensors[0].layout
    fused = fuse_cameras({c: o.measurements for c, o in obs.items()})
    tried = ", ".join(obs)
    out: dict[str, BasePose] = {}
    for arm in arms:
        if arm not in q0 or arm not in kinematics:
            raise ConfigError(f"vision_base_poses: arm {arm!r} needs its start-up angles q0 and its "
                              "link lengths")
        base = fused.get(f"{arm}/base")
        if base is None or not base.seen:
            raise ConfigError(f"marker {arm + '/base'!r} is seen by no camera at t = {view.t:g} s; "
                              f"cameras tried: {tried}")
        z = np.array(layout.by_point[f"{arm}/base"].plane_normal, dtype=float)  # a copy
        z /= np.linalg.norm(z)
        u, v = _in_plane_basis(z)
        psi = _procrustes_heading(fused, arm, base, _arm_points(q0[arm], kinematics[arm]), u, v)
        if psi is None:
            raise ConfigError(f"markers {arm + '/elbow'!r} and {arm + '/ee'!r} are seen by no camera at "
                              f"t = {view.t:g} s (the heading of base {arm!r} needs one); cameras "
                              f"tried: {tried}")
        out[arm] = BasePose(_base_rotation(psi, u, v, z), base.p_world.copy())
    return out


def _procrustes_heading(fused: Mapping[str, PointMeasurement], arm: str, base: PointMeasurement,
                        model: Mapping[str, NDArray[np.float64]], u: NDArray[np.float64],
                        v: NDArray[np.float64]) -> float | None:
    """The base's heading psi [rad] by weighted 2-D Procrustes of the model offsets a_i (``model``,
    in the base frame) onto the measured ones b_i (in the plane basis (u, v)); None: neither the
    elbow nor the end effector seen (:func:`vision_base_poses`)."""
    cross = dot = 0.0
    used = 0
    for name, a in model.items():
        m: PointMeasurement | None = fused.get(f"{arm}/{name}")
        if m is None or not m.seen:
            continue
        d = m.p_world - base.p_world
        b = np.array([d @ u, d @ v])
        w = 1.0 / (m.sigma**2 + base.sigma**2)
        cross += w * float(a[0] * b[1] - a[1] * b[0])
        dot += w * float(a @ b)
        used += 1
    return math.atan2(cross, dot) if used else None


def _base_rotation(psi: float, u: NDArray[np.float64], v: NDArray[np.float64],
                   z: NDArray[np.float64]) -> NDArray[np.float64]:
    """R_world_base of a base with heading ``psi`` [rad] in the plane (u, v): its x axis at ``psi``
    from u, its z axis the plane normal ``z``."""
    x_b = math.cos(psi) * u + math.sin(psi) * v
    return np.column_stack([x_b, np.cross(z, x_b), z])


def _arm_points(q: tuple[float, float], kin: tuple[float, float]) -> dict[str, NDArray[np.float64]]:
    """Where the arm's markers are in its base frame at joint angles ``q``: elbow, end effector [m]."""
    s1, c1, s12, c12 = trig(q[0], q[1])
    return {"elbow": np.array(elbow_from_trig(kin[0], s1, c1)),
            "ee": np.array(fk_from_trig(kin[0], kin[1], s1, c1, s12, c12))}


#: One view of the survey: per arm its joint angles (q1, q2) [rad], and what each camera measured,
#: per point a (world position (3,) [m], expected 1-sigma [m]).
SurveyView = tuple[Mapping[str, tuple[float, float]],
                   Sequence[Mapping[str, tuple[NDArray[np.float64], float]]]]


def fit_base_pose(arm: str, kinematics: tuple[float, float], views: Sequence[SurveyView],
                  normal: NDArray[np.float64], initial: BasePose, iterations: int = 8) -> BasePose:
    """An arm's base pose from every marker of it the cameras saw over a survey of known joint
    configurations: the weighted least-squares fit of its planar pose.

    In the plane of the markers (unit normal ``normal``, basis (u, v) with u x v = n), the base at
    b = (b_u, b_v) with heading psi puts its base marker at b and, at joint angles q_k, its elbow
    and end effector at b + Rot(psi) a(q_k) (a: the arm's own kinematics, eq. 3.4). Gauss-Newton
    on the residuals weighted by 1 / sigma^2 from ``initial`` (the one-frame estimate of
    :func:`vision_base_poses`); the covariance of (b_u, b_v, psi) is (J^T W J)^-1 at the solution,
    in the base's own axes (x, y, heading). The base's offset along the normal is ``initial``'s.

    Raises:
        ConfigError: fewer than three marker measurements of the arm (nothing to fit).
    """
    z = normal / np.linalg.norm(normal)
    u, v = _in_plane_basis(z)
    rows: list[tuple[NDArray[np.float64] | None, NDArray[np.float64], float]] = []  # (a or None, w, sigma)
    for q, cams in views:
        pts = _arm_points(q[arm], kinematics)
        for meas in cams:
            for name, a in (("base", None), ("elbow", pts["elbow"]), ("ee", pts["ee"])):
                m = meas.get(f"{arm}/{name}")
                if m is not None and np.all(np.isfinite(m[0])) and math.isfinite(m[1]) and m[1] > 0:
                    rows.append((a, np.array([m[0] @ u, m[0] @ v]), float(m[1])))
    if len(rows) < 3:
        raise ConfigError(f"the base of arm {arm!r} was seen in {len(rows)} marker measurement(s) over the "
                          "start-up survey; the fit needs 3")
    p0 = np.asarray(initial.p_world_base, dtype=float)
    x0 = np.asarray(initial.R_world_base, dtype=float)[:, 0]
    theta = np.array([p0 @ u, p0 @ v, math.atan2(x0 @ v, x0 @ u)])
    W = np.array([1.0 / s**2 for _, _, s in rows])
    for _ in range(iterations):
        c, s = math.cos(theta[2]), math.sin(theta[2])
        res, jac = [], []
        for a, w, _ in rows:
            if a is None:
                pred, dpsi = theta[:2], np.zeros(2)
            else:
                pred = theta[:2] + np.array([c * a[0] - s * a[1], s * a[0] + c * a[1]])
                dpsi = np.array([-s * a[0] - c * a[1], c * a[0] - s * a[1]])
            res.append(w - pred)
            jac.append(np.column_stack([np.eye(2), dpsi]))
        r, J = np.concatenate(res), np.vstack(jac)
        Wd = np.repeat(W, 2)
        H = J.T @ (Wd[:, None] * J)
        step = np.linalg.solve(H, J.T @ (Wd * r))
        theta = theta + step
        if float(np.abs(step).max()) < 1e-12:
            break
    psi = float(theta[2])
    R = _base_rotation(psi, u, v, z)
    p = theta[0] * u + theta[1] * v + float(p0 @ z) * z
    cov_uv = np.linalg.inv(H)
    rot = np.eye(3)  # (b_u, b_v) -> the base's (x, y): rotate by -psi
    rot[:2, :2] = [[math.cos(psi), math.sin(psi)], [-math.sin(psi), math.cos(psi)]]
    return BasePose(R, p, rot @ cov_uv @ rot.T)


def base_error_in_q(true_base: tuple[float, float, float], believed: tuple[float, float, float],
                    q0: tuple[float, float], kinematics: tuple[float, float]) -> tuple[float, float]:
    """What a believed base pose's error does to the joint angles the camera's points imply, at the
    joint angles ``q0`` [rad]: the least-squares joint change (dq1, dq2) [rad] that explains the
    displacement of the elbow and end effector in the believed base frame (both poses (x, y,
    heading) [m, m, rad] in one frame, e.g. the task frame)."""
    pts = _arm_points(q0, kinematics)
    l1, l2 = kinematics
    s1, c1, s12, c12 = trig(q0[0], q0[1])
    J = np.array([[-l1 * s1, 0.0], [l1 * c1, 0.0],
                  [-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    (x, y, h), (xb, yb, hb) = true_base, believed
    d = []
    for a in (pts["elbow"], pts["ee"]):
        world = np.array([x, y]) + np.array([[math.cos(h), -math.sin(h)], [math.sin(h), math.cos(h)]]) @ a
        rel = world - np.array([xb, yb])
        seen = np.array([[math.cos(hb), math.sin(hb)], [-math.sin(hb), math.cos(hb)]]) @ rel
        d.append(seen - a)
    dq = np.linalg.lstsq(J, np.concatenate(d), rcond=None)[0]
    return float(dq[0]), float(dq[1])
