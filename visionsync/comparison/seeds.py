"""A comparison over seeds: each run's metrics as the mean over its seeds with every seed kept,
and its facts (status, stop, times) folded so that a run finished only if every seed did.

``compare --seeds N`` runs every run of the comparison with the seeds S .. S + N − 1 (S the
config's ``seed``), at most :data:`MAX_SEEDS`. What a seed changes is what the run draws from it:
a camera's pixel noise (``sensors.NAME.pixel_noise``), the fast sensing mode's detector noise,
a link's or a camera's jitter and losses; a run that draws nothing gives the same numbers on
every seed, and the page says so (:func:`~visionsync.comparison.headline.seeds_text`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from visionsync.errors import ConfigError

__all__ = ["MAX_SEEDS", "check_seeds", "seed_list", "mean_metrics", "fold_facts"]

#: The most seeds a comparison runs (each seed runs every run of the comparison again: 16 runs
#: of the default comparison, 12 of them rendered).
MAX_SEEDS = 10


def check_seeds(seeds: object, option: str = "--seeds") -> int:
    """``seeds`` checked: an integer in 1 .. :data:`MAX_SEEDS`.

    Raises:
        ConfigError: one line naming the option, the bounds and what came.
    """
    text = str(seeds).strip()
    n: int | None = None
    if not isinstance(seeds, bool):
        try:
            n = int(text)  # "2.5", "two", "" are not integers
        except ValueError:
            n = None
    if n is None or not 1 <= n <= MAX_SEEDS:
        raise ConfigError(f"{option} {text!r}: expected an integer from 1 to {MAX_SEEDS} (each seed runs "
                          "every run of the comparison again)")
    return n


def seed_list(first: int, n: int) -> list[int]:
    """The seeds of a comparison: ``first`` .. ``first + n − 1``."""
    return list(range(first, first + n))


def mean_metrics(per_seed: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """Each metric's mean over the seeds that have it, in the order they name them; a value that
    is not finite on a seed (a diverged run's overflow) stays that value."""
    names = list(dict.fromkeys(n for m in per_seed for n in m))
    out: dict[str, float] = {}
    for n in names:
        vals = [float(m[n]) for m in per_seed if n in m and m[n] is not None]
        bad = [v for v in vals if not math.isfinite(v)]
        out[n] = bad[0] if bad else (math.fsum(vals) / len(vals) if vals else math.nan)
    return out


def fold_facts(per_seed: Sequence[Mapping[str, Any]], seeds: Sequence[int]) -> dict[str, Any]:
    """One run's facts over its seeds: the status, message and stop of the first seed that did
    not finish ("ok" when every seed did), the wall times summed, the least ``t_end``, the first
    seed's base error and lost points; with more than one seed, ``seeds`` lists each seed's
    ``seed``, ``status``, ``message``, ``t_end``, ``wall_s`` and ``stop``."""
    if len(per_seed) == 1:
        return dict(per_seed[0])
    bad = next((f for f in per_seed if f["status"] != "ok"), None)
    first = per_seed[0]
    out: dict[str, Any] = {"status": (bad or first)["status"], "message": (bad or first).get("message", ""),
                           "wall_s": round(sum(float(f.get("wall_s", 0.0)) for f in per_seed), 3)}
    ends = [f["t_end"] for f in per_seed if f.get("t_end") is not None]
    if ends:
        out["t_end"] = min(ends)
    for key in ("lost_points", "base_error"):
        if key in first:
            out[key] = first[key]
    if bad is not None and bad.get("stop") is not None:
        out["stop"] = bad["stop"]
    out["seeds"] = [{"seed": s, **{k: f.get(k) for k in ("status", "message", "t_end", "wall_s", "stop")}}
                    for s, f in zip(seeds, per_seed)]
    return out
