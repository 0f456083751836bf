"""The MuJoCo scene (the physics the plant seam steps), its read-only view, and the scenes shipped."""

from visionsync.sim.scene import ArmHandle, Scene, available_scenes, resolve_scene_path
from visionsync.sim.scenes import SCENES, build_all

__all__ = ["ArmHandle", "Scene", "available_scenes", "resolve_scene_path", "SCENES", "build_all"]
