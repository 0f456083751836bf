"""Estimators: from delivered measurements to the :class:`~visionsync.measurements.ArmState` a
controller acts on (pass-through of joint sensors; Kalman filters for late, missing camera points;
the dynamics filter of the joint state), peers on the replay history of
:mod:`visionsync.estimation.replay` and the fallback policy of :mod:`visionsync.estimation.lost`.
"""

from visionsync.estimation.arm import CameraArmEstimator, joints_from_points
from visionsync.estimation.base import Estimator, PassThrough
from visionsync.estimation.baseline import FiniteDifferenceLowPass
from visionsync.estimation.dynamics_arm import DynamicsArmEstimator
from visionsync.estimation.fused import FusedKalman
from visionsync.estimation.kalman import PointFilter, PointKalman
from visionsync.estimation.lost import FALLBACKS, LostPoint, LostPolicy
from visionsync.estimation.replay import Counters, PointEstimate, ReplayFilter
from visionsync.geometry.base_pose import BasePose

__all__ = [
    "Estimator",
    "PassThrough",
    "PointKalman",
    "FusedKalman",
    "FiniteDifferenceLowPass",
    "PointEstimate",
    "PointFilter",
    "ReplayFilter",
    "Counters",
    "CameraArmEstimator",
    "DynamicsArmEstimator",
    "LostPolicy",
    "LostPoint",
    "FALLBACKS",
    "BasePose",
    "joints_from_points",
]
