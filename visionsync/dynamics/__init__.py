"""Planar two-link arm model: kinematics, dynamics and the linear parameterisation Y Θ."""

from visionsync.dynamics.arm import (
    TABLE_3_1,
    TABLE_4_1_ARM2,
    TABLE_5_2,
    ArmParams,
    PlanarArm,
    PlanarKinematics,
)
from visionsync.dynamics.regressor import PLANAR3, PLANAR5, RegressorModel, regressor_model

__all__ = [
    "ArmParams",
    "PlanarArm",
    "PlanarKinematics",
    "RegressorModel",
    "PLANAR3",
    "PLANAR5",
    "regressor_model",
    "TABLE_3_1",
    "TABLE_4_1_ARM2",
    "TABLE_5_2",
]
