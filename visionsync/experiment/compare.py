"""``visionsync compare``: one task under every feedback mode, with and without synchronization.

The same experiment (task, gains, seed) runs under each feedback mode of
:data:`~visionsync.config.FeedbackConfig` — ``ideal`` (the true state, the reference),
``encoder``, ``vision``, ``vision_only``, ``fused`` — once with the base config's cross coupling
(``sync``) and once with coupling ``none`` (``nosync``), so the table shows what synchronization
buys under each feedback (issue 8). Each camera mode runs once per estimator of ``estimators``
(default: the dynamics-model filter and, beside it, the kinematic point filter), one column each,
named ``MODE:ESTIMATOR`` (:func:`column_name`). The runs differ only in what :func:`mode_config`
changes:

* ``feedback.kind`` = the mode;
* ``estimator.kind``: ``passthrough`` for joint feedback, the column's estimator (``dynamics`` or
  ``kalman``) for the camera modes (``vision_only`` with ``fallback = "hold"``: it has no encoders
  to fall back on; ``vision`` with ``velocity = "filter"`` under ``dynamics``, whose rates are its
  own);
* ``arms[].base_error``: kept for ``encoder`` and the camera modes (the hand-measured base pose
  the encoder and fused modes believe), zeroed for ``ideal``;
* ``controller.coupling.kind`` = ``none`` for ``nosync``.

A mode the base cannot run is skipped with its reason (:func:`skipped_modes`,
:func:`camera_loop_missing`): the camera modes need ``[[cameras]]`` and a wired camera loop. A run
that diverges is a row with its status and message; the comparison goes on.
"""

from __future__ import annotations

import dataclasses as dc
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray

from visionsync.atomic import OutputTarget, atomic_dir, write_json, write_text
from visionsync.config import CAMERA_FEEDBACK, ExperimentConfig, dumps_config, to_dict
from visionsync.environment import versions
from visionsync.errors import ConfigError, VisionSyncError, WriteError
from visionsync.experiment.metrics import compute_metrics, velocity_estimate_error
from visionsync.experiment.runner import RunResult, run_experiment
from visionsync.experiment.setup import build_experiment
from visionsync.signals import worker_pool

__all__ = [
    "MODES",
    "RUNS",
    "ESTIMATORS",
    "column_name",
    "column_mode",
    "COMPARE_FILES",
    "RunOutcome",
    "CompareResult",
    "mode_config",
    "compare_plan",
    "compare_configs",
    "skipped_modes",
    "camera_loop_missing",
    "compare_metrics",
    "compare_document",
    "run_configs",
    "video_mode",
    "run_compare",
]

log = logging.getLogger(__name__)

FeedbackKind = Literal["ideal", "encoder", "vision", "vision_only", "fused"]
EstimatorKind = Literal["kalman", "finite_difference", "dynamics"]

#: Feedback modes, in the order of the table's columns.
MODES = ("ideal", "encoder", "vision", "vision_only", "fused")
#: Runs of each mode: with the base's cross coupling, and without coupling.
RUNS = ("sync", "nosync")
#: The camera modes' estimators, in column order (``--estimators``): the dynamics-model filter, and
#: beside it the kinematic point filter.
ESTIMATORS = ("dynamics", "kalman")
#: What a compare folder holds (``--force`` replaces one that holds nothing else).
COMPARE_FILES = ("compare.json", "compare.md", "report.html", "figures", "configs", "video.mp4")
#: Where a run's metrics in ``compare.json`` come from, when the name differs (``summary.json``'s
#: names: the carried object of the case study is the pot).
_RENAMED = {"max_abs_pot_error_m": "max_abs_object_error_m", "rms_pot_error_m": "rms_object_error_m"}
#: Metrics of ``compare.json`` besides the per-arm ones, in table order (absent where they do not
#: apply: the internal force exists on coupled scenes only).
_GLOBAL = (
    "max_abs_sync_error_m", "rms_sync_error_m", "max_abs_pot_error_m", "rms_pot_error_m",
    "max_abs_internal_force_N", "grasp_held", "max_abs_grasp_distance_change_m",
    "chatter_tv_Nm_per_s", "chatter_hf_share_pct", "s_zero_crossings_per_s",
    "rms_velocity_estimate_error_m_per_s", "frames_lost",
)
#: Per-arm metrics (``{P}`` the arm, ``{u}`` m or deg by the controller's space).
_PER_ARM = (
    "rms_tracking_error_{P}_{u}", "max_abs_tracking_error_{P}_{u}", "chatter_tv_{P}_Nm_per_s",
    "chatter_hf_share_{P}_pct", "s_zero_crossings_{P}_per_s", "rms_velocity_estimate_error_{P}_m_per_s",
)


# ------------------------------------------------------------------ configs
def column_name(mode: str, estimator: str) -> str:
    """The column of ``mode`` under ``estimator``: the mode itself for joint feedback, else
    ``MODE:ESTIMATOR`` (e.g. ``vision_only:dynamics``)."""
    return f"{mode}:{estimator}" if mode in CAMERA_FEEDBACK else mode


def column_mode(column: str) -> tuple[str, str | None]:
    """The feedback mode and the estimator of a column (None: joint feedback's pass-through)."""
    mode, _, est = column.partition(":")
    return mode, est or None


def check_estimators(estimators: Iterable[str]) -> tuple[str, ...]:
    """``estimators`` checked: known camera estimators, none twice, at least one.

    Raises:
        ConfigError: with the valid ones listed.
    """
    out = tuple(estimators)
    valid = ("dynamics", "kalman", "finite_difference")
    bad = [e for e in out if e not in valid]
    if bad or not out or len(set(out)) != len(out):
        got = ", ".join(out) or "none"
        raise ConfigError(
            f"estimators must be distinct names from {', '.join(valid)}, at least one; got {got}"
        )
    return out


def mode_config(base: ExperimentConfig, mode: str, run: str, estimator: str = "kalman") -> ExperimentConfig:
    """``base`` under feedback ``mode``, with (``run = "sync"``) or without synchronization, a
    camera mode under ``estimator``.

    Raises:
        ConfigError: an unknown mode or run (the valid ones listed), or a config the mode cannot
            have (a camera mode without ``[[cameras]]``).
    """
    if mode not in MODES:
        raise ConfigError(f"unknown feedback mode {mode!r}; valid: {', '.join(MODES)}")
    if run not in RUNS:
        raise ConfigError(f"unknown run {run!r}; valid: {', '.join(RUNS)}")
    if mode in CAMERA_FEEDBACK:
        kind = cast(EstimatorKind, check_estimators([estimator])[0])
        estimator_cfg = dc.replace(base.estimator, kind=kind)
        if mode == "vision_only":  # no encoders to fall back on
            estimator_cfg = dc.replace(estimator_cfg, fallback="hold")
        if estimator != "kalman":  # the encoder-carried velocity belongs to the point filter
            estimator_cfg = dc.replace(estimator_cfg, velocity="filter")
    else:
        estimator_cfg = dc.replace(base.estimator, kind="passthrough")
    arms = base.arms
    if mode == "ideal":
        arms = tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in base.arms)
    controller = base.controller
    if run == "nosync":
        controller = dc.replace(controller, coupling=dc.replace(controller.coupling, kind="none"))
    feedback = dc.replace(base.feedback, kind=cast(FeedbackKind, mode))
    name = f"{base.name}_{column_name(mode, estimator).replace(':', '_')}_{run}"
    return dc.replace(base, name=name, feedback=feedback, estimator=estimator_cfg,
                      controller=controller, arms=arms)


def _check_base(base: ExperimentConfig) -> None:
    if len(base.arms) != 2 or base.controller.coupling.kind != "cross":
        raise ConfigError(
            "compare needs a two-arm config with controller.coupling kind 'cross' (its sync run); "
            f"got {len(base.arms)} arm(s) and coupling {base.controller.coupling.kind!r}"
        )


def columns(estimators: Iterable[str] = ESTIMATORS) -> list[str]:
    """The comparison's columns in table order: each joint mode, each camera mode per estimator."""
    ests = check_estimators(estimators)
    return [column_name(m, e) for m in MODES for e in (ests if m in CAMERA_FEEDBACK else ("",))]


def skipped_modes(base: ExperimentConfig, estimators: Iterable[str] = ESTIMATORS) -> dict[str, str]:
    """Columns the config cannot run, with the reason (from the config alone)."""
    if base.cameras:
        return {}
    return {c: "the config has no [[cameras]] table; the camera modes need one (see the preset "
               "pot_carry_vision)" for c in columns(estimators) if column_mode(c)[0] in CAMERA_FEEDBACK}


def compare_plan(base: ExperimentConfig, estimators: Iterable[str] = ESTIMATORS
                 ) -> tuple[dict[tuple[str, str], ExperimentConfig], dict[str, str]]:
    """The configs of the comparison by (column, run), and the columns skipped with their reasons
    (from the configs alone: :func:`skipped_modes`, or a camera mode whose config does not
    validate, e.g. a camera rate off the physics grid).

    Raises:
        ConfigError: ``base`` is not a two-arm config with cross coupling, or a joint-feedback
            mode's config does not validate.
    """
    _check_base(base)
    skipped = skipped_modes(base, estimators)
    configs: dict[tuple[str, str], ExperimentConfig] = {}
    for col in columns(estimators):
        if col in skipped:
            continue
        mode, est = column_mode(col)
        try:
            pair = {(col, r): mode_config(base, mode, r, est or "kalman") for r in RUNS}
        except ConfigError as exc:
            if mode not in CAMERA_FEEDBACK:
                raise
            skipped[col] = f"feedback {mode!r} cannot run this config: {exc}"
            continue
        configs.update(pair)
    return configs, skipped


def compare_configs(base: ExperimentConfig, estimators: Iterable[str] = ESTIMATORS
                    ) -> dict[tuple[str, str], ExperimentConfig]:
    """The configs of the comparison by (column, run); skipped columns left out
    (:func:`compare_plan`)."""
    return compare_plan(base, estimators)[0]


def camera_loop_missing(cfg: ExperimentConfig) -> str | None:
    """Why a camera-mode config cannot run yet (None: it can).

    Builds the experiment (every check of :func:`~visionsync.experiment.setup.build_experiment`)
    and looks for a camera on its schedule: until the camera loop is wired, a camera mode builds
    with joint sensors only, and its run would silently measure with encoders.
    """
    try:
        exp = build_experiment(cfg)
    except NotImplementedError as exc:
        return f"the camera loop is not wired yet: {exc}"
    except ImportError as exc:  # a part of the loop this checkout does not have yet
        if not (exc.name or "").startswith("visionsync"):
            raise
        return f"the camera loop is not wired yet: {exc}"
    try:
        if not any(s.key.startswith("cameras[") for s in exp.sensors):
            return (f"the camera loop is not wired yet: feedback {cfg.feedback.kind!r} builds no camera "
                    "sensor (the run would measure with encoders)")
        return None
    finally:
        close = getattr(exp, "close", None)
        if callable(close):
            close()


def _plan(base: ExperimentConfig, estimators: Iterable[str] = ESTIMATORS
          ) -> tuple[dict[tuple[str, str], ExperimentConfig], dict[str, str]]:
    """Configs that will run and the columns skipped; every run's experiment checked first.

    The joint-feedback modes must build (their errors are the user's input: raised); a camera
    column that cannot build, or builds without its cameras, is skipped with the reason.
    """
    configs, skipped = compare_plan(base, estimators)
    for col in columns(estimators):
        if col in skipped:
            continue
        mode, _ = column_mode(col)
        cfg = configs[(col, "sync")]
        if mode not in CAMERA_FEEDBACK:
            build_experiment(cfg)
            continue
        try:
            why = camera_loop_missing(cfg)
        except VisionSyncError as exc:
            why = f"feedback {mode!r} cannot run this config: {exc}"
        if why is not None:
            skipped[col] = why
            for r in RUNS:
                del configs[(col, r)]
    for col, why in skipped.items():
        log.warning("compare: %s skipped: %s", col, why)
    return configs, skipped


# ------------------------------------------------------------------ running
@dataclass
class RunOutcome:
    """One run of the comparison.

    Attributes:
        result: the run (None when it raised before recording anything).
        status: ``"ok"``, ``"diverged"`` (stopped, what it recorded is kept) or ``"error"`` (a
            checked error while building or running).
        message: the cause and time of a stop, or the error.
        wall_s: wall time of the run [s].
    """

    result: RunResult | None
    status: str
    message: str
    wall_s: float


def _run_one(cfg: ExperimentConfig) -> RunOutcome:
    t0 = time.perf_counter()
    try:
        result = run_experiment(cfg, progress=False)
    except VisionSyncError as exc:
        log.warning("%s: %s", cfg.name, exc)
        return RunOutcome(None, "error", str(exc), time.perf_counter() - t0)
    return RunOutcome(result, result.status, result.message, time.perf_counter() - t0)


def _run_with_video(cfg: ExperimentConfig, path: Path, camera: str | None) -> RunOutcome:
    """:func:`_run_one` with the loop camera's frames drawn into ``path`` (where the sensor has a
    frame hook; see :func:`visionsync.experiment.compare_video.run_with_video`)."""
    from visionsync.experiment.compare_video import run_with_video

    t0 = time.perf_counter()
    try:
        result, _ = run_with_video(cfg, path, camera)
    except WriteError:  # the video could not be written: the command fails, no row hides it
        raise
    except VisionSyncError as exc:
        log.warning("%s: %s", cfg.name, exc)
        return RunOutcome(None, "error", str(exc), time.perf_counter() - t0)
    return RunOutcome(result, result.status, result.message, time.perf_counter() - t0)


Runner = Callable[[ExperimentConfig], RunOutcome]


def run_configs(
    configs: dict[Any, ExperimentConfig],
    workers: int = 2,
    progress: bool = False,
    runners: dict[Any, Runner] | None = None,
) -> dict[Any, RunOutcome]:
    """Run configs in ``workers`` spawned processes (1: in this process), camera modes first
    (they render, so they are the longest); results by the configs' keys.

    ``runners`` gives a key its own run function (picklable: a module-level function or a
    ``functools.partial`` of one); the others run :func:`_run_one`. The workers end with this
    process (:func:`visionsync.signals.worker_pool`).
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    runners = runners or {}
    keys = sorted(configs, key=lambda k: configs[k].feedback.kind not in CAMERA_FEEDBACK)
    out: dict[Any, RunOutcome] = {}
    if workers == 1:
        for k in _bar(keys, progress):
            out[k] = runners.get(k, _run_one)(configs[k])
    else:
        with worker_pool(min(workers, len(keys)) or 1) as pool:
            futures = {k: pool.submit(runners.get(k, _run_one), configs[k]) for k in keys}
            for k in _bar(keys, progress):
                out[k] = futures[k].result()
    return {k: out[k] for k in configs}


def _bar(keys: list[Any], progress: bool) -> Iterable[Any]:
    if not progress:
        return keys
    from tqdm import tqdm

    return tqdm(keys, desc="compare", unit="run")


# ------------------------------------------------------------------ metrics and the document
def _arms(cfg: ExperimentConfig) -> list[str]:
    return [a.name for a in cfg.arms]


def metric_names(cfg: ExperimentConfig) -> list[str]:
    """Names a run's entry of ``compare.json`` may hold, in table order."""
    unit = "deg" if cfg.controller.space == "joint" else "m"
    per_arm = [n.format(P=P, u=unit) for n in _PER_ARM for P in _arms(cfg)]
    return per_arm + list(_GLOBAL)


def compare_metrics(outcome: RunOutcome) -> dict[str, float]:
    """The metrics of one run for ``compare.json`` (SI units in the names; see
    :mod:`visionsync.experiment.metrics`). Empty when the run recorded nothing."""
    res = outcome.result
    if res is None:
        return {}
    names = _arms(res.config)
    m = compute_metrics(res.arrays, names, {n: res.config.controller.space for n in names},
                        res.info, outcome.status)
    out = {}
    for name in metric_names(res.config):
        src = _RENAMED.get(name, name)
        if src in m:
            out[name] = m[src]
    return out


def compare_document(base: ExperimentConfig, outcomes: dict[tuple[str, str], RunOutcome],
                     skipped: dict[str, str]) -> dict[str, Any]:
    """The ``compare.json`` mapping::

        {"modes": {MODE: {"sync": {METRIC: value}, "nosync": {...}}},
         "config": the base config (TOML keys),
         "skipped": {MODE: reason},
         "status": {MODE: {"sync": {"status", "message", "wall_s"}, "nosync": {...}}},
         "versions": what the results came from (:func:`visionsync.environment.versions`)}
    """
    modes: dict[str, dict[str, dict[str, float]]] = {}
    status: dict[str, dict[str, dict[str, Any]]] = {}
    order = list(dict.fromkeys([c for c, _ in outcomes]))
    for mode in order:
        for run in RUNS:
            o = outcomes.get((mode, run))
            if o is None:
                continue
            modes.setdefault(mode, {})[run] = compare_metrics(o)
            status.setdefault(mode, {})[run] = {"status": o.status, "message": o.message,
                                                "wall_s": round(o.wall_s, 3)}
    return {"modes": modes, "config": to_dict(base), "skipped": dict(skipped), "status": status,
            "versions": versions()}


def figure_series(outcome: RunOutcome) -> dict[str, NDArray[np.float64]]:
    """The arrays the comparison figures draw: the run's, plus ``P/x_dot_error`` (ẋ̂ − ẋ [m/s])."""
    res = outcome.result
    if res is None or res.arrays["t"].size < 2:
        return {}
    arrays = dict(res.arrays)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run's last samples
        for P in _arms(res.config):
            params = res.info["arms"][P]["params"]
            arrays[f"{P}/x_dot_error"] = velocity_estimate_error(arrays, P, float(params["l1"]),
                                                                 float(params["l2"]))
    return arrays


def all_ok(doc: dict[str, Any]) -> bool:
    """Whether every run of a ``compare.json`` finished."""
    return all(s["status"] == "ok" for runs in doc["status"].values() for s in runs.values())


@dataclass
class CompareResult:
    """What :func:`run_compare` wrote.

    Attributes:
        path: the compare folder.
        document: the ``compare.json`` mapping.
        table: the side-by-side text table (what the terminal shows).
        video: the video's path in the folder, or None.
    """

    path: Path
    document: dict[str, Any]
    table: str
    video: Path | None


def video_mode(configs: Iterable[tuple[str, str]]) -> str | None:
    """The column whose sync run the video shows: ``vision`` (its first estimator) when it runs,
    else the first camera mode that does, else ``encoder``, else ``ideal``."""
    cols = [c for c, r in configs if r == "sync"]
    for mode in ("vision", "fused", "vision_only", "encoder", "ideal"):
        hit = next((c for c in cols if column_mode(c)[0] == mode), None)
        if hit is not None:
            return hit
    return None


def _write_video(path: Path, mode: str, outcome: RunOutcome, skipped: dict[str, str],
                 camera: str | None) -> str:
    """The video of ``mode``'s sync run at ``path`` (its live frames, else a replay); returns what
    it shows, for the report."""
    from visionsync.experiment.compare_video import write_compare_video

    note = f"the camera view of the {mode!r} sync run"
    if column_mode(mode)[0] not in CAMERA_FEEDBACK:
        note += f" (no camera mode ran: {skipped.get('vision', 'vision did not run')})"
    if path.exists():
        return note + ": the loop camera's own frames (grey, as measured)"
    res = outcome.result
    if res is None or res.arrays["t"].size < 2:
        return f"no video: the {mode!r} sync run recorded nothing to show ({outcome.message})"
    write_compare_video(res, path, mode, camera=camera)
    return note + ": its recorded states re-rendered"


def run_compare(
    base: ExperimentConfig,
    out: Path | OutputTarget,
    workers: int = 2,
    video: bool = False,
    progress: bool = False,
    video_camera: str | None = None,
    estimators: Iterable[str] = ESTIMATORS,
) -> CompareResult:
    """Run the comparison of ``base`` and write it into the new folder ``out``.

    ``out`` is checked before any run starts, every run's experiment is built (checked) before
    the pool starts, and the folder is assembled under a temporary name and renamed into place
    when complete: ``compare.json``, ``compare.md``, ``report.html``, ``figures/*.png``,
    ``configs/<column>_<run>.toml`` (each run's resolved config, which ``visionsync run``
    accepts; ``:`` of a column written ``-``) and, with ``video``, ``video.mp4``. ``estimators``:
    the camera modes' estimators, one column each.

    Raises:
        ConfigError, SceneError, TrajectoryError: a config the comparison cannot run (before any
            run).
        OutputError: ``out`` cannot be written (before any run).
        RenderError: ``video`` and no GL backend or no such camera (before any run).
    """
    from visionsync.experiment.report import html_report, markdown_report, text_table
    from visionsync.plots.compare import compare_figures, save_figure_png

    target = out if isinstance(out, OutputTarget) else OutputTarget(Path(out), "dir",
                                                                    owns=frozenset(COMPARE_FILES))
    target.check()
    configs, skipped = _plan(base, estimators)
    if video:
        from visionsync.experiment.compare_video import check_video_camera

        video_camera = check_video_camera(base, video_camera)
    shown = video_mode(configs) if video else None
    t0 = time.perf_counter()
    video_path: Path | None = None
    with atomic_dir(target) as tmp:
        runners: dict[Any, Runner] = {}
        if shown is not None and column_mode(shown)[0] in CAMERA_FEEDBACK:  # the loop camera's frames
            runners[(shown, "sync")] = partial(_run_with_video, path=tmp / "video.mp4", camera=video_camera)
        outcomes = run_configs(configs, workers=workers, progress=progress, runners=runners)
        doc = compare_document(base, outcomes, skipped)
        table = text_table(doc, base)
        write_json(tmp / "compare.json", doc)
        for (mode, run), cfg in configs.items():
            write_text(tmp / "configs" / f"{mode.replace(':', '-')}_{run}.toml", dumps_config(cfg))
        series = {k: figure_series(o) for k, o in outcomes.items()}
        pngs: dict[str, bytes] = {}
        stopped = frozenset(k for k, o in outcomes.items() if o.status != "ok")
        drawn = {k: s for k, s in series.items() if s}
        for stem, fig in compare_figures(drawn, _arms(base), stopped).items():
            pngs[stem] = save_figure_png(fig, tmp / "figures" / f"{stem}.png")
        video_note = ""
        if shown is not None:
            video_note = _write_video(tmp / "video.mp4", shown, outcomes[(shown, "sync")], skipped,
                                      video_camera)
            if (tmp / "video.mp4").exists():
                video_path = target.path / "video.mp4"
        write_text(tmp / "compare.md", markdown_report(doc, base))
        write_text(tmp / "report.html", html_report(doc, base, pngs, tmp / "video.mp4" if video_path
                                                    else None, video_note))
    log.info("compare: %d runs in %.1f s, written to %s", len(configs), time.perf_counter() - t0,
             target.path)
    return CompareResult(target.path, doc, table, video_path)
