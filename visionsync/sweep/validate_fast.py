"""Can the fast sensing mode stand in for rendering? Each line of the built-in studies, and the
camera loop's target lines, run both ways with both estimators over seeds.

A *point* is one configuration a study runs in fast sensing (its quick variant's cases: every line
of the study at a few of its values), or one of :data:`TARGET_LINES`. Each point runs with every
camera rendered and with every camera fast, under the point filter (``kalman``) and the dynamics
filter (``dynamics``) — the one the study uses and the other — over ``seeds``. The rendered runs of
a point without a random part (no pixel noise, jitter, frame or link loss) are the same for every
seed and run once. A point is *within tolerance* where the fast mode's mean largest
synchronization error over the seeds is within :data:`TOLERANCE` of the rendered mean, or where
both stop in every seed (the same outcome). It is *covered* where the rendered mean lies inside
the fast runs' 3-sigma spread of such a mean, |r - f| <= 3 s_f sqrt(1 / n_r + 1 / n_f) (s_f the
fast runs' standard deviation over the seeds, n_r and n_f the runs that finished): a rendered run
without a random part is one draw of the camera's pose-dependent error (the same frames every
seed), a fast run one draw per seed, so a largest error set by a few frames (the start-up
transient at the start pose) may be out of tolerance and still a draw the fast mode makes.
:func:`check_fast_points` reads the stored table
(``calibration/fast_validation.json``, written by ``visionsync validate-fast``) and warns, naming
the line, when a sweep runs a point in fast sensing that is out of tolerance.
"""

from __future__ import annotations

import dataclasses as dc
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from visionsync.config import ExperimentConfig, LoopCameraConfig, replace_config
from visionsync.sweep.fast_check import TOLERANCE, point_signature, portable_path

__all__ = ["TARGET_LINES", "Point", "points", "validate", "summary_table"]

SYNC = "max_abs_sync_error_m"
SENSINGS: tuple[Literal["rendered", "fast"], ...] = ("rendered", "fast")


def _targets() -> dict[str, ExperimentConfig]:
    """The camera loop's four target lines: ``vision_only`` (the camera alone), lumped pot, at 60 Hz
    one frame late, 33 ms late, 30 Hz one frame late, and on the welded pot."""
    from visionsync.presets import load_preset

    base = load_preset("pot_carry_vision")
    cams = tuple(dc.replace(c, sensing="fast") for c in base.cameras)
    est = dc.replace(base.estimator, kind="dynamics", fallback="hold")
    arms = tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in base.arms)
    lumped = replace_config(base, scene="pot_carry_vertical", sensors=cams, estimator=est, arms=arms)
    return {
        "vision_only lumped 60 Hz, one frame late": lumped,
        "vision_only lumped 60 Hz, 33 ms": replace_config(
            lumped, sensors=tuple(dc.replace(c, latency=0.033) for c in cams)),
        "vision_only lumped 30 Hz, one frame late": replace_config(
            lumped, sensors=tuple(dc.replace(c, rate=30.0, latency=1.0 / 30.0) for c in cams)),
        "vision_only welded 60 Hz, one frame late": dc.replace(lumped, scene="pot_carry_coupled_vertical"),
    }


#: The target lines' names (see :func:`_targets`).
TARGET_LINES = ("vision_only lumped 60 Hz, one frame late", "vision_only lumped 60 Hz, 33 ms",
                "vision_only lumped 30 Hz, one frame late", "vision_only welded 60 Hz, one frame late")


@dataclass(frozen=True)
class Point:
    """One configuration to validate.

    Attributes:
        line: where it comes from (``study: key=value, ...`` or a target line's name).
        config: the configuration as the study runs it (its cameras fast).
    """

    line: str
    config: ExperimentConfig


def _label(params: Mapping[str, Any]) -> str:
    """``key=value, ...``, a file by its place in the calibration folder."""
    def text(v: Any) -> str:
        return portable_path(Path(v)) if isinstance(v, str) and Path(v).is_absolute() else str(v)
    return ", ".join(f"{k}={text(v)}" for k, v in params.items())


def points(studies: Iterable[str] | None = None, targets: bool = True) -> list[Point]:
    """The points: each fast-sensing case of the named studies' quick variants (None: every study),
    once per configuration (seed aside), and the target lines."""
    from visionsync.sweep.spec import expand
    from visionsync.sweep.studies import STUDIES, get_study

    names = list(STUDIES) if studies is None else list(studies)
    out: list[Point] = []
    seen: set[str] = set()
    for name in names:
        for case in expand(get_study(name).spec(True)):
            if not any(c.sensing == "fast" for c in case.config.cameras):
                continue
            sig = point_signature(case.config)
            if sig not in seen:
                seen.add(sig)
                out.append(Point(f"{name}: {_label(case.params)}", case.config))
    if targets:
        out += [Point(n, c) for n, c in _targets().items()]
    return out


def _variant(cfg: ExperimentConfig, sensing: Literal["rendered", "fast"], kind: str
             ) -> ExperimentConfig | None:
    """``cfg`` with every camera's sensing and the estimator kind set (None: the estimator cannot take
    the config, e.g. the dynamics filter with encoder-carried velocity)."""
    est = cfg.estimator
    if kind == "dynamics" and est.velocity != "filter":
        est = dc.replace(est, velocity="filter")
    if est.kind == "finite_difference":
        return None
    est = dc.replace(est, kind=kind)
    sensors = cfg.replace_entries(LoopCameraConfig, sensing=sensing)
    try:
        return replace_config(cfg, sensors=sensors, estimator=est)
    except Exception:  # noqa: BLE001 - a combination the config refuses is not validated
        return None


def _random(cfg: ExperimentConfig) -> bool:
    """Whether a rendered run of ``cfg`` depends on its seed."""
    lk = cfg.link
    return (any(c.pixel_noise > 0 or c.jitter > 0 or c.frame_loss > 0 for c in cfg.cameras)
            or lk.jitter > 0 or lk.loss > 0 or lk.p_good_bad > 0)


def _run(cfg: ExperimentConfig) -> tuple[str, float]:
    """One run: its status and largest synchronization error [m] (NaN when it has none)."""
    from visionsync.experiment.metrics import compute_metrics
    from visionsync.experiment.runner import run_experiment

    res = run_experiment(cfg)
    names = [a.name for a in cfg.arms]
    spaces = {a.name: cfg.controller.space for a in cfg.arms}
    m = compute_metrics(res.arrays, names, spaces, res.info, res.status)
    return res.status, float(m.get(SYNC, math.nan))


def validate(pts: Sequence[Point], seeds: Sequence[int] = (0, 1, 2), workers: int = 2
             ) -> list[dict[str, Any]]:
    """Run every point rendered and fast under both estimators over ``seeds``; one row per point and
    estimator (see the module)."""
    jobs: list[tuple[int, str, str, ExperimentConfig]] = []
    for i, p in enumerate(pts):
        for kind in ("dynamics", "kalman"):
            for sensing in SENSINGS:
                cfg = _variant(p.config, sensing, kind)
                if cfg is None:
                    continue
                use = seeds if sensing == "fast" or _random(cfg) else seeds[:1]
                jobs += [(i, kind, sensing, dc.replace(cfg, seed=int(s))) for s in use]
    if workers <= 1:
        results = [_run(j[3]) for j in jobs]
    else:
        from visionsync.signals import worker_pool

        with worker_pool(min(workers, len(jobs))) as pool:
            results = list(pool.map(_run, [j[3] for j in jobs]))
    rows: dict[tuple[int, str], dict[str, Any]] = {}
    for (i, kind, side, cfg), (status, sync) in zip(jobs, results):
        row = rows.setdefault((i, kind), {"line": pts[i].line, "estimator": kind, "rendered": [], "fast": [],
                                          "signature": point_signature(pts[i].config)})
        row[side].append({"seed": cfg.seed, "status": status, "max_sync_mm": 1e3 * sync})
    return [_judge(r) for r in rows.values()]


def _judge(row: dict[str, Any]) -> dict[str, Any]:
    """A row's means over the seeds that finished, their ratio and whether it is within tolerance."""
    out = dict(row)
    for side in ("rendered", "fast"):
        ok = [r["max_sync_mm"] for r in row[side] if r["status"] == "ok"]
        out[f"{side}_mean_mm"] = sum(ok) / len(ok) if ok else math.nan
        out[f"{side}_stopped"] = sum(r["status"] != "ok" for r in row[side])
    fast_ok = [r["max_sync_mm"] for r in row["fast"] if r["status"] == "ok"]
    n_r = len(row["rendered"]) - out["rendered_stopped"]
    r_all_stop = out["rendered_stopped"] == len(row["rendered"])
    f_all_stop = out["fast_stopped"] == len(row["fast"])
    if r_all_stop or f_all_stop:
        out["ratio"] = math.nan
        out["within"] = out["covered"] = r_all_stop and f_all_stop
    else:
        out["ratio"] = out["fast_mean_mm"] / out["rendered_mean_mm"]
        out["within"] = (abs(out["ratio"] - 1.0) <= TOLERANCE and out["rendered_stopped"] == 0
                         and out["fast_stopped"] == 0)
        n_f = len(fast_ok)
        s_f = statistics.stdev(fast_ok) if n_f > 1 else math.nan
        out["fast_sd_mm"] = s_f
        out["covered"] = bool(abs(out["rendered_mean_mm"] - out["fast_mean_mm"])
                              <= 3.0 * s_f * math.sqrt(1.0 / n_r + 1.0 / n_f))
    return out


def _side(r: Mapping[str, Any], s: str) -> str:
    stops, n, mean = r[f"{s}_stopped"], len(r[s]), r[f"{s}_mean_mm"]
    text = "stops" if stops == n else f"{mean:.3f}"
    return text + (f" ({stops} of {n} stop)" if 0 < stops < n else "")


def summary_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The rows as a Markdown table."""
    lines = ["| line | estimator | rendered [mm] | fast [mm] | fast / rendered | within 20 % | "
             "in fast's 3-sigma spread |", "|---|---|---:|---:|---:|---|---|"]
    for r in rows:
        ratio = "" if math.isnan(r["ratio"]) else f"{r['ratio']:.2f}"
        lines.append(f"| {r['line']} | {r['estimator']} | {_side(r, 'rendered')} | {_side(r, 'fast')} | "
                     f"{ratio} | {'yes' if r['within'] else '**no**'} | "
                     f"{'yes' if r.get('covered', False) else '**no**'} |")
    return "\n".join(lines)
