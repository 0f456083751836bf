"""Write a :class:`~visionsync.experiment.runner.RunResult` as a run folder."""

from __future__ import annotations

import logging
from pathlib import Path

from visionsync.config import dumps_config
from visionsync.experiment.metrics import compute_metrics
from visionsync.experiment.results import atomic_dir, save_arrays, write_json, write_text
from visionsync.experiment.runner import RunResult
from visionsync.plots.run import run_figures, save_figure

__all__ = ["result_metrics", "write_run"]

log = logging.getLogger(__name__)


def result_metrics(result: RunResult) -> dict[str, float]:
    """Metrics of a result (see :mod:`visionsync.experiment.metrics`)."""
    names = [a.name for a in result.config.arms]
    spaces = {n: result.config.controller.space for n in names}
    return compute_metrics(result.arrays, names, spaces)


def write_run(result: RunResult, out: Path, figures: bool = True) -> Path:
    """Write config, arrays, metrics and figures of ``result`` to the new folder ``out``."""
    out = Path(out)
    metrics = result_metrics(result)
    with atomic_dir(out) as tmp:
        write_text(tmp / "config.toml", dumps_config(result.config))
        save_arrays(tmp / "timeseries.npz", result.arrays)
        write_json(
            tmp / "metrics.json",
            {
                "name": result.config.name,
                "status": result.status,
                "message": result.message,
                "metrics": metrics,
                "info": result.info,
            },
        )
        if figures and result.arrays["t"].size > 1:
            names = [a.name for a in result.config.arms]
            spaces = {n: result.config.controller.space for n in names}
            for stem, fig in run_figures(
                result.arrays, names, spaces, result.info, result.config.name
            ).items():
                save_figure(fig, tmp / "figures" / f"{stem}.png")
    log.info("wrote %s", out)
    return out
