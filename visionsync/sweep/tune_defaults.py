"""The tune's defaults, as ``visionsync tune --help`` shows them (standard library only: the
command line is built before anything heavy is imported)."""

from __future__ import annotations

__all__ = ["BOX_FACTOR", "DEFAULT_PRESET", "DEFAULT_TORQUE_MAX"]

#: Default half-width of the box, as a ratio: each gain within [1/10, 10]x the thesis's.
BOX_FACTOR = 10.0
#: The default base: the camera-loop case of the camera_latency study.
DEFAULT_PRESET = "pot_carry_vision"
#: Default torque bound [N m]: the thesis's Fig. 3.10, "maximum torque applied is less than 100 Nm".
DEFAULT_TORQUE_MAX = 100.0
