"""The box a tune searches: the four gains, the thesis's values, their log map.

Unit coordinates z ∈ [0, 1]^d map to gain = centre × factor^(2 z − 1): z = ½ is the thesis's
value, 0 and 1 the box's ends, equal steps in z equal ratios in gain.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from visionsync.config import ExperimentConfig, to_dict
from visionsync.errors import ConfigError
from visionsync.sweep.keys import display_value, get_key
from visionsync.sweep.tune_defaults import BOX_FACTOR

__all__ = ["GAINS", "THESIS_GAINS", "GAIN_KEYS", "GAIN_LABELS", "BOX_FACTOR", "SearchSpace", "base_gains"]

log = logging.getLogger(__name__)

#: The tuned gains, in the order of the box's coordinates.
GAINS = ("lambda", "k_d", "k_eps", "beta")
#: The case study's gains (sec. 5.2; ``pot_carry`` presets).
THESIS_GAINS: Mapping[str, float] = {"lambda": 10.0, "k_d": 80.0, "k_eps": 10.0, "beta": 75.0}
#: The dotted config key of each gain (a number sets both arms' entries).
GAIN_KEYS: Mapping[str, str] = {
    "lambda": "controller.lambda",
    "k_d": "controller.k_d",
    "k_eps": "controller.coupling.k_eps",
    "beta": "controller.coupling.beta",
}
#: Symbol and unit of each gain.
GAIN_LABELS: Mapping[str, tuple[str, str]] = {
    "lambda": ("Λ", "1/s"),
    "k_d": ("K_d", "N m s"),
    "k_eps": ("K_ε", "N/m"),
    "beta": ("β", "1/s"),
}

@dataclass(frozen=True)
class SearchSpace:
    """The box searched: each gain within [centre / factor, centre × factor], in log space.

    Unit coordinates z ∈ [0, 1]^d map to gain = centre × factor^(2 z − 1): z = ½ is the centre.

    Attributes:
        centre: the gains at the box's centre (the thesis's), by name.
        factor: the box's half-width as a ratio (> 1).
    """

    centre: Mapping[str, float] = field(default_factory=lambda: dict(THESIS_GAINS))
    factor: float = BOX_FACTOR

    def __post_init__(self) -> None:
        if not (math.isfinite(self.factor) and self.factor > 1):
            raise ConfigError(f"the box factor must be a number > 1, got {self.factor}")
        bad = {k: v for k, v in self.centre.items() if not (math.isfinite(v) and v > 0)}
        if bad or not self.centre:
            raise ConfigError(f"the box's centre needs gains > 0, got {dict(self.centre)}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.centre)

    def bounds(self) -> dict[str, tuple[float, float]]:
        """Low and high of each gain."""
        return {k: (c / self.factor, c * self.factor) for k, c in self.centre.items()}

    def decode(self, z: Sequence[float]) -> dict[str, float]:
        """The gains at unit coordinates ``z`` (clipped to the box)."""
        if len(z) != len(self.centre):
            raise ValueError(f"expected {len(self.centre)} coordinates, got {len(z)}")
        return {
            k: c * self.factor ** (2.0 * min(1.0, max(0.0, float(u))) - 1.0)
            for (k, c), u in zip(self.centre.items(), z)
        }

    def encode(self, gains: Mapping[str, float]) -> tuple[float, ...]:
        """The unit coordinates of ``gains`` (ConfigError outside the box)."""
        z = []
        for k, c in self.centre.items():
            g = float(gains[k])
            u = (math.log(g / c) / math.log(self.factor) + 1.0) / 2.0 if g > 0 else -1.0
            if not -1e-12 <= u <= 1 + 1e-12:
                lo, hi = self.bounds()[k]
                raise ConfigError(f"gain {k} = {g:g} is outside the box [{lo:g}, {hi:g}]")
            z.append(min(1.0, max(0.0, u)))
        return tuple(z)


def base_gains(base: ExperimentConfig, space: SearchSpace) -> dict[str, float] | None:
    """The base's own gains when they differ from the box's centre and can be a candidate: one number
    per gain (both arms alike, a diagonal), inside the box; None otherwise (logged)."""
    data = to_dict(base)
    gains = {k: display_value(get_key(data, GAIN_KEYS[k])) for k in space.names}
    if not all(isinstance(v, (int, float)) for v in gains.values()):
        log.info("tune: the base's gains are not one number each (%s); not a candidate", gains)
        return None
    if all(float(v) == space.centre[k] for k, v in gains.items()):
        return None
    try:
        space.encode(gains)
    except ConfigError as exc:
        log.warning("tune: the base's own gains are not a candidate: %s (widen --box)", exc)
        return None
    return {k: float(v) for k, v in gains.items()}
