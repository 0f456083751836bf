"""``visionsync run CONFIG.toml --out DIR``: one experiment, written as a run folder."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from visionsync.config import load_config
from visionsync.experiment.results import check_output_dir
from visionsync.experiment.runner import simulate
from visionsync.experiment.setup import build_experiment
from visionsync.experiment.store import result_metrics, write_run

#: Exit status of a run that diverged (its results are still written).
EXIT_DIVERGED = 3


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("run", help="run one experiment config and write its results")
    p.add_argument("config", type=Path, help="experiment config (TOML); see `visionsync presets`")
    p.add_argument("--out", type=Path, required=True, help="new output folder")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    check_output_dir(args.out)
    exp = build_experiment(cfg)  # every scene and trajectory check, before any step
    result = simulate(exp, progress=not args.quiet and sys.stderr.isatty())
    write_run(result, args.out, figures=not args.no_figures)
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
