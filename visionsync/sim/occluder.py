"""An occluder that crosses a camera's view: the scene's mocap plate moved onto a line of sight.

The scenes carry a dark plate on a mocap body ``occluder`` (geom ``occluder``, no contacts), parked
out of every camera's view (:data:`~visionsync.sim.scenes.OCCLUDER_PARK`). During
[``start``, ``start`` + ``duration``) :meth:`Occluder.update` puts it between the chosen camera and
the blocked points, every call:

* on the ray from the camera centre c to the centroid of the blocked markers' faces, ``distance``
  metres from c, facing the camera (plate normal along that ray, u);
* turned about u so that its long side lies along the points' spread as the camera sees it;
* covering each marker plate with ``margin`` to spare: a face point f whose plate has half-diagonal
  r maps to the plate's plane at scale s = distance / ((f - c) · u), as a disc of radius
  s (r + margin) — exact for a plate facing the camera, conservative for a tilted one.

The plate's size is fixed by the scene (the model is never changed, so renderers that render from a
copy of it, like the distorting one, see the same plate); when the spread needs more than the
plate at ``distance``, the plate comes closer to the camera by the factor needed (all images on
the plate's plane scale with its distance), logged once.
Outside the interval it is parked. The physics never sees it.
"""

from __future__ import annotations

import logging
import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import OccluderConfig
from visionsync.errors import ConfigError, SceneError
from visionsync.geometry.camera import camera_id
from visionsync.sim.plant import Plant

__all__ = ["Occluder", "OCCLUDER_MARGIN"]

log = logging.getLogger(__name__)

#: Clearance around each blocked marker plate, at the marker's depth [m].
OCCLUDER_MARGIN = 0.02


class Occluder:
    """Moves the scene's occluder onto the line of sight of ``cfg.camera`` during the occlusion.

    Args:
        plant: the running plant (its ``data.mocap_pos`` / ``mocap_quat`` are written).
        cfg: camera, start [s], duration [s], blocked points (empty: every arm's ``ee``) and
            distance from the camera [m].
        margin: clearance around each blocked marker plate at its depth [m].

    Raises:
        SceneError: the scene has no mocap body ``occluder`` with a geom ``occluder``.
        ConfigError: unknown camera or blocked point (the valid ones listed), or ``distance`` not
            in front of the blocked points at the current state.
    """

    def __init__(self, plant: Plant, cfg: OccluderConfig, margin: float = OCCLUDER_MARGIN) -> None:
        m = plant.model
        self.plant = plant
        self.cfg = cfg
        self.margin = float(margin)
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "occluder")
        geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "occluder")
        if body < 0 or geom < 0 or int(m.body_mocapid[body]) < 0:
            raise SceneError(
                f"scene {plant.path.name!r} has no occluder: it needs a mocap body 'occluder' with a "
                "geom 'occluder' (the generated scenes have one: `visionsync scenes --build`)"
            )
        self.geom = int(geom)
        self._mocap = int(m.body_mocapid[body])
        try:
            self.camera = camera_id(m, cfg.camera)
        except ConfigError as exc:
            raise ConfigError(f"occluder.camera: {exc}") from None
        self.points = tuple(cfg.blocks) or tuple(f"{arm}/ee" for arm in plant.arms)
        if not self.points:
            raise ConfigError("occluder.blocks: no point to block (the run has no arm)")
        faces, radii = [], []
        for p in self.points:
            site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"aruco/{p}")
            plate = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"aruco/{p}")
            if site < 0 or plate < 0:
                markers = sorted(
                    n[len("aruco/"):] for i in range(m.nsite)
                    if (n := mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) or "").startswith("aruco/")
                )
                raise ConfigError(f"occluder.blocks: no marker {p!r} in the scene; markers: "
                                  f"{', '.join(markers) or 'none'}")
            faces.append(site)
            radii.append(float(np.hypot(*m.geom_size[plate][:2])))
        self._faces = np.array(faces)
        self._radii = np.array(radii)
        self.half_size = m.geom_size[self.geom][:2].astype(float).copy()
        self.park_pos = m.body_pos[body].astype(float).copy()
        self.park_quat = m.body_quat[body].astype(float).copy()
        self.distance_used = float(cfg.distance)
        self._closer_logged = False
        self._parked = False
        mujoco.mj_kinematics(m, plant.data)
        rng = self._ranges(plant.data)
        if not cfg.distance < rng.min():
            raise ConfigError(
                f"occluder.distance = {cfg.distance:g} m is not in front of the blocked points: "
                f"{', '.join(self.points)} lie {rng.min():.3g} m from camera {cfg.camera!r}"
            )
        self.park()

    # ----------------------------------------------------------------- state
    def active(self, t: float) -> bool:
        """Whether the occluder blocks at time ``t`` [s]: ``start <= t < start + duration``."""
        return self.cfg.start <= t < self.cfg.start + self.cfg.duration

    def update(self, t: float) -> None:
        """Place the occluder for time ``t`` [s] (on the line of sight, or parked)."""
        if self.active(t):
            self._block()
        elif not self._parked:
            self.park()

    def park(self) -> None:
        """Move the occluder to its parking pose (out of every camera's view)."""
        d = self.plant.data
        d.mocap_pos[self._mocap] = self.park_pos
        d.mocap_quat[self._mocap] = self.park_quat
        self._parked = True

    # ----------------------------------------------------------------- geometry
    def _ranges(self, data: mujoco.MjData) -> NDArray[np.float64]:
        c = data.cam_xpos[self.camera]
        f = data.site_xpos[self._faces]
        u = f.mean(axis=0) - c
        u /= np.linalg.norm(u)
        return np.asarray((f - c) @ u)

    def pose(self, data: mujoco.MjData) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """Where the plate goes for the state of ``data``: (centre (3,) [m], orientation (3, 3)
        whose columns are the plate's x, y and normal axes, distance from the camera [m])."""
        c = data.cam_xpos[self.camera].copy()
        cam_x = data.cam_xmat[self.camera].reshape(3, 3)[:, 0]
        f = data.site_xpos[self._faces]
        u = f.mean(axis=0) - c
        u /= np.linalg.norm(u)
        depth = (f - c) @ u
        d0 = min(self.cfg.distance, 0.5 * float(depth.min()))  # never behind the markers
        scale = d0 / depth  # image of each marker on the plate's plane, per unit length
        q = c + scale[:, None] * (f - c)  # the face points on the plate's plane
        centre = c + d0 * u
        ex = cam_x - (cam_x @ u) * u
        ex /= np.linalg.norm(ex)
        ey = np.cross(u, ex)
        local = np.column_stack([(q - centre) @ ex, (q - centre) @ ey])
        if len(local) > 1:
            spread = local - local.mean(axis=0)
            if float(np.abs(spread).max()) > 1e-9:
                _, _, vt = np.linalg.svd(spread, full_matrices=False)
                ang = math.atan2(vt[0, 1], vt[0, 0])
                ex, ey = (math.cos(ang) * ex + math.sin(ang) * ey,
                          -math.sin(ang) * ex + math.cos(ang) * ey)
                local = np.column_stack([(q - centre) @ ex, (q - centre) @ ey])
        r = scale * (self._radii + self.margin)
        need = np.array([np.max(np.abs(local[:, 0]) + r), np.max(np.abs(local[:, 1]) + r)])
        k = float(np.max(need / self.half_size))
        dist = d0 / k if k > 1.0 else d0
        if k > 1.0 and not self._closer_logged:
            log.info("occluder: the plate (%.3g x %.3g m) covers %s from camera %r only %.3g m in "
                     "front of it (configured %.3g m)", *(2 * self.half_size), ", ".join(self.points),
                     self.cfg.camera, dist, self.cfg.distance)
            self._closer_logged = True
        R = np.column_stack([ex, ey, np.cross(ex, ey)])
        return c + dist * u, R, dist

    def _block(self) -> None:
        d = self.plant.data
        centre, R, dist = self.pose(d)
        self.distance_used = dist
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.reshape(-1))
        d.mocap_pos[self._mocap] = centre
        d.mocap_quat[self._mocap] = quat
        self._parked = False
