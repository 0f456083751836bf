"""A camera's optics by default, and their bounds: what ``[[sensors]]``, ``vision-check`` and
``calibrate`` render with unless told otherwise (chosen on rendered loop frames,
docs/camera_loop.md "Rendering"). A module of its own, importing nothing, so that the command line
states them without loading the configuration's numerical stack."""

__all__ = ["CAMERA_MULTISAMPLE", "CAMERA_BLUR_PX", "MAX_MULTISAMPLE", "MAX_BLUR_PX"]

#: Offscreen samples per pixel: none (a machine-vision sensor has optics, not multisampling).
CAMERA_MULTISAMPLE = 0
#: 1-sigma of the lens's Gaussian point-spread function [px].
CAMERA_BLUR_PX = 0.5
MAX_MULTISAMPLE = 16
MAX_BLUR_PX = 5.0
