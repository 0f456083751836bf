"""Experiments: the runner that wires plant, sensors and controllers; metrics, plots, results."""
