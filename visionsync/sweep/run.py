"""Running a sweep: expand and check everything, then run what is not done yet, row by row."""

from __future__ import annotations

import contextlib
import difflib
import logging
import os
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from visionsync.atomic import OutputTarget, folder_lock
from visionsync.config import dumps_config, to_dict
from visionsync.environment import versions
from visionsync.errors import CalibrationError, ConfigError, SceneError
from visionsync.signals import deferred
from visionsync.sweep.backends import Backend, make_backend
from visionsync.sweep.spec import Case, SweepSpec, expand, spec_document, spec_hash
from visionsync.sweep.table import SweepFolder
from visionsync.sweep.task import STATUSES, CaseJob, Task, needs_rendering, prepare_environment, run_case

__all__ = ["SweepResult", "run_sweep", "plan", "check_inputs", "TABLE_EVERY_S"]

log = logging.getLogger(__name__)

#: The table is rebuilt at most this often while a sweep runs [s] (and always at its end).
TABLE_EVERY_S = 10.0


@dataclass
class SweepResult:
    """What a sweep left in its folder.

    Attributes:
        path: the folder.
        spec: the spec.
        cases: every case, in table order.
        rows: the finished rows, by case hash (this run's and a resumed run's earlier ones).
        ran: cases run now.
        skipped: cases found finished (``--resume``).
        wall_s: wall time of this run [s].
        backend: the backend's name; workers: how many ran at once.
        files: the table files written; figures: the figure files.
    """

    path: Path
    spec: SweepSpec
    cases: list[Case]
    rows: dict[str, dict[str, Any]]
    ran: int = 0
    skipped: int = 0
    wall_s: float = 0.0
    backend: str = ""
    workers: int = 1
    files: list[Path] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)

    @property
    def counts(self) -> dict[str, int]:
        """Rows per status (every status named, zeros included)."""
        c = Counter(str(r["status"]) for r in self.rows.values())
        return {s: c.get(s, 0) for s in STATUSES} | {s: n for s, n in c.items() if s not in STATUSES}

    def ordered_rows(self) -> list[dict[str, Any]]:
        """The finished rows in the sweep's case order."""
        return [self.rows[c.key] for c in self.cases if c.key in self.rows]


def plan(spec: SweepSpec, progress: bool = False, metrics: bool = True) -> tuple[list[Case], str]:
    """The cases (counted first, then validated, their inputs checked: :func:`check_inputs`) and
    the spec's hash; ConfigError (or the input's error) before any work."""
    from visionsync.sweep.fast_check import check_fast_points

    cases = expand(spec, progress)
    check_inputs(spec, cases, metrics)
    check_fast_points(c.config for c in cases)
    return cases, spec_hash(spec)


def check_inputs(spec: SweepSpec, cases: Sequence[Case], metrics: bool = True) -> None:
    """What each case reads and the spec names, checked before any case runs (each distinct one
    once): every scene file, every calibration file a loop camera must use (``model`` =
    ``calibration`` or a path: read, and fitting the camera's name and image size), and with
    ``metrics`` the spec's metric names, which the figures plot (each one a run of these cases
    reports; near matches named; a study draws its own figures from metrics it derives).

    Raises:
        SceneError, CalibrationError: naming the case; ConfigError: an unknown metric.
    """
    from visionsync.calibration.files import check_calibration_file, default_calibration_name
    from visionsync.experiment.metrics import possible_metrics
    from visionsync.paths import calibration_file
    from visionsync.sim.scene import resolve_scene_path

    scenes: set[str] = set()
    files: set[tuple[str, str, int, int]] = set()
    names: set[str] = set()
    shapes: set[tuple[Any, ...]] = set()
    models: set[tuple[str, str, str, float]] = set()
    for case in cases:
        cfg = case.config
        params = ", ".join(f"{k}={v!r}" for k, v in case.params.items())
        where = f"sweep {spec.name!r}, case {case.number} ({params})"
        try:
            if cfg.scene not in scenes:
                resolve_scene_path(cfg.scene)
                scenes.add(cfg.scene)
            if cfg.has_cameras:
                for cam in cfg.cameras:
                    if cam.model not in ("auto", "truth", "pinhole"):
                        path = (calibration_file(default_calibration_name(cfg.scene, cam.name))
                                if cam.model == "calibration" else Path(cam.model))
                        key = (str(path), cam.name, cam.width, cam.height)
                        if key not in files:
                            check_calibration_file(path, cam.name, (cam.width, cam.height))
                            files.add(key)
                    _check_error_model(cfg, cam, models)
        except (SceneError, CalibrationError) as exc:
            raise type(exc)(f"{where}: {exc}") from None
        arms = [a.name for a in cfg.arms]
        shape = (tuple(arms), cfg.controller.space, cfg.controller.model, cfg.duration,
                 cfg.object is not None)
        if shape not in shapes:
            shapes.add(shape)
            names |= possible_metrics(arms, dict.fromkeys(arms, cfg.controller.space),
                                      3 if cfg.controller.model == "planar3" else 5, cfg.duration,
                                      cfg.object is not None)
    for m in spec.metrics if metrics else ():
        if m not in names:
            near = difflib.get_close_matches(m, sorted(names), n=3)
            hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
            raise ConfigError(f"sweep {spec.name!r}: metrics names {m!r}, which no run of this sweep "
                              f"reports{hint} (the table has every metric; metrics chooses what the "
                              "figures plot)")


def _check_error_model(cfg: Any, cam: Any, seen: set[tuple[str, str, str, float]]) -> None:
    """The error model a loop camera needs (fast sensing, or ``estimator.R = "measured"``): there,
    current, of the camera's setup and pixel noise (each distinct one once)."""
    from visionsync.calibration.error_model import setup_id, setup_of
    from visionsync.kinds.camera import camera_error_model
    from visionsync.sim.scene import resolve_scene_path

    if cam.sensing != "fast" and cfg.estimator.R != "measured":
        return
    key = (cfg.scene, cam.name, setup_id(setup_of(cam)), cam.pixel_noise)
    if key not in seen:
        model, _ = camera_error_model(cfg, cam, resolve_scene_path(cfg.scene))
        if model is not None:
            from visionsync.sensors.camera import check_error_model

            check_error_model(model, cam)
        seen.add(key)


def _spec_toml(spec: SweepSpec) -> str:
    doc = spec_document(spec)
    doc["base"] = "base.toml"
    for k in ("set", "grid", "cases"):
        if not doc[k]:
            doc.pop(k)
    return tomli_w.dumps({k: v for k, v in doc.items() if v != ""})


def run_sweep(
    spec: SweepSpec,
    out: Path | str,
    workers: int = 2,
    backend: str | Backend = "local",
    address: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool = False,
    figures: bool = True,
    task: Task = run_case,
) -> SweepResult:
    """Run ``spec`` into the folder ``out`` (see :mod:`visionsync.sweep.table` for its layout).

    Every check comes first — each case's config, ``--out`` (its real path: links and ``..``
    resolved; another sweep's results are refused unless ``resume`` matches its spec, or
    ``force``), the backend (Ray installed, the cluster reachable) — and only then does the folder
    change. The folder is locked for the whole sweep (:func:`visionsync.atomic.folder_lock`): a
    second process on the same folder (two ``--resume``) is refused. Rows are written as cases
    finish, the table every :data:`TABLE_EVERY_S` and at the end (also when interrupted), the
    figures at the end.

    Args:
        spec: the sweep.
        out: its folder.
        workers: cases at once (processes of the local pool, CPUs of a local Ray instance).
        backend: ``"local"``, ``"ray"``, ``"serial"``, or a :class:`Backend`.
        address: a Ray cluster's address (``backend="ray"``).
        resume: continue the sweep in ``out`` (same spec): finished cases are skipped.
        force: replace the results in ``out``.
        progress: a progress bar with ETA on stderr.
        figures: draw ``figures/*.png`` at the end.
        task: the task each case runs (tests swap it).

    The local backend spawns its workers, which import the calling script's main module: a
    script that calls this needs the ``if __name__ == "__main__":`` guard (as for any spawn pool).
    """
    t0 = time.perf_counter()
    cases, digest = plan(spec, progress, metrics=figures)
    be = backend if isinstance(backend, Backend) else make_backend(backend, workers, address, task)
    place = OutputTarget(Path(out), "dir", update=True, label="--out").check()
    created = not os.path.lexists(place.dest)
    try:
        with folder_lock(place.dest, place.name, "another sweep"):
            return _run(spec, cases, digest, be, out, resume, force, progress, figures, t0)
    except BaseException:
        if created:  # a folder this call made and left empty (a check failed) is removed again
            with contextlib.suppress(OSError):
                os.rmdir(place.dest)
        raise


def _run(spec: SweepSpec, cases: list[Case], digest: str, be: Backend, out: Path | str, resume: bool,
         force: bool, progress: bool, figures: bool, t0: float) -> SweepResult:
    """:func:`run_sweep` once ``out`` is locked."""
    folder, resumed = SweepFolder.open(out, digest, resume=resume, force=force)
    env = prepare_environment(needs_rendering(c.config for c in cases))
    be.start(env)
    try:
        known = {c.key for c in cases}
        rows = _kept_rows(folder, known, spec.name) if resumed else {}
        folder.begin(resumed)
        keys = spec.swept_keys
        folder.write_manifest(
            {
                "name": spec.name,
                "spec_hash": digest,
                "versions": versions(),
                "swept_keys": keys,
                "spec": spec_document(spec),
                "cases": [
                    {"case": c.key, "index": c.number, "params": c.params, "seed": c.seed} for c in cases
                ],
            },
            _spec_toml(spec),
            dumps_config(spec.base),
        )
        todo = [c for c in cases if c.key not in rows]
        result = SweepResult(
            folder.path,
            spec,
            cases,
            rows,
            skipped=len(cases) - len(todo),
            backend=be.name,
            workers=be.workers,
        )
        log.info(
            "sweep %s: %d cases, %d done before, %d to run (%s backend, %d workers)",
            spec.name,
            len(cases),
            result.skipped,
            len(todo),
            be.name,
            be.workers,
        )
        by_key = {c.key: c for c in todo}
        bar = _bar(len(cases), result.skipped, spec.name, progress)
        last_table = [time.perf_counter()]

        def on_row(row: dict[str, Any]) -> None:
            case = by_key[row["case"]]
            rows[case.key] = folder.write_row(case, row)
            result.ran += 1
            if row["status"] != "ok":
                log.debug("case %s %s: %s", case.key, row["status"], row["message"])
            if bar is not None:
                bar.update(1)
            if time.perf_counter() - last_table[0] > TABLE_EVERY_S:
                folder.write_table(keys, cases, rows)
                last_table[0] = time.perf_counter()

        try:
            be.run([CaseJob(c.key, to_dict(c.config)) for c in todo], on_row)
        finally:
            if bar is not None:
                bar.close()
            result.files = _final_table(folder, keys, cases, known, rows)
    finally:
        be.close()
    if figures and rows:
        from visionsync.sweep.figures import sweep_figures

        result.figures = sweep_figures(result, folder.path / "figures")
    result.wall_s = time.perf_counter() - t0
    return result


def _kept_rows(folder: SweepFolder, known: set[str], name: str) -> dict[str, dict[str, Any]]:
    """The rows a resumed sweep keeps: every case file of this sweep but a ``failed`` one (its
    worker died, or an unexpected error ended it: no verdict on the case), which runs again."""
    found = {k: r for k, r in folder.finished().items() if k in known}
    again = [k for k, r in found.items() if r.get("status") == "failed"]
    if again:
        log.info("sweep %s: %d failed case(s) (a worker died, or an unexpected error) run again",
                 name, len(again))
    return {k: r for k, r in found.items() if k not in again}


def _final_table(folder: SweepFolder, keys: list[str], cases: list[Case], known: set[str],
                 rows: dict[str, dict[str, Any]]) -> list[Path]:
    """The table as the case files are now, written with signals held back: a signal can land
    between a case file's rename and its row reaching ``rows``, so the table is rebuilt from the
    files (the durable record), and ``rows`` made to agree with them. Nothing written: no table."""
    with deferred():
        folder.agree(rows, known)
        return folder.write_table(keys, cases, rows) if rows else []


def _bar(total: int, initial: int, name: str, progress: bool) -> Any:
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=name, unit="case", file=sys.stderr, dynamic_ncols=True)
