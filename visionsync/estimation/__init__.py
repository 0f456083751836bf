"""Estimators: from delivered measurements to the :class:`~visionsync.measurements.ArmState` a
controller acts on (pass-through of joint sensors; Kalman filters for late, missing camera points).
"""

from visionsync.estimation.arm import BasePose, CameraArmEstimator, joints_from_points
from visionsync.estimation.base import Estimator, PassThrough
from visionsync.estimation.baseline import FiniteDifferenceLowPass
from visionsync.estimation.fused import FusedKalman
from visionsync.estimation.kalman import Counters, PointEstimate, PointFilter, PointKalman

__all__ = [
    "Estimator",
    "PassThrough",
    "PointKalman",
    "FusedKalman",
    "FiniteDifferenceLowPass",
    "PointEstimate",
    "PointFilter",
    "Counters",
    "CameraArmEstimator",
    "BasePose",
    "joints_from_points",
]
