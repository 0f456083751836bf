"""Write a :class:`~visionsync.experiment.runner.RunResult` as a run folder, atomically: nothing
half-written ever looks like a finished result.

A run folder holds ``config.toml`` (the resolved config), ``timeseries.npz`` (plain arrays,
``numpy.load`` reads them; no pickles), ``metrics.json`` (status, message, metrics, scene facts)
and ``figures/*.png``. The folder is assembled under a temporary name beside its destination and
renamed into place at the end (:func:`visionsync.atomic.atomic_dir`); an existing non-empty
destination is never overwritten unless asked (``--force``), and then only by a complete result.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path

import numpy as np

from visionsync.atomic import OutputTarget, atomic_dir, atomic_write, write_json, write_text
from visionsync.config import dumps_config
from visionsync.environment import versions
from visionsync.experiment.metrics import compute_metrics
from visionsync.experiment.runner import RunResult
from visionsync.plots.run import run_figures, save_figure

__all__ = ["RUN_FILES", "result_metrics", "write_run", "save_arrays", "load_arrays"]

log = logging.getLogger(__name__)

#: What a run folder holds (``--force`` replaces a folder that holds nothing else).
RUN_FILES = ("config.toml", "timeseries.npz", "channels.json", "control.csv", "link.csv", "frames.csv",
             "metrics.json",
             "figures", "video.mp4")


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Save named arrays to an ``.npz`` atomically (names keep their '/' separators)."""

    def write(p: Path) -> None:
        with open(p, "wb") as f:
            # The stubs type **kwds like allow_pickle (bool); the arrays are what they take.
            np.savez_compressed(f, **arrays)  # type: ignore[arg-type]

    atomic_write(Path(path), write)


def load_arrays(path: Path) -> dict[str, np.ndarray]:
    """Arrays of a ``timeseries.npz``."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def stream_csvs(result: RunResult) -> dict[str, str]:
    """One CSV text per recorded stream: a header ``name[index] [unit]``, one row per sample."""
    by_stream: dict[str, list[dict[str, object]]] = {}
    for ch in result.channels:
        by_stream.setdefault(str(ch["stream"]), []).append(ch)
    out = {}
    for stream, chans in by_stream.items():
        cols, header = [], []
        for ch in chans:
            a = np.asarray(result.arrays[str(ch["name"])])
            a2 = a.reshape(len(a), int(np.prod(a.shape[1:], dtype=int)))  # a stream with no sample too
            unit = f" [{ch['unit']}]" if ch["unit"] else ""
            if a.ndim == 1:
                header.append(f"{ch['name']}{unit}")
            else:
                header += [f"{ch['name']}[{i}]{unit}" for i in range(a2.shape[1])]
            cols.append(a2)
        table = np.hstack(cols) if cols else np.zeros((0, 0))
        buf = io.StringIO()
        np.savetxt(buf, table, delimiter=",", fmt="%.17g", header=",".join(header), comments="")
        out[stream] = buf.getvalue()
    return out


def result_metrics(result: RunResult) -> dict[str, float]:
    """Metrics of a result (see :mod:`visionsync.experiment.metrics`)."""
    names = [a.name for a in result.config.arms]
    spaces = {n: result.config.controller.space for n in names}
    return compute_metrics(result.arrays, names, spaces, info=result.info, status=result.status)


def write_run(
    result: RunResult,
    out: Path | OutputTarget,
    figures: bool = True,
    video_camera: str | None = None,
) -> Path:
    """Write config, arrays, metrics, figures (and the video) of ``result`` as the folder ``out``.

    Everything, the video included, is written into a temporary folder that is renamed to
    ``out`` only when complete: an interrupted write leaves nothing that looks finished.

    Args:
        result: the run.
        out: the new folder (or its checked target, which may allow ``--force``).
        figures: write ``figures/*.png``.
        video_camera: also render ``video.mp4`` through this camera (None: no video).
    """
    target = (out if isinstance(out, OutputTarget)
              else OutputTarget(Path(out), "dir", owns=frozenset(RUN_FILES)))
    metrics = result_metrics(result)
    with atomic_dir(target) as tmp:
        write_text(tmp / "config.toml", dumps_config(result.config))
        save_arrays(tmp / "timeseries.npz", result.arrays)
        write_json(tmp / "channels.json", result.channels)
        for stream, text in stream_csvs(result).items():
            write_text(tmp / f"{stream}.csv", text)
        write_json(
            tmp / "metrics.json",
            {
                "name": result.config.name,
                "status": result.status,
                "message": result.message,
                "metrics": metrics,
                "info": result.info,
                "versions": versions(),
            },
        )
        if figures and result.arrays["t"].size > 1:
            names = [a.name for a in result.config.arms]
            spaces = {n: result.config.controller.space for n in names}
            for stem, fig in run_figures(
                result.arrays, names, spaces, result.info, result.config.name
            ).items():
                save_figure(fig, tmp / "figures" / f"{stem}.png")
        if video_camera is not None:
            from visionsync.experiment.run_video import write_run_video

            write_run_video(result, tmp / "video.mp4", camera=video_camera)
    log.info("wrote %s", target.path)
    return target.path
