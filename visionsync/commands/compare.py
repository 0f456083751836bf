"""``visionsync compare [PRESET|CONFIG.toml] --out DIR``: one task under every feedback mode,
with and without synchronization, side by side."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from visionsync.commands.args import add_force, count, output_target
from visionsync.commands.run import config_from_argument
from visionsync.config import ExperimentConfig
from visionsync.errors import ConfigError
from visionsync.experiment.compare import COMPARE_FILES, ESTIMATORS, all_ok, check_estimators, run_compare
from visionsync.presets import load_preset, preset_names

__all__ = ["register", "compare", "DEFAULT_PRESET", "FALLBACK_PRESET", "default_config"]

log = logging.getLogger(__name__)

#: The default: the case study's pot carry with its camera in the loop.
DEFAULT_PRESET = "pot_carry_vision"
#: Until that preset exists: the pot carry without cameras (the camera modes are skipped).
FALLBACK_PRESET = "pot_carry"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "compare", help="one task under every feedback mode (ideal, encoder, vision, vision_only, "
        "fused), with and without synchronization; table, figures, report.html",
    )
    p.add_argument(
        "config", nargs="?", default=None,
        help=f"experiment config (TOML file) or preset name (default: {DEFAULT_PRESET}, or "
        f"{FALLBACK_PRESET} where that preset is not installed)",
    )
    p.add_argument("--out", type=Path, required=True, help="new output folder")
    add_force(p, "an existing compare folder (one that holds only compare files)")
    p.add_argument("--video", action="store_true",
                   help="also render video.mp4: the camera view of the vision sync run with its "
                   "detections and estimates")
    p.add_argument("--camera", help="camera of the video (default: the config's first loop camera, "
                   "else the scene's)")
    p.add_argument("--estimators", type=_estimators, default=ESTIMATORS, metavar="NAMES",
                   help="comma list of the camera modes' estimators, one column each, in this order (default "
                   f"{','.join(ESTIMATORS)}: the dynamics-model filter and beside it the kinematic point "
                   "filter; also finite_difference)")
    p.add_argument("--workers", type=count(1), default=2, help="processes running the runs (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=compare)


def _estimators(text: str) -> tuple[str, ...]:
    try:
        return check_estimators(e.strip() for e in text.split(",") if e.strip())
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def default_config() -> ExperimentConfig:
    """The default preset (its camera-less fallback until it exists, with a note)."""
    if DEFAULT_PRESET in preset_names():
        return load_preset(DEFAULT_PRESET)
    log.warning("compare: preset %r is not installed yet; comparing %r, whose camera modes are skipped",
                DEFAULT_PRESET, FALLBACK_PRESET)
    return load_preset(FALLBACK_PRESET)


def compare(args: argparse.Namespace) -> int:
    if args.camera is not None and not args.video:
        raise ConfigError("--camera chooses the camera of the video: it needs --video")
    cfg = default_config() if args.config is None else config_from_argument(args.config)
    target = output_target(args.out, args, owns=COMPARE_FILES)
    t0 = time.perf_counter()
    res = run_compare(cfg, target, workers=args.workers, video=args.video,
                      progress=not args.quiet and sys.stderr.isatty(), video_camera=args.camera,
                      estimators=args.estimators)
    print(res.table)
    print(f"\nwrote {res.path} in {time.perf_counter() - t0:.1f} s")
    if not all_ok(res.document):
        # A mode that diverges is a finding of the comparison, not a failure of the command.
        print("visionsync compare: note: some runs did not finish; their rows hold what they recorded "
              "and why they stopped", file=sys.stderr)
    return 0
