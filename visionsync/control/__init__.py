"""Decentralized adaptive (synchronous) sliding controllers; no MuJoCo or OpenCV here."""
