"""Estimators: from delivered measurements to the :class:`~visionsync.measurements.ArmState` a
controller acts on (pass-through of joint sensors; Kalman filters for late, missing camera points).
"""

from visionsync.estimation.base import Estimator, PassThrough

__all__ = ["Estimator", "PassThrough"]
