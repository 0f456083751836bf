"""Camera geometry: the pinhole model of a MuJoCo camera (OpenCV convention), lens distortion, rotations."""
