"""The markers of a scene, read from the compiled model (the scene is the single source of truth).

Naming contract (written by the scene generator, see ``visionsync/sim/markers.py``): custom text
``aruco_dictionary``; per tracked point ``NAME`` a numeric ``aruco/NAME`` = (id, side [m],
planar flag), a site ``aruco/NAME`` (marker frame: origin at the centre of the visible face,
x right and y up in the marker image, z out of the face), a plate geom ``aruco/NAME``, and the
point's own site ``NAME``; optional colour blob geom and site ``blob/NAME``.
"""

from __future__ import annotations

import colorsys
import logging
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.errors import SceneError
from visionsync.geometry.camera import CameraModel

__all__ = ["MarkerSpec", "BlobSpec", "ArmFrame", "MarkerLayout", "MIN_MARKER_PX"]

log = logging.getLogger(__name__)

#: Smallest black-square side [px] at which ArUco detection is reliable in rendered images
#: (markers under ~18 px were missed often; 4x4 markers need >= ~3 px per cell).
MIN_MARKER_PX = 20.0


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or ""


@dataclass(frozen=True)
class MarkerSpec:
    """One ArUco marker over a tracked point.

    Attributes:
        point: tracked point (its site name), e.g. ``"left/ee"``.
        marker_id: ArUco id in the scene's dictionary.
        side: side of the black square [m].
        site: id of the marker-frame site ``aruco/<point>``.
        point_site: id of the point's site (ground truth and target of the measurement).
        geom: id of the plate geom (for segmentation).
        body: id of the body carrying the marker.
        height: signed distance from the point to the marker face along the face normal [m].
        planar: whether the face stays in one fixed plane as the scene moves.
        plane_point: a point of that plane in the world, shape (3,), [m].
        plane_normal: unit normal of the face in the world, shape (3,) (towards the viewer).
    """

    point: str
    marker_id: int
    side: float
    site: int
    point_site: int
    geom: int
    body: int
    height: float
    planar: bool
    plane_point: NDArray[np.float64]
    plane_normal: NDArray[np.float64]

    def object_corners(self) -> NDArray[np.float64]:
        """Corners in the marker frame, shape (4, 3), [m], in ArUco order (TL, TR, BR, BL)."""
        h = self.side / 2
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def corners_world(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """True corners in the world at the state of ``data``, shape (4, 3), [m]."""
        R = data.site_xmat[self.site].reshape(3, 3)
        return data.site_xpos[self.site] + self.object_corners() @ R.T


@dataclass(frozen=True)
class BlobSpec:
    """A coloured disc over a tracked point (second, simpler detector).

    Attributes:
        point: tracked point name.
        hue: hue of the disc [deg], 0..360.
        radius: disc radius [m].
        site: id of the site at the centre of the disc's face.
        geom: id of the disc geom.
        group: geom group the disc is drawn in.
    """

    point: str
    hue: float
    radius: float
    site: int
    geom: int
    group: int


@dataclass(frozen=True)
class ArmFrame:
    """Plane frame of one arm (x along link 1 at q1 = 0, z = hinge); the scene's description
    gives it (:meth:`~visionsync.perception.markers.MarkerLayout.arm_frame`).

    Attributes:
        prefix: arm prefix.
        R_world_base: orientation of the base frame, shape (3, 3).
    """

    prefix: str
    R_world_base: NDArray[np.float64]


class MarkerLayout:
    """Every marker and blob of a scene, validated.

    Args:
        model: compiled scene.
        data: a state of it (the marker planes are read from it; they do not move).

    Raises:
        SceneError: a marker id used twice, a marker without its site or point, a marker that
            is not directly above its point, or an unknown dictionary.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        mujoco.mj_kinematics(model, data)
        text_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, "aruco_dictionary")
        self.dictionary = ""
        if text_id >= 0:
            adr, size = int(model.text_adr[text_id]), int(model.text_size[text_id])
            self.dictionary = bytes(model.text_data[adr: adr + size]).split(b"\0")[0].decode()
        markers: list[MarkerSpec] = []
        for i in range(model.nnumeric):
            name = _name(model, mujoco.mjtObj.mjOBJ_NUMERIC, i)
            if name.startswith("aruco/"):
                markers.append(self._marker(model, data, name, model.numeric(i).data))
        if markers and not self.dictionary:
            raise SceneError("scene has ArUco markers but no custom text 'aruco_dictionary'")
        seen: dict[int, str] = {}
        for mk in markers:
            if mk.marker_id in seen:
                raise SceneError(
                    f"marker id {mk.marker_id} is used twice in the scene: by "
                    f"{seen[mk.marker_id]!r} and {mk.point!r}"
                )
            seen[mk.marker_id] = mk.point
        self.markers: tuple[MarkerSpec, ...] = tuple(markers)
        #: Orientation of each arm's static base site ``<arm>/base`` in the world, shape (3, 3).
        self.base_rotations: dict[str, NDArray[np.float64]] = {}
        for i in range(model.nsite):
            name = _name(model, mujoco.mjtObj.mjOBJ_SITE, i)
            if name.endswith("/base") and not name.startswith(("aruco/", "blob/")):
                self.base_rotations[name[: -len("/base")]] = data.site_xmat[i].reshape(3, 3).copy()
        self.by_id: dict[int, MarkerSpec] = {m.marker_id: m for m in markers}
        self.by_point: dict[str, MarkerSpec] = {m.point: m for m in markers}
        self.blobs: dict[str, BlobSpec] = {}
        for g in range(model.ngeom):
            name = _name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
            if name.startswith("blob/"):
                point = name[len("blob/"):]
                site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
                if site < 0:
                    raise SceneError(f"blob geom {name!r} has no site {name!r}")
                mat = int(model.geom_matid[g])
                rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
                r, gg, b = (float(c) for c in rgba[:3])
                hue = colorsys.rgb_to_hsv(r, gg, b)[0] * 360.0
                self.blobs[point] = BlobSpec(point, hue, float(model.geom_size[g, 0]), site, g,
                                             int(model.geom_group[g]))

    @staticmethod
    def _marker(
        model: mujoco.MjModel, data: mujoco.MjData, name: str, values: NDArray[np.float64]
    ) -> MarkerSpec:
        point = name[len("aruco/"):]
        if len(values) < 2:
            raise SceneError(f"numeric {name!r} must hold (id, side [m][, planar])")
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        point_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, point)
        geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if site < 0 or point_site < 0 or geom < 0:
            raise SceneError(f"marker {name!r} needs a site {name!r}, a geom {name!r} and a site "
                             f"{point!r} in the scene")
        if model.site_bodyid[site] != model.site_bodyid[point_site]:
            raise SceneError(f"marker {name!r} and site {point!r} must be on the same body")
        R = data.site_xmat[site].reshape(3, 3)
        offset = R.T @ (data.site_xpos[site] - data.site_xpos[point_site])
        if np.hypot(offset[0], offset[1]) > 1e-6:
            raise SceneError(
                f"marker {name!r} is not directly above its point (in-plane offset "
                f"{1e3 * np.hypot(offset[0], offset[1]):.2f} mm): the plane intersection could "
                "not recover the point"
            )
        planar = bool(values[2]) if len(values) > 2 else False
        return MarkerSpec(
            point=point, marker_id=int(round(values[0])), side=float(values[1]), site=site,
            point_site=point_site, geom=geom, body=int(model.site_bodyid[site]),
            height=float(offset[2]), planar=planar,
            plane_point=data.site_xpos[site].copy(), plane_normal=R[:, 2].copy(),
        )

    @property
    def square_cells(self) -> int:
        """Cells across a marker's black square: data bits + 2 border cells (6 for 4x4 dictionaries)."""
        return int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).markerSize) + 2

    @property
    def points(self) -> list[str]:
        """Tracked point names, in marker-id order."""
        return [m.point for m in sorted(self.markers, key=lambda m: m.marker_id)]

    @property
    def arms(self) -> list[str]:
        """Arm prefixes that have base, elbow and end-effector markers."""
        out = []
        for p in self.points:
            if p.endswith("/ee"):
                prefix = p[: -len("/ee")]
                if f"{prefix}/base" in self.by_point and f"{prefix}/elbow" in self.by_point:
                    out.append(prefix)
        return out

    def arm_frame(self, prefix: str) -> ArmFrame:
        """The plane frame of arm ``prefix``, from its base site."""
        if prefix not in self.base_rotations:
            raise SceneError(
                f"scene has no site {prefix + '/base'!r}; bases: {', '.join(self.base_rotations)}"
            )
        return ArmFrame(prefix, self.base_rotations[prefix])

    def marker_pixels(self, camera: CameraModel, data: mujoco.MjData) -> dict[str, float]:
        """Side of each marker's black square in the image [px] (mean of the 4 edges)."""
        out = {}
        for mk in self.markers:
            uv = camera.project(mk.corners_world(data))
            out[mk.point] = float(np.mean(np.linalg.norm(uv - np.roll(uv, -1, axis=0), axis=1)))
        return out

    def check_pixel_size(
        self, camera: CameraModel, data: mujoco.MjData, min_px: float = MIN_MARKER_PX
    ) -> dict[str, float]:
        """Log a warning for every marker smaller than ``min_px`` in ``camera``; return those.

        The size is computed at the state of ``data`` (projected corners), so the warning
        states the real size at that resolution and distance.
        """
        small = {p: s for p, s in self.marker_pixels(camera, data).items() if s < min_px}
        for point, size in small.items():
            log.warning(
                "marker %r is %.1f px wide in camera %r at %dx%d (< %.0f px): detection will "
                "be unreliable; enlarge the marker or raise the resolution",
                point, size, camera.name, camera.width, camera.height, min_px,
            )
        return small
