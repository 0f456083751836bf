"""Perception: from images and a camera model to world-frame points (ArUco, blobs, plane intersection,
PnP, fusion, joint angles from markers). Never reads the simulator's state."""
