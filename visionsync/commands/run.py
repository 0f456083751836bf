"""``visionsync run CONFIG.toml --out DIR``: one experiment, written as a run folder."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from visionsync.commands.args import add_force, add_hot_path, add_out, add_quiet, output_target, progress
from visionsync.errors import ConfigError

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig

#: Exit status of a run that diverged (its results are still written).
EXIT_DIVERGED = 3
#: A run of at least this many control ticks is announced as long before it starts.
LONG_RUN_TICKS = 10**8
#: Prefix that names a preset explicitly (``preset:pot_carry``).
PRESET_PREFIX = "preset:"

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("run", help="run one experiment config and write its results")
    p.add_argument(
        "config", help="experiment config (TOML file), or the name of a preset (`visionsync presets`; "
        "preset:NAME when a file of that name is in the way)"
    )
    add_out(p, "a new run folder", required=True)
    add_force(p, "an existing run folder (one that holds only run files)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--video", action="store_true", help="also render video.mp4 of the run (offscreen)")
    p.add_argument("--camera", help="camera of the video (default: overhead, else the scene's first)")
    add_quiet(p)
    add_hot_path(p)
    p.set_defaults(func=run)


def config_from_argument(arg: str) -> ExperimentConfig:
    """The config ``arg`` names: a TOML file, a preset, or ``preset:NAME``.

    A bare name that is both a preset and a file in the working directory is refused: neither
    silently shadows the other.
    """
    from visionsync.presets import load_preset, preset_names

    presets = preset_names()
    if arg.startswith(PRESET_PREFIX):
        return load_preset(arg[len(PRESET_PREFIX):])
    path = Path(arg)
    if arg in presets:
        if path.is_file():  # (a folder of that name, e.g. an earlier run's, is no config)
            raise ConfigError(
                f"{arg!r} is both a preset and a file in the working directory; write ./{arg} "
                f"for the file, or {PRESET_PREFIX}{arg} for the preset"
            )
        return load_preset(arg)
    if os.path.lexists(arg) or arg.endswith(".toml") or path.parent != Path("."):
        # (a link that leads nowhere is a file meant: its fault is named); a file that cannot be
        # read is refused before the configuration's stack is imported
        from visionsync.inputs import check_input_file

        check_input_file(arg, "config file", ConfigError)
        from visionsync.config import load_config

        return load_config(arg)
    raise ConfigError(f"no config file {arg!r} and no such preset; presets: {', '.join(presets)}")


def run(args: argparse.Namespace) -> int:
    if args.camera is not None and not args.video:
        raise ConfigError("--camera chooses the camera of the video: it needs --video")
    cfg = config_from_argument(args.config)  # a bad config is refused before the heavy imports
    from visionsync.config import unused_parts
    from visionsync.experiment.compiled import with_hot_path
    from visionsync.experiment.runner import simulate
    from visionsync.experiment.setup import build_experiment
    from visionsync.experiment.store import RUN_FILES, result_metrics, write_run

    cfg = with_hot_path(cfg, args.hot_path)
    for note in unused_parts(cfg):  # a part of the config that has no effect is not silent
        log.warning("%s", note)
    target = output_target(args.out, args, owns=RUN_FILES, key=("metrics.json",))
    exp = build_experiment(cfg)  # every scene and trajectory check, before any step
    camera = None
    if args.video:  # the camera and a GL backend are checked before the run, too
        from visionsync.experiment.run_video import default_camera
        from visionsync.geometry.camera import camera_id
        from visionsync.rendering.render import ensure_gl_backend

        camera = args.camera or default_camera(exp.scene.model)
        camera_id(exp.scene.model, camera)
        ensure_gl_backend()
    ticks = round(cfg.duration / cfg.timing.control_dt)
    if ticks >= LONG_RUN_TICKS:  # said before the work, not found out after hours
        log.warning("%s: %.3g control ticks (duration %g s / timing.control_dt %g s): a run of hours "
                    "or more; Ctrl-C stops it, leaving nothing", cfg.name, ticks, cfg.duration,
                    cfg.timing.control_dt)
    result = simulate(exp, progress=progress(args))
    write_run(result, target, figures=not args.no_figures, video_camera=camera)
    metrics = result_metrics(result)
    summary = {"status": result.status, "message": result.message, "out": str(args.out)}
    if not args.quiet:
        print(json.dumps(summary))
        for key in sorted(metrics):
            if key.startswith(("rmse", "max_abs", "rms_")):
                print(f"  {key:40s} {metrics[key]:.6g}")
    if result.status != "ok":
        print(f"visionsync run: {result.message}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0
