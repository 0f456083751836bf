"""``visionsync compare [PRESET|CONFIG.toml] --out DIR``: one task under every feedback mode,
with and without synchronization, written as a result page."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from typing import TYPE_CHECKING

from visionsync.commands.args import add_force, add_out, add_quiet, add_workers, output_target, progress
from visionsync.commands.run import config_from_argument
from visionsync.errors import ConfigError

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig

__all__ = ["register", "compare", "DEFAULT_PRESET", "FALLBACK_PRESET", "default_config", "EXIT_STOPPED"]

log = logging.getLogger(__name__)

#: The camera modes' estimators by default (``experiment.compare.ESTIMATORS``, which a test holds
#: equal: the parser is built without importing the comparison).
ESTIMATORS = ("dynamics", "kalman")
#: The default: the case study's pot carry with its camera in the loop.
DEFAULT_PRESET = "pot_carry_vision"
#: Until that preset exists: the pot carry without cameras (the camera modes are skipped).
FALLBACK_PRESET = "pot_carry"
#: Exit status when a run stopped (every command's "a run diverged; its results are written").
EXIT_STOPPED = 3

_EPILOG = f"""\
modes (columns; each camera mode once per --estimators kind, e.g. fused:kalman):
  ideal        the true joint state: the reference (the config's base error removed)
  encoder      quantized encoders, rates by a filtered difference, hand-measured bases
  vision       the loop camera for the end effectors, the encoders for the joint angles
  vision_only  the camera alone (elbow and end-effector markers)
  fused        encoders every tick and the camera in one filter that estimates the base's bias
  Each mode runs twice: sync (the config's cross coupling) and nosync (coupling none).

outputs (in --out, written whole or not at all):
  report.html     the result page: the result in words, key metrics, every metric, what each
                  mode is, figures, video, provenance; one file, nothing fetched
  compare.json    every run's metrics (SI), status, cause, lost points; headline, versions
  compare.md      the same as Markdown
  configs/*.toml  each run's resolved config (visionsync run accepts it)
  figures/*.png   the figures (150 dpi, 1350 px wide)
  videos/*.mp4    with --video, each with its poster frame (.png)
  The terminal shows the headline and the key metrics in 100 columns (--all-metrics: all).

exit status:
  0    every run finished, or --allow-stopped
  {EXIT_STOPPED}    a run stopped (diverged, or lost a point with fallback stop): everything is written,
       each stop a row of the comparison with its cause; --allow-stopped makes this 0
  2    bad input or an unusable --out, found before any run; nothing is written
  4, 130, 143, 1   as for every command (see visionsync --help)

examples:
  visionsync compare --out results/compare --allow-stopped
  visionsync compare pot_carry_vision --out results/cmp --video --video vision:nosync --quiet
"""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "compare", help="one task under every feedback mode (ideal, encoder, vision, vision_only, "
        "fused), with and without synchronization; a result page (report.html), tables, figures",
        description="Run one task under every feedback mode, each with and without synchronization\n"
        "(same task, gains and seed), and write what it shows: which feedback holds the pot best,\n"
        "what synchronization buys and costs, and why a mode stops.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "config", nargs="?", default=None,
        help=f"experiment config (TOML file) or preset name (default: {DEFAULT_PRESET}, or "
        f"{FALLBACK_PRESET} where that preset is not installed); it needs two arms and "
        "controller.coupling kind 'cross'",
    )
    add_out(p, "a new compare folder", required=True)
    add_force(p, "an existing compare folder (one that holds only compare files)")
    p.add_argument("--video", action="append", nargs="?", const="", default=None,
                   metavar="MODE[:sync|nosync]",
                   help="film a camera mode's run through its loop camera (detections, true points, "
                   "estimates with covariance): videos/COLUMN_RUN.mp4. Without a value: the best camera "
                   "mode's sync run, the whole run. Repeatable; MODE may name the estimator "
                   "(vision:kalman:nosync); sync by default")
    p.add_argument("--camera", help="camera of the video (default: the config's first loop camera, "
                   "else the scene's)")
    p.add_argument("--estimators", default=",".join(ESTIMATORS), metavar="KINDS",
                   help="comma list of the camera modes' estimators, one column each, in this order "
                   f"(default {','.join(ESTIMATORS)}: the dynamics-model filter and beside it the kinematic "
                   "point filter; valid: every estimator.kind but passthrough, which an unknown one's "
                   "message lists)")
    add_workers(p)
    p.add_argument("--all-metrics", action="store_true", help="also print the table of every metric")
    p.add_argument("--allow-stopped", action="store_true",
                   help=f"exit 0 when a run stopped (default {EXIT_STOPPED}: the stops are written "
                   "either way)")
    add_quiet(p)
    p.set_defaults(func=compare)


def default_config() -> ExperimentConfig:
    """The default preset (its camera-less fallback until it exists, with a note)."""
    from visionsync.presets import load_preset, preset_names

    if DEFAULT_PRESET in preset_names():
        return load_preset(DEFAULT_PRESET)
    log.warning("compare: preset %r is not installed yet; comparing %r, whose camera modes are skipped",
                DEFAULT_PRESET, FALLBACK_PRESET)
    return load_preset(FALLBACK_PRESET)


def _estimators(text: str) -> tuple[str, ...]:
    from visionsync.experiment.compare import check_estimators

    try:
        return check_estimators(e.strip() for e in text.split(",") if e.strip())
    except ConfigError as exc:
        raise ConfigError(f"--estimators {text!r}: {exc}") from None


def compare(args: argparse.Namespace) -> int:
    """``--quiet``: errors only, here and in the workers (they log at this process's level, which
    :func:`visionsync.commands.args.quiet_logging` sets for the command)."""
    from visionsync.experiment.compare import COMPARE_FILES, all_ok, run_compare

    videos = args.video or []
    if args.camera is not None and not videos:
        raise ConfigError("--camera chooses the camera of the video: it needs --video")
    estimators = _estimators(args.estimators)
    cfg = default_config() if args.config is None else config_from_argument(args.config)
    target = output_target(args.out, args, owns=COMPARE_FILES, key=("compare.json",))
    t0 = time.perf_counter()
    named = [v for v in videos if v]
    video: bool | list[str] = (named + ([""] if "" in videos else [])) if named else bool(videos)
    argv = getattr(args, "argv", None)
    command = ["visionsync", *(argv if argv is not None else sys.argv[1:])]
    res = run_compare(cfg, target, workers=args.workers, video=video,
                      progress=progress(args), video_camera=args.camera,
                      estimators=estimators, command=command)
    stopped = not all_ok(res.document)
    if not args.quiet:
        print(res.table)
        if args.all_metrics:
            print("\nAll metrics:\n")
            print(res.all_metrics)
        print(f"\nwrote {res.path} in {time.perf_counter() - t0:.1f} s (open {res.path / 'report.html'})")
        if stopped:
            print(f"visionsync compare: note: some runs stopped; their rows hold what they recorded and why "
                  f"(exit status {0 if args.allow_stopped else EXIT_STOPPED}"
                  f"{'' if args.allow_stopped else '; --allow-stopped makes it 0'})", file=sys.stderr)
    return EXIT_STOPPED if stopped and not args.allow_stopped else 0
