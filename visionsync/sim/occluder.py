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
from visionsync.sim.scene import Scene

__all__ = ["Occluder", "OCCLUDER_MARGIN", "OCCLUDER_EVERY"]

log = logging.getLogger(__name__)

#: Clearance around each blocked marker plate, at the marker's depth [m].
OCCLUDER_MARGIN = 0.02
#: While it blocks, the plate is re-placed at most this often [s]: the points move < 1 mm in it
#: at <= 1 m/s, far inside the margin, and a 240 Hz camera's frames are 4.2 ms apart.
OCCLUDER_EVERY = 1e-3


class Occluder:
    """Moves the scene's occluder onto the line of sight of ``cfg.camera`` during the occlusion.

    Args:
        plant: the running plant (its ``data.mocap_pos`` / ``mocap_quat`` are written).
        cfg: camera, start [s], duration [s], blocked points (empty: every arm's ``ee``) and
            distance from the camera [m].
        margin: clearance around each blocked marker plate at its depth [m].
        every: while blocking, re-place the plate at most this often [s] (the runner calls
            :meth:`update` every control tick).

    Raises:
        SceneError: the scene has no mocap body ``occluder`` with a geom ``occluder``.
        ConfigError: unknown camera or blocked point (the valid ones listed), or ``distance`` not
            in front of the blocked points at the current state.
    """

    def __init__(self, plant: Scene, cfg: OccluderConfig, margin: float = OCCLUDER_MARGIN,
                 every: float = OCCLUDER_EVERY) -> None:
        m = plant.model
        self.plant = plant
        self.cfg = cfg
        self.margin = float(margin)
        self.every = float(every)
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
        self._half = tuple(self.half_size.tolist())
        self._radii_list = self._radii.tolist()
        self.park_pos = m.body_pos[body].astype(float).copy()
        self.park_quat = m.body_quat[body].astype(float).copy()
        self.distance_used = float(cfg.distance)
        self._closer_logged = False
        self._parked = False
        self._t_placed: float | None = None  # when the plate was last placed on the line of sight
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
        """Place the occluder for time ``t`` [s]: on the line of sight (re-placed when it enters
        and then every ``every`` seconds), or parked."""
        if self.active(t):
            last = self._t_placed
            if last is None or not 0.0 <= t - last < self.every - 1e-12:  # ticks are sums of floats
                self._block()
                self._t_placed = t
        elif not self._parked:
            self.park()

    def park(self) -> None:
        """Move the occluder to its parking pose (out of every camera's view)."""
        d = self.plant.data
        d.mocap_pos[self._mocap] = self.park_pos
        d.mocap_quat[self._mocap] = self.park_quat
        self._parked = True
        self._t_placed = None

    # ----------------------------------------------------------------- geometry
    def _ranges(self, data: mujoco.MjData) -> NDArray[np.float64]:
        c = data.cam_xpos[self.camera]
        f = data.site_xpos[self._faces]
        u = f.mean(axis=0) - c
        u /= np.linalg.norm(u)
        return np.asarray((f - c) @ u)

    def pose(self, data: mujoco.MjData) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """Where the plate goes for the state of ``data``: (centre (3,) [m], orientation (3, 3)
        whose columns are the plate's x, y and normal axes, distance from the camera [m]).

        Plain floats (a few points; NumPy's per-call overhead made it ~1 ms)."""
        cx, cy, cz = data.cam_xpos[self.camera].tolist()
        m = data.cam_xmat[self.camera].tolist()  # row-major: the camera's x axis is m[0], m[3], m[6]
        rel = [(x - cx, y - cy, z - cz) for x, y, z in data.site_xpos[self._faces].tolist()]
        n = len(rel)
        ux, uy, uz = (sum(r[i] for r in rel) / n for i in range(3))
        norm = math.sqrt(ux * ux + uy * uy + uz * uz)
        ux, uy, uz = ux / norm, uy / norm, uz / norm
        depth = [r[0] * ux + r[1] * uy + r[2] * uz for r in rel]
        d0 = min(self.cfg.distance, 0.5 * min(depth))  # never behind the markers
        scale = [d0 / dp for dp in depth]  # image on the plate's plane per unit length, per marker
        a = m[0] * ux + m[3] * uy + m[6] * uz
        ex = (m[0] - a * ux, m[3] - a * uy, m[6] - a * uz)
        norm = math.sqrt(ex[0] ** 2 + ex[1] ** 2 + ex[2] ** 2)
        ex = (ex[0] / norm, ex[1] / norm, ex[2] / norm)
        ey = (uy * ex[2] - uz * ex[1], uz * ex[0] - ux * ex[2], ux * ex[1] - uy * ex[0])  # u x ex
        # Face points on the plate's plane, relative to its centre c + d0 u (u-component zero).
        pa = [s * (r[0] * ex[0] + r[1] * ex[1] + r[2] * ex[2]) for s, r in zip(scale, rel)]
        pb = [s * (r[0] * ey[0] + r[1] * ey[1] + r[2] * ey[2]) for s, r in zip(scale, rel)]
        if n > 1:  # long side along the principal axis of the spread: 0.5 atan2(2 Sab, Saa - Sbb)
            ma, mb = sum(pa) / n, sum(pb) / n
            saa = sum((v - ma) ** 2 for v in pa)
            sbb = sum((v - mb) ** 2 for v in pb)
            sab = sum((va - ma) * (vb - mb) for va, vb in zip(pa, pb))
            if saa + sbb > 1e-18:
                ang = 0.5 * math.atan2(2.0 * sab, saa - sbb)
                co, si = math.cos(ang), math.sin(ang)
                ex, ey = (tuple(co * p + si * q for p, q in zip(ex, ey)),
                          tuple(co * q - si * p for p, q in zip(ex, ey)))
                pa, pb = ([co * va + si * vb for va, vb in zip(pa, pb)],
                          [co * vb - si * va for va, vb in zip(pa, pb)])
        rad = [s * (r + self.margin) for s, r in zip(scale, self._radii_list)]
        need_a = max(abs(v) + r for v, r in zip(pa, rad))
        need_b = max(abs(v) + r for v, r in zip(pb, rad))
        k = max(need_a / self._half[0], need_b / self._half[1])
        dist = d0 / k if k > 1.0 else d0
        if k > 1.0 and not self._closer_logged:
            log.info("occluder: the plate (%.3g x %.3g m) covers %s from camera %r only %.3g m in "
                     "front of it (configured %.3g m)", 2 * self._half[0], 2 * self._half[1],
                     ", ".join(self.points), self.cfg.camera, dist, self.cfg.distance)
            self._closer_logged = True
        centre = np.array([cx + dist * ux, cy + dist * uy, cz + dist * uz])
        R = np.array([[ex[0], ey[0], ux], [ex[1], ey[1], uy], [ex[2], ey[2], uz]])
        return centre, R, dist

    def _block(self) -> None:
        d = self.plant.data
        centre, R, dist = self.pose(d)
        self.distance_used = dist
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.reshape(-1))
        d.mocap_pos[self._mocap] = centre
        d.mocap_quat[self._mocap] = quat
        self._parked = False
