"""What the comparison may conclude: a declared ranking, what synchronization buys and costs, and
each claim checked on every seed.

* **The criterion** (:data:`~visionsync.comparison.rows.CRITERION`): the RMS
  synchronization error over the steady part (t ≥ the declared boundary) of the finished
  synchronized runs of real feedback with the grasp held (``ideal``, the true state, is the
  reference, not a contender). :func:`rank` orders the contenders by its mean over the seeds and
  names a winner only where the margin to the next exceeds the spread across the seeds (each
  run's max − min, the larger of the two) and :data:`TIE_SHARE` of the winner's value; otherwise
  the first are tied.
* **What synchronization buys** (:func:`gains`): nosync / sync of the criterion for each column
  whose two runs finished, and on how many seeds nosync > sync.
* **What it costs** (:func:`costs`): every metric of :data:`COSTS` that the synchronized run has
  worse than the run without, by more than the spread of either across the seeds and than
  :data:`COST_SHARE` of the value without.
* **Claims** (:func:`claims`): each comparative statement with the number of seeds it holds on.

Everything is computed from rows; a test builds rows for each case.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from visionsync.comparison.rows import CRITERION, RunRow, finished_pairs

__all__ = ["Ranking", "rank", "Gain", "gains", "Cost", "costs", "COSTS", "Claim", "claims", "TIE_SHARE",
           "COST_SHARE", "contenders", "per_seed_less"]

#: A margin below this share of the winner's criterion is a tie whatever the seeds say (one seed
#: measures no spread; the display shows two significant digits).
TIE_SHARE = 0.01
#: A worsening below this share of the value without synchronization is no cost.
COST_SHARE = 0.05
#: The metrics whose worsening is a cost of synchronization: (name, label, unit, scale, floor in
#: SI units); ``{P}`` is each arm, ``{u}`` the controller's unit (m or deg).
COSTS = (
    ("max_abs_internal_force_steady_N", "peak internal force", "N", 1.0, 0.5),
    ("chatter_tv_Nm_per_s", "chatter (TV of τ)", "N m/s", 1.0, 1.0),
    ("rms_tracking_error_{P}_steady_{u}", "RMS tracking error on the {P} arm", "mm", 1e3, 5e-5),
    ("rms_pot_error_steady_m", "RMS pot error", "mm", 1e3, 5e-5),
    ("rms_torque_{P}_steady_Nm", "RMS joint torque on the {P} arm", "N m", 1.0, 0.05),
)


def contenders(rows: Sequence[RunRow]) -> list[RunRow]:
    """The runs ranked: synchronized, of real feedback, finished on every seed with the grasp
    held, with the criterion measured; by the criterion's mean, least first."""
    out = [r for r in rows if r.run == "sync" and not r.is_reference and not r.variant and r.finished
           and all(v >= 0.5 for v in r.values("grasp_held"))  # held on every seed (or not measured)
           and r.metric(CRITERION) is not None]
    return sorted(out, key=lambda r: r.metric(CRITERION) or 0.0)


def per_seed_less(a: RunRow, b: RunRow, name: str) -> tuple[int, int]:
    """(seeds on which ``a``'s metric is less than ``b``'s, seeds compared): seed by seed, where
    both have a value on every seed."""
    va, vb = a.values(name), b.values(name)
    if len(va) != len(vb) or not va:
        return 0, 0
    return sum(x < y for x, y in zip(va, vb)), len(va)


@dataclass(frozen=True)
class Ranking:
    """The contenders in order, and whether the first wins.

    Attributes:
        order: the contenders, least criterion first (:func:`contenders`).
        winner: the first, where its margin to the second exceeds the threshold, or the only one.
        tied: the contenders within the threshold of the first, the first included (empty with a
            winner, or without contenders).
        margin: the second's criterion minus the first's (None: fewer than two) [m].
        threshold: the larger of the two runs' spread across seeds and :data:`TIE_SHARE` of the
            first's criterion [m].
        spread: the larger of the two runs' spread across the seeds [m].
        holds_on: (seeds on which the first has less criterion than every other contender, seeds).
        reference: the reference's synchronized run, where it finished.
    """

    order: tuple[RunRow, ...]
    winner: RunRow | None
    tied: tuple[RunRow, ...]
    margin: float | None
    threshold: float
    spread: float
    holds_on: tuple[int, int]
    reference: RunRow | None


def rank(rows: Sequence[RunRow]) -> Ranking:
    """The declared ranking of ``rows`` (see the module)."""
    order = contenders(rows)
    ref = next((r for r in rows if r.is_reference and r.run == "sync" and r.finished and not r.variant),
               None)
    if not order:
        return Ranking((), None, (), None, 0.0, 0.0, (0, 0), ref)
    first = order[0]
    c0 = first.metric(CRITERION) or 0.0
    if len(order) == 1:
        return Ranking(tuple(order), first, (), None, 0.0, first.spread(CRITERION),
                       (first.seeds, first.seeds), ref)
    second = order[1]
    margin = (second.metric(CRITERION) or 0.0) - c0
    spread = max(first.spread(CRITERION), second.spread(CRITERION))
    threshold = max(spread, TIE_SHARE * c0)
    wins = [per_seed_less(first, r, CRITERION) for r in order[1:]]
    n = min(w[1] for w in wins)
    held = sum(all(first.values(CRITERION)[i] < r.values(CRITERION)[i] for r in order[1:])
               for i in range(n)) if n else 0
    if margin > threshold:
        return Ranking(tuple(order), first, (), margin, threshold, spread, (held, n), ref)
    tied = tuple(r for r in order if (r.metric(CRITERION) or 0.0) - c0 <= threshold)
    return Ranking(tuple(order), None, tied, margin, threshold, spread, (held, n), ref)


@dataclass(frozen=True)
class Gain:
    """What synchronization buys one column: nosync / sync of a metric (the criterion, and the
    transient peak), and on how many seeds nosync > sync."""

    sync: RunRow
    nosync: RunRow
    metric: str
    ratio: float
    holds_on: tuple[int, int]


def gains(rows: Sequence[RunRow], metric: str = CRITERION) -> list[Gain]:
    """:class:`Gain` of ``metric`` for every column whose two runs finished (real feedback first,
    the reference last)."""
    out = []
    pairs = sorted(finished_pairs(rows), key=lambda p: p[0].is_reference)
    for s, n in pairs:
        a, b = n.metric(metric), s.metric(metric)
        if a is None or b is None or not (a > 0 and b > 0):
            continue
        out.append(Gain(s, n, metric, a / b, per_seed_less(s, n, metric)))
    return out


@dataclass(frozen=True)
class Cost:
    """A metric synchronization makes worse in one column, beyond the seeds' spread.

    Attributes:
        name: the metric (``compare.json``); label: in words; unit, scale: for display.
        delta: sync − nosync (means) [SI]; threshold: what it had to exceed [SI].
        holds_on: (seeds on which sync > nosync, seeds compared).
    """

    name: str
    label: str
    unit: str
    scale: float
    delta: float
    threshold: float
    holds_on: tuple[int, int]


def _cost_names(row: RunRow) -> list[tuple[str, str, str, float, float]]:
    arms = [a.name for a in row.config.arms]
    u = "deg" if row.config.controller.space == "joint" else "m"
    out = []
    for name, label, unit, scale, floor in COSTS:
        if "{P}" in name:
            for P in arms:
                deg = u == "deg"
                out.append((name.format(P=P, u=u), label.format(P=P), "°" if deg else unit,
                            1.0 if deg else scale, 0.01 if deg else floor))
        else:
            out.append((name, label, unit, scale, floor))
    return out


def costs(sync: RunRow, nosync: RunRow) -> list[Cost]:
    """Every metric of :data:`COSTS` worse with synchronization (see the module)."""
    out = []
    for name, label, unit, scale, floor in _cost_names(sync):
        a, b = sync.metric(name), nosync.metric(name)
        if a is None or b is None:
            continue
        threshold = max(sync.spread(name), nosync.spread(name), COST_SHARE * abs(b), floor)
        if a - b > threshold:
            less, n = per_seed_less(nosync, sync, name)
            out.append(Cost(name, label, unit, scale, a - b, threshold, (less, n)))
    return out


@dataclass(frozen=True)
class Claim:
    """A comparative statement and the seeds it holds on.

    Attributes:
        text: the statement.
        held: seeds on which it holds; of: seeds checked (0: not checkable seed by seed).
    """

    text: str
    held: int
    of: int

    @property
    def everywhere(self) -> bool:
        """Whether it holds on every seed checked."""
        return self.of > 0 and self.held == self.of


def claims(rows: Sequence[RunRow], names: dict[str, str]) -> list[Claim]:
    """Every comparative claim of the headline with the seeds it holds on: the ranking, what
    synchronization buys each column, each of its costs."""
    out = []
    r = rank(rows)
    if len(r.order) > 1:
        first = r.order[0]
        out.append(Claim(f"{names[first.column]} has the least steady RMS sync error of the "
                         f"{len(r.order)} contenders", *r.holds_on))
    for g in gains(rows):
        out.append(Claim(f"synchronization cuts {names[g.sync.column]}'s steady RMS sync error", *g.holds_on))
        for c in costs(g.sync, g.nosync):
            out.append(Claim(f"synchronization raises {names[g.sync.column]}'s {c.label}", *c.holds_on))
    return out
