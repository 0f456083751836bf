"""The believed pose of an arm's base in the world: what start-up measures and an estimator maps by.

Shared by the parts that find a base (the cameras at start-up, :mod:`visionsync.sensors.startup`)
and those that use one (the arm estimators of :mod:`visionsync.estimation`), so that neither
imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.errors import ConfigError

__all__ = ["BasePose", "base_pose_of"]


@dataclass(frozen=True, eq=False)
class BasePose:
    """The believed pose of an arm's base in the world.

    Attributes:
        R_world_base: orientation, shape (3, 3), a rotation (checked to 1e-6).
        p_world_base: origin, shape (3,), [m].
        cov: covariance of its planar pose (x, y along the first two axes of R_world_base [m], the
            heading about its z [rad]), shape (3, 3); None where unknown (hand-measured).
    """

    R_world_base: NDArray[np.float64]
    p_world_base: NDArray[np.float64]
    cov: NDArray[np.float64] | None = None
    _Rt: NDArray[np.float64] = field(init=False, repr=False)  # first two rows of R^T, (2, 3)

    def __post_init__(self) -> None:
        R = np.array(self.R_world_base, dtype=float)
        p = np.array(self.p_world_base, dtype=float)
        if R.shape != (3, 3) or p.shape != (3,):
            raise ConfigError(f"base pose needs R (3, 3) and p (3,), got {R.shape} and {p.shape}")
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if not (err < 1e-6 and np.linalg.det(R) > 0):
            raise ConfigError(
                f"R_world_base is not a rotation (|R^T R - I| = {err:.3g}, det {np.linalg.det(R):.3g})"
            )
        R.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "R_world_base", R)
        object.__setattr__(self, "p_world_base", p)
        object.__setattr__(self, "_Rt", np.ascontiguousarray(R.T[:2]))

    def to_base(self, p_world: ArrayLike) -> NDArray[np.float64]:
        """The planar base-frame coordinates of a world point, shape (2,), [m]."""
        return self._Rt @ (np.asarray(p_world, dtype=float) - self.p_world_base)


def base_pose_of(value: BasePose | tuple[ArrayLike, ArrayLike]) -> BasePose:
    """``value`` itself, or the :class:`BasePose` of a pair (R_world_base, p_world_base)."""
    if isinstance(value, BasePose):
        return value
    R, p = value
    return BasePose(np.asarray(R, dtype=float), np.asarray(p, dtype=float))
