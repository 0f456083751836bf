"""``visionsync calibrate``: calibrate a scene camera from rendered views and score it against the truth."""
