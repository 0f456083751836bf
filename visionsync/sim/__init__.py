"""The MuJoCo plant and the scenes it runs."""

from visionsync.sim.plant import ArmHandle, Plant, available_scenes, resolve_scene_path
from visionsync.sim.scenes import SCENES, build_all

__all__ = ["ArmHandle", "Plant", "available_scenes", "resolve_scene_path", "SCENES", "build_all"]
