"""Sensors of the loop: joint sensors (ideal, encoders) and cameras (render + perception),
behind one protocol."""
