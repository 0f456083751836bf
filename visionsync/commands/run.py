"""``visionsync run CONFIG.toml --out DIR``: one experiment, written as a run folder."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from visionsync.config import ExperimentConfig, load_config
from visionsync.errors import ConfigError
from visionsync.experiment.results import check_output_dir
from visionsync.experiment.runner import simulate
from visionsync.experiment.setup import build_experiment
from visionsync.experiment.store import result_metrics, write_run
from visionsync.presets import load_preset, preset_names

#: Exit status of a run that diverged (its results are still written).
EXIT_DIVERGED = 3


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("run", help="run one experiment config and write its results")
    p.add_argument(
        "config", help="experiment config (TOML file), or the name of a preset (`visionsync presets`)"
    )
    p.add_argument("--out", type=Path, required=True, help="new output folder")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--video", action="store_true", help="also render video.mp4 of the run (offscreen)")
    p.add_argument("--camera", help="camera of the video (default: overhead, else the scene's first)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _config(arg: str) -> ExperimentConfig:
    if Path(arg).is_file() or arg.endswith(".toml"):
        return load_config(arg)
    if arg in preset_names():
        return load_preset(arg)
    raise ConfigError(f"no config file {arg!r} and no such preset; presets: {', '.join(preset_names())}")


def run(args: argparse.Namespace) -> int:
    cfg = _config(args.config)
    check_output_dir(args.out)
    exp = build_experiment(cfg)  # every scene and trajectory check, before any step
    if args.video:  # the camera and a GL backend are checked before the run, too
        from visionsync.experiment.run_video import default_camera
        from visionsync.geometry.camera import camera_id
        from visionsync.rendering.render import ensure_gl_backend

        camera = args.camera or default_camera(exp.plant.model)
        camera_id(exp.plant.model, camera)
        ensure_gl_backend()
    result = simulate(exp, progress=not args.quiet and sys.stderr.isatty())
    write_run(result, args.out, figures=not args.no_figures)
    if args.video:
        from visionsync.experiment.run_video import write_run_video

        write_run_video(result, args.out / "video.mp4", camera=camera)
    metrics = result_metrics(result)
    summary = {"status": result.status, "message": result.message, "out": str(args.out)}
    print(json.dumps(summary))
    for key in sorted(metrics):
        if key.startswith(("rmse", "max_abs", "rms_")):
            print(f"  {key:40s} {metrics[key]:.6g}")
    if result.status != "ok":
        print(f"visionsync run: {result.message}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0
