"""Sensors: encoders, simulated cameras, marker detection, calibration and estimation."""
