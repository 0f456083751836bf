"""Simulated cameras that read the simulator: headless offscreen rendering, through an ideal
or a distorting lens."""
