"""Camera calibration: ChArUco boards, view planning, intrinsics, extrinsics, calibration files."""
