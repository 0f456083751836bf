"""Gain tuning: the gains (Λ, K_d, K_ε, β) of least max synchronization error at a stated latency.

The search (:func:`run_tune`) varies the four gains of both arms alike, in log space, within a box
of ``factor``× around the thesis's case-study gains (Λ = 10 1/s, K_d = 80 N m s, K_ε = 10 N/m,
β = 75 1/s; each within [1/10, 10]× by default). A candidate is run on the sweep's task
(:func:`visionsync.sweep.task.run_case`) once per seed; its objective is the worst
``max_abs_sync_error_m`` over the seeds. It is *infeasible* — never chosen, whatever its error —
when any seed's run does not finish ``ok`` (it diverged, or stopped) or its peak torque
(``peak_torque[_P]_{j}_Nm``, every arm and joint) exceeds the torque bound.

Search, in the box's unit coordinates z ∈ [0, 1]⁴ (z = ½ is the thesis):

1. the thesis's gains (candidate 0: the result is never worse than them), the base's own gains
   when they differ and lie in the box (candidate 1: a known-feasible start), and a scrambled Sobol'
   screen of the box (``scipy.stats.qmc``, seeded), 2^⌊log₂(budget/2)⌋ points, in one batch; while
   no candidate is feasible, the next points of the same sequence, as many again each time, until
   the budget is spent;
2. a compass search from the best feasible candidate: all 2 × 4 points ± ``step`` along each axis
   in one batch (the pool runs them at once, which Nelder–Mead's one-point-at-a-time steps would
   not let it do, and an infeasible point is simply not an improvement); move to the best strict
   improvement, else halve the step; from :data:`INITIAL_STEP` (half a decade) down to
   :data:`MIN_STEP` (about 7 % in gain), until the budget of candidates is spent.

Every batch runs on one local pool held open for the whole tune (a spawned worker's start-up is
paid once). Same base, conditions and ``seed`` give the same evaluations bit for bit, whatever ran
them: the runs are deterministic, and the search reads their results by key, not by arrival.

Margin to instability (:func:`latency_margins`): the largest latency at which every seed's run
still finishes ``ok`` (stability only, not the torque bound), by k-section (:func:`boundaries`)
over the bracket [0, min(max(4 L, 0.2 s), duration / 2)] to :data:`MARGIN_RESOLUTION_S`, assuming
one boundary (the first failure found bounds it); the margin is that latency − L.
"""

from __future__ import annotations

import copy
import logging
import math
import sys
import time
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, NamedTuple

from visionsync.config import ExperimentConfig, from_dict, to_dict
from visionsync.errors import ConfigError
from visionsync.presets import load_preset
from visionsync.signals import worker_pool
from visionsync.sweep.backends import Backend, LocalBackend, OnRow, make_backend
from visionsync.sweep.keys import set_key
from visionsync.sweep.spec import MAX_CASES
from visionsync.sweep.task import CaseJob, Task, prepare_environment, quiet_worker, run_case
from visionsync.sweep.tune_box import (
    BOX_FACTOR,
    GAIN_KEYS,
    GAIN_LABELS,
    GAINS,
    THESIS_GAINS,
    SearchSpace,
    base_gains,
)
from visionsync.sweep.tune_defaults import DEFAULT_PRESET, DEFAULT_TORQUE_MAX
from visionsync.sweep.tune_margin import (
    MARGIN_BATCH,
    MARGIN_RESOLUTION_S,
    Margin,
    boundaries,
    margin_top,
)

__all__ = [
    # the search (this module)
    "METRIC",
    "OBJECT_METRIC",
    "DEFAULT_TORQUE_MAX",
    "INITIAL_STEP",
    "MIN_STEP",
    "DEFAULT_PRESET",
    "Conditions",
    "Evaluation",
    "TuneResult",
    "HeldPool",
    "default_base",
    "camera_loop",
    "base_latency",
    "apply_conditions",
    "peak_torque",
    "judge",
    "best_of",
    "screen_size",
    "latency_margins",
    "run_tune",
    # the box (tune_box) and the margin (tune_margin), used here
    "GAINS",
    "THESIS_GAINS",
    "GAIN_KEYS",
    "GAIN_LABELS",
    "BOX_FACTOR",
    "SearchSpace",
    "base_gains",
    "MARGIN_RESOLUTION_S",
    "Margin",
    "boundaries",
    "margin_top",
]

log = logging.getLogger(__name__)

#: The objective (worst over the seeds) [m].
METRIC = "max_abs_sync_error_m"
#: The pot's max position error (reported; bounded with ``object_max``) [m].
OBJECT_METRIC = "max_abs_object_error_m"
#: First step of the compass search, in unit coordinates (0.25 of the box: half a decade at 10×).
INITIAL_STEP = 0.25
#: The compass search stops below this step (1/64 of the box: 2 decades / 64, about 7 % in gain).
MIN_STEP = 1.0 / 64.0
DEFAULT_OVERRIDES: Mapping[str, Any] = {"scene": "pot_carry_vertical", "sensors.side.sensing": "fast"}


def default_base() -> ExperimentConfig:
    """``pot_carry_vision`` on the lumped scene with the fast camera: feedback ``vision`` (the
    camera-only Kalman filter predicted to the control time), the 60 Hz ``side`` camera."""
    data = to_dict(load_preset(DEFAULT_PRESET))
    for key, value in DEFAULT_OVERRIDES.items():
        set_key(data, key, value)
    return from_dict(ExperimentConfig, data)


@dataclass(frozen=True)
class Conditions:
    """What the gains are tuned for.

    Attributes:
        latency: every loop camera's latency (a base whose feedback is not through cameras:
            ``feedback.latency``) [s].
        noise: the cameras' ``pixel_noise`` [grey levels]; None: the base's.
        delay: the link's one-way delay [s]; None: the base's.
        torque_max: the torque bound [N m].
        object_max: a bound on the pot's max position error (``max_abs_object_error_m``) [m]; None:
            none (the search then may trade the carry's tracking for synchronization).
        seeds: the run seeds every candidate is run with.
    """

    latency: float
    noise: float | None = None
    delay: float | None = None
    torque_max: float = DEFAULT_TORQUE_MAX
    object_max: float | None = None
    seeds: tuple[int, ...] = (0,)

    def __post_init__(self) -> None:
        for name in ("latency", "noise", "delay"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {v}")
        if not (math.isfinite(self.torque_max) and self.torque_max > 0):
            raise ConfigError(f"torque_max must be a finite number > 0, got {self.torque_max}")
        if self.object_max is not None and not (math.isfinite(self.object_max) and self.object_max > 0):
            raise ConfigError(f"object_max must be a finite number > 0, got {self.object_max}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"seeds must be distinct and at least one, got {list(self.seeds)}")


def camera_loop(cfg: ExperimentConfig) -> bool:
    """Whether the base's loop goes through cameras (their latency is the loop's)."""
    return cfg.has_cameras


def base_latency(cfg: ExperimentConfig) -> float:
    """The base's own latency: its first loop camera's, else its joint sensors' [s]."""
    joint = cfg.joint_sensor
    return cfg.cameras[0].latency if camera_loop(cfg) or joint is None else joint.latency


def _set_latency(data: dict[str, Any], cameras: bool, latency: float) -> None:
    for sensor in data["sensors"]:  # the cameras' latency, or the joint sensor's without cameras
        if (sensor["kind"] == "camera") == cameras:
            sensor["latency"] = latency


def apply_conditions(base: ExperimentConfig, cond: Conditions) -> dict[str, Any]:
    """The base as a config mapping under ``cond``, with the thesis's gains; checked (ConfigError).

    Refused: a base without the cross coupling (there is no K_ε, β to tune), noise for a base
    without loop cameras, and any value the config's own checks refuse.
    """
    if base.controller.coupling.kind != "cross" or len(base.arms) != 2:
        raise ConfigError(
            "tune searches the synchronous controller's gains: the base needs two arms and "
            f"controller.coupling.kind = 'cross' (it has {len(base.arms)} arm(s), "
            f"{base.controller.coupling.kind!r})"
        )
    cameras = camera_loop(base)
    if cond.noise is not None and not cameras:
        raise ConfigError(
            f"--noise sets the loop cameras' pixel_noise: the base's [[sensors]] "
            f"({', '.join(repr(s.name) for s in base.sensors)}) has none"
        )
    data = to_dict(base)
    _set_latency(data, cameras, cond.latency)
    if cond.noise is not None:
        for sensor in data["sensors"]:
            if sensor["kind"] == "camera":
                sensor["pixel_noise"] = cond.noise
    if cond.delay is not None:
        set_key(data, "link.delay", cond.delay)
    for k, v in THESIS_GAINS.items():
        set_key(data, GAIN_KEYS[k], v)
    from_dict(ExperimentConfig, data)  # every check of the config, before any work
    return data


class Evaluation(NamedTuple):
    """One candidate, run once per seed.

    Attributes:
        number: its place in the tune's evaluations (0 is the thesis's gains).
        phase: ``"thesis"``, ``"base"`` (the base's own gains), ``"screen"``, ``"refine"`` or
            ``"margin"``.
        gains: the gains by name.
        latency: the latency it ran at [s].
        runs: one row per seed: ``seed``, ``status``, ``message``, ``metrics``.
        objective: worst max sync error over the seeds [m]; inf when infeasible.
        stable: every seed's run finished ``ok``.
        reason: why it is infeasible ("" when feasible).
    """

    number: int
    phase: str
    gains: dict[str, float]
    latency: float
    runs: tuple[dict[str, Any], ...]
    objective: float
    stable: bool
    reason: str

    @property
    def feasible(self) -> bool:
        return math.isfinite(self.objective)

    @property
    def object_error(self) -> float:
        """Largest max pot position error over the seeds [m] (nan without the metric)."""
        return max((r["metrics"].get(OBJECT_METRIC, math.nan) for r in self.runs), default=math.nan)

    @property
    def peak_torque(self) -> float:
        """Largest peak torque over seeds, arms and joints [N m] (nan without metrics)."""
        return max((peak_torque(r["metrics"]) for r in self.runs), default=math.nan)


def peak_torque(metrics: Mapping[str, float]) -> float:
    """The largest ``peak_torque*_Nm`` of a run's metrics (nan if it has none)."""
    peaks = [v for k, v in metrics.items() if k.startswith("peak_torque") and k.endswith("_Nm")]
    return max(peaks) if peaks else math.nan


def judge(
    runs: Sequence[Mapping[str, Any]], torque_max: float, object_max: float | None = None
) -> tuple[float, bool, str]:
    """(objective [m], stable, reason) of a candidate's runs; the objective is inf when infeasible.

    Infeasible: a run not ``ok``, a non-finite error, a peak torque above ``torque_max`` [N m], a
    pot error above ``object_max`` [m] (when given).
    """
    stable = all(r["status"] == "ok" for r in runs)
    for r in runs:
        if r["status"] != "ok":
            return math.inf, stable, f"seed {r['seed']}: {r['status']}: {r['message']}"
    worst = -math.inf
    for r in runs:
        err, tau = r["metrics"].get(METRIC, math.nan), peak_torque(r["metrics"])
        if not math.isfinite(err):
            return math.inf, stable, f"seed {r['seed']}: no finite {METRIC}"
        if not tau <= torque_max:
            return math.inf, stable, f"seed {r['seed']}: peak torque {tau:.4g} N m > {torque_max:g} N m"
        pot = r["metrics"].get(OBJECT_METRIC, math.nan)
        if object_max is not None and not pot <= object_max:
            why = f"pot error {pot * 1e3:.4g} mm > {object_max * 1e3:g} mm"
            return math.inf, stable, f"seed {r['seed']}: {why}"
        worst = max(worst, err)
    return worst, stable, ""


def best_of(evaluations: Sequence[Evaluation]) -> Evaluation | None:
    """The feasible candidate of least objective (the first evaluated on a tie); None if none."""
    feasible = [e for e in evaluations if e.feasible]
    return min(feasible, key=lambda e: (e.objective, e.number)) if feasible else None


def screen_size(budget: int) -> int:
    """Sobol' points of the screen: 2^⌊log₂(budget / 2)⌋, 0 for a budget of 1 (the thesis alone)."""
    return 0 if budget < 2 else min(budget - 1, 2 ** int(math.floor(math.log2(budget / 2))))


@dataclass
class TuneResult:
    """What a tune found.

    Attributes:
        base: the base config under the conditions, with the thesis's gains (a TOML mapping).
        base_name: what the base was (a preset's name or a file).
        conditions, space: the tune's conditions and box.
        budget, seed: candidates allowed (margins aside), the search's seed.
        evaluations: every evaluation, margins included, in order.
        thesis, best: the thesis's candidate and the best feasible one (None if none is).
        margins: ``"thesis"`` and ``"tuned"`` (the same when the thesis's gains are the best).
        wall_s, backend, workers: how it ran (not part of the result's files).
    """

    base: dict[str, Any]
    base_name: str
    conditions: Conditions
    space: SearchSpace
    budget: int
    seed: int
    evaluations: list[Evaluation]
    thesis: Evaluation
    best: Evaluation | None
    margins: dict[str, Margin]
    wall_s: float = 0.0
    backend: str = ""
    workers: int = 1


class HeldPool(LocalBackend):
    """The local pool held open across batches (:meth:`held`): the workers' start-up (1.5–2 s of
    imports each) is paid once per tune, not once per batch. Outside :meth:`held`, or once a
    worker has died, a batch runs as :class:`LocalBackend` runs it (a dead worker's case found
    and failed, a fresh pool for the rest)."""

    name = "local"
    _pool: Any = None

    @contextmanager
    def held(self) -> Iterator[None]:
        with worker_pool(self.workers, quiet_worker) as pool:
            self._pool = pool
            try:
                yield
            finally:
                self._pool = None

    def run(self, jobs: Sequence[CaseJob], on_row: OnRow) -> None:
        if self._pool is None:
            super().run(jobs, on_row)
            return
        seen: set[str] = set()

        def once(row: dict[str, Any]) -> None:
            seen.add(row["case"])
            on_row(row)

        try:
            self._drain(self._pool, deque(jobs), {}, once)
        except BrokenProcessPool:
            log.warning("tune: a worker process died; re-running the batch's unfinished cases")
            self._pool = None
            super().run([j for j in jobs if j.key not in seen], on_row)


class _Evaluator:
    """Runs candidates as batches of jobs on the backend and keeps every evaluation."""

    def __init__(self, backend: Backend, base: dict[str, Any], cond: Conditions, bar: Any) -> None:
        self.backend, self.base, self.cond, self.bar = backend, base, cond, bar
        self.cameras = any(s.get("kind") == "camera" for s in base.get("sensors", ()))
        self.evaluations: list[Evaluation] = []

    def config(self, gains: Mapping[str, float], seed: int, latency: float) -> dict[str, Any]:
        data = copy.deepcopy(self.base)
        for k, v in gains.items():
            set_key(data, GAIN_KEYS[k], float(v))
        data["seed"] = seed
        _set_latency(data, self.cameras, latency)
        return data

    def run(self, batch: Sequence[tuple[str, Mapping[str, float], float]]) -> list[Evaluation]:
        """Evaluate each (phase, gains, latency) of ``batch`` over the seeds, in one batch of jobs."""
        first = len(self.evaluations)
        jobs = [
            CaseJob(f"{first + i}/{s}", self.config(g, s, lat))
            for i, (_, g, lat) in enumerate(batch)
            for s in self.cond.seeds
        ]
        rows: dict[str, dict[str, Any]] = {}

        def on_row(row: dict[str, Any]) -> None:
            rows[row["case"]] = row
            if self.bar is not None:
                self.bar.update(1)

        if self.bar is not None:
            self.bar.total = (self.bar.total or 0) + len(jobs)
            self.bar.refresh()
        self.backend.run(jobs, on_row)
        out = []
        for i, (phase, g, lat) in enumerate(batch):
            runs = tuple(
                {"seed": s} | {k: rows[f"{first + i}/{s}"][k] for k in ("status", "message", "metrics")}
                for s in self.cond.seeds
            )
            objective, stable, reason = judge(runs, self.cond.torque_max, self.cond.object_max)
            out.append(Evaluation(first + i, phase, dict(g), lat, runs, objective, stable, reason))
        self.evaluations += out
        return out


def _search(
    ev: _Evaluator, space: SearchSpace, budget: int, seed: int, own: Mapping[str, float] | None = None
) -> tuple[Evaluation, Evaluation | None]:
    """The screen and the compass search (from ``own`` gains too, the base's, when given); returns the
    thesis's evaluation and the best."""
    from scipy.stats import qmc

    lat = ev.cond.latency
    n = screen_size(budget)
    sobol = qmc.Sobol(d=len(space.names), scramble=True, seed=seed)
    points = [tuple(0.5 for _ in space.names)] + ([space.encode(own)] if own and budget > 1 else [])
    phases = ["thesis", "base"][: len(points)]
    n = min(n, budget - len(points))
    points += [tuple(float(x) for x in row) for row in (sobol.random_base2(int(math.log2(n))) if n else [])]
    phases += ["screen"] * (len(points) - len(phases))
    log.info("tune: the thesis's gains%s and a Sobol' screen of %d, x %d seed(s)",
             ", the base's" if own else "", n, len(ev.cond.seeds))
    first = ev.run([(ph, dict(own) if ph == "base" and own else space.decode(z), lat)
                    for ph, z in zip(phases, points)])
    thesis, centre = first[0], best_of(first)
    while centre is None and n and len(points) < budget:  # nothing feasible yet: screen on
        more = [tuple(float(x) for x in row) for row in sobol.random(min(budget - len(points), n))]
        log.info("tune: no feasible candidate yet; %d more Sobol' points", len(more))
        first += ev.run([("screen", space.decode(z), lat) for z in more])
        points += more
        centre, n = best_of(first), n + len(more)
    seen = dict(zip(points, first))
    left, step = budget - len(first), INITIAL_STEP
    if centre is None:
        log.warning("tune: no feasible candidate in the screen; no refinement")
        return thesis, None
    at = points[centre.number]  # the first batch's numbers are its positions
    while left > 0 and step >= MIN_STEP:
        poll: list[tuple[float, ...]] = []
        for axis in range(len(at)):
            for sign in (1.0, -1.0):
                moved = list(at)
                moved[axis] = min(1.0, max(0.0, moved[axis] + sign * step))
                if tuple(moved) != at and tuple(moved) not in poll:
                    poll.append(tuple(moved))
        new = [z for z in poll if z not in seen][:left]
        if new:
            log.info("tune: compass step %.4g: %d new candidates", step, len(new))
            for z, e in zip(new, ev.run([("refine", space.decode(z), lat) for z in new])):
                seen[z] = e
            left -= len(new)
        polled = [seen[z] for z in poll if z in seen]
        better = best_of(polled)
        if better is not None and better.objective < centre.objective:
            centre, at = better, next(z for z in poll if z in seen and seen[z] is better)
        else:
            step /= 2.0
    return thesis, centre


def latency_margins(
    ev: _Evaluator, cands: Mapping[str, Evaluation], top: float, resolution: float
) -> dict[str, Margin]:
    """The latency margin of each candidate (run at the stated latency L), in shared batches."""
    lat = ev.cond.latency
    names = list(cands)
    ends = []  # (name, x): the bracket's far end, checked first
    for name in names:
        e = cands[name]
        if e.stable and top > lat:
            ends.append((name, top))
        elif not e.stable and lat > 0:
            ends.append((name, 0.0))
    checked = ev.run([("margin", cands[n].gains, x) for n, x in ends])
    state: dict[str, tuple[float | None, float | None]] = {}
    for name in names:
        e = cands[name]
        end = next((c for (n, _), c in zip(ends, checked) if n == name), None)
        if e.stable:  # stable at L: up to the top, or a boundary in (L, top]
            state[name] = (lat, None) if end is None else (top, None) if end.stable else (lat, top)
        else:  # unstable at L: already at 0, or a boundary in (0, L]
            state[name] = (None, 0.0) if end is None or not end.stable else (0.0, lat)
    open_ = [n for n in names if None not in state[n]]
    # Points per bracket and round from a fixed batch, never from the pool's size: the points
    # asked decide the bracket found, and the result is the same whatever ran it.
    per = max(1, MARGIN_BATCH // max(1, len(ev.cond.seeds) * max(1, len(open_))))

    def holds(queries: list[tuple[int, float]]) -> list[bool]:
        done = ev.run([("margin", cands[open_[i]].gains, x) for i, x in queries])
        return [e.stable for e in done]

    shrunk = boundaries([(float(state[n][0]), float(state[n][1])) for n in open_],  # type: ignore[arg-type]
                        holds, resolution, per)
    state.update(zip(open_, shrunk))
    return {n: Margin(lat, state[n][0], state[n][1], top, resolution) for n in names}


def tune_size(budget: int, seeds: int, max_cases: int = MAX_CASES) -> int:
    """The runs a tune may take: ``budget`` candidates × ``seeds`` (the two margins' k-sections
    aside, a few dozen runs); ConfigError naming the count and how to raise the limit when it is
    beyond ``max_cases`` (counted before anything is built)."""
    runs = budget * seeds
    if runs > max_cases:
        raise ConfigError(
            f"the tune would run {runs:,} runs (--budget {budget:,} candidates x --seeds {seeds:,}), "
            f"more than the limit of {max_cases:,}; lower --budget or --seeds, or raise the limit with "
            "--max-cases N")
    return runs


def run_tune(
    base: ExperimentConfig,
    cond: Conditions,
    budget: int = 64,
    seed: int = 0,
    workers: int = 2,
    backend: str | Backend = "local",
    space: SearchSpace | None = None,
    margin_resolution: float = MARGIN_RESOLUTION_S,
    base_name: str = "",
    progress: bool = False,
    task: Task = run_case,
    max_cases: int = MAX_CASES,
) -> TuneResult:
    """Tune the gains of ``base`` under ``cond`` (see the module's docstring).

    Args:
        base: the experiment (two arms, cross coupling); its gains are replaced.
        cond: latency, noise, link delay, torque bound, seeds.
        budget: candidates evaluated by the search (the thesis's included; margins aside).
        seed: the Sobol' screen's seed.
        workers: processes of the local pool.
        backend: ``"local"`` (a pool held for the whole tune), ``"serial"``, or a :class:`Backend`.
        space: the box (default: 10× around the thesis's gains).
        margin_resolution: the margin's resolution [s].
        base_name: how the results name the base.
        progress: a progress bar on stderr.
        task: the task each run is (tests swap it).
        max_cases: the most runs (budget × seeds) accepted (:func:`tune_size`).

    Raises:
        ConfigError: before any run, for a base or conditions the config refuses, or a tune
            beyond ``max_cases``.
    """
    if budget < 1:
        raise ConfigError(f"budget must be >= 1, got {budget}")
    tune_size(budget, len(cond.seeds), max_cases)
    t0 = time.perf_counter()
    space = space or SearchSpace()
    own = base_gains(base, space)
    data = apply_conditions(base, cond)
    top = margin_top(cond.latency, base.duration)
    if top > cond.latency:
        probe = copy.deepcopy(data)
        _set_latency(probe, camera_loop(base), top)
        from_dict(ExperimentConfig, probe)
    if isinstance(backend, Backend):
        be = backend
    elif backend == "local":
        be = HeldPool(workers, task)
    else:
        be = make_backend(backend, workers, task=task)
    render = camera_loop(base) and any(c.sensing != "fast" for c in base.cameras)
    be.start(prepare_environment(render))
    bar = _bar(progress)
    try:
        with be.held() if isinstance(be, HeldPool) else _nothing():
            ev = _Evaluator(be, data, cond, bar)
            thesis, best = _search(ev, space, budget, seed, own)
            cands = {"thesis": thesis} | ({"tuned": best} if best is not None and best is not thesis else {})
            log.info("tune: latency margins (bracket 0..%g s, resolution %g s)", top, margin_resolution)
            margins = latency_margins(ev, cands, top, margin_resolution)
            if best is thesis:
                margins["tuned"] = margins["thesis"]
    finally:
        if bar is not None:
            bar.close()
        be.close()
    return TuneResult(
        data, base_name, cond, space, budget, seed, ev.evaluations, thesis, best, margins,
        time.perf_counter() - t0, be.name, be.workers,
    )


@contextmanager
def _nothing() -> Iterator[None]:
    yield


def _bar(progress: bool) -> Any:
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=None, desc="tune", unit="run", file=sys.stderr, dynamic_ncols=True)
