"""Experiments: the loop that wires plant, sensors, estimators and controllers (setup, the camera
loop, the plant seam, the tick, runner and its C twin), the recorder, metrics and run folders."""
