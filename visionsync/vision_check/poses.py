"""Arm poses for the vision checks: sampled over the workspace with every marker in view, and set
on the plant (joint angles, the pot between the grippers, kinematics).
"""

from __future__ import annotations

import math
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.dynamics.arm import PlanarKinematics
from visionsync.errors import ConfigError, TrajectoryError
from visionsync.geometry.camera import CameraModel
from visionsync.perception.markers import MarkerLayout
from visionsync.sim.scene import Scene

__all__ = ["set_pose", "workspace_poses"]


def _place_pot(plant: Scene, arms: list[str]) -> None:
    """Put the pot midway between the first two end effectors (lumped: mocap; coupled: joints)."""
    if not plant.has_pot or len(arms) < 2:
        return
    if plant.pot_mocap >= 0:
        plant.place_lumped_pot(arms[0], arms[1])
        return
    m, d = plant.model, plant.data
    a = plant.site_in_task(plant.arms[arms[0]].sites["ee"])
    b = plant.site_in_task(plant.arms[arms[1]].sites["ee"])
    anchor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pot_anchor")
    o = plant.world_to_task(d.xpos[anchor]) if anchor >= 0 else np.zeros(2)
    mid = 0.5 * (a + b) - o
    yaw = math.atan2(b[1] - a[1], b[0] - a[0])
    for name, value in (("pot_x", mid[0]), ("pot_y", mid[1]), ("pot_yaw", yaw)):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j >= 0:
            d.qpos[m.jnt_qposadr[j]] = value


def set_pose(plant: Scene, pose: dict[str, NDArray[np.float64]]) -> None:
    """Set each arm's joint angles, place the pot, recompute kinematics."""
    for prefix, q in pose.items():
        plant.set_joint_state(prefix, q, np.zeros(2))
    plant.forward()
    _place_pot(plant, list(pose))
    plant.forward()


def workspace_poses(
    plant: Scene, arms: list[str], cameras: list[CameraModel], layout: MarkerLayout,
    rng: np.random.Generator, n: int,
) -> list[dict[str, NDArray[np.float64]]]:
    """``n`` poses: half with the pot on its task path (IK), half random with markers in view.

    Every pose keeps every marker inside every camera's image (10 px margin) so that the
    detection rate measures the detector, not the framing; occlusion is scored separately.
    """
    poses: list[dict[str, NDArray[np.float64]]] = []
    kin = {p: PlanarKinematics(plant.arms[p].params.l1, plant.arms[p].params.l2) for p in arms}
    n_task = n // 2 if plant.has_pot and len(arms) == 2 else 0
    tries = 0
    while len(poses) < n and tries < 200 * n:
        tries += 1
        pose: dict[str, NDArray[np.float64]] = {}
        if len(poses) < n_task:
            # Pot path of sec. 5.2: y0 = 0.4 m, x0 from -0.05 to 0.2 m, grasps at +-0.1 m in x0.
            centre = np.array([rng.uniform(-0.05, 0.2), 0.4 + rng.uniform(-0.03, 0.03)])
            yaw = rng.uniform(-0.15, 0.15)
            offs = {arms[0]: -0.1, arms[1]: 0.1}
            try:
                for p in arms:
                    target = centre + offs[p] * np.array([math.cos(yaw), math.sin(yaw)])
                    x_base = plant.arms[p].from_task(target)
                    elbow: Literal["up", "down"] = "up" if rng.random() < 0.7 else "down"
                    sign = kin[p].elbow_sign(x_base, elbow)
                    pose[p] = kin[p].ik(x_base, sign)
            except TrajectoryError:
                continue
        else:
            for p in arms:
                pose[p] = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-2.6, 2.6)])
        set_pose(plant, pose)
        if all(
            cam.in_image(cam.project(np.vstack([mk.corners_world(plant.data)
                                                for mk in layout.markers])), margin=10).all()
            for cam in cameras
        ):
            poses.append(pose)
    if len(poses) < n:
        raise ConfigError(f"found only {len(poses)} of {n} poses with every marker in view")
    return poses
