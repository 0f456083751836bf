"""``visionsync compare [PRESET|CONFIG.toml] --out DIR``: one task under every feedback mode,
with and without synchronization, written as a result page."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from typing import TYPE_CHECKING, Any

from visionsync.commands.args import add_force, add_out, add_quiet, add_workers, output_target
from visionsync.commands.run import config_from_argument
from visionsync.errors import ConfigError

if TYPE_CHECKING:
    from visionsync.comparison.compare import Done
    from visionsync.config import ExperimentConfig

__all__ = ["register", "compare", "DEFAULT_PRESET", "FALLBACK_PRESET", "default_config", "EXIT_STOPPED"]

log = logging.getLogger(__name__)

#: The camera modes' estimators by default (``comparison.compare.ESTIMATORS``, which a test holds
#: equal: the parser is built without importing the comparison).
ESTIMATORS = ("dynamics", "kalman")
#: The most seeds a comparison runs (``comparison.seeds.MAX_SEEDS``, held equal by a test).
MAX_SEEDS = 10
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
  videos/*.mp4    the best camera mode's sync run by default (--no-video: none; --video MODE:
                  others), each with its poster frame (.png)
  The terminal shows the headline (its ranking criterion first) and the key metrics in 100
  columns, then what each mode is (--all-metrics: every metric); a line per finished run while
  it works (a bar on a terminal).

ranking:
  by the RMS synchronization error after the start-up transient (--transient, by default
  5 / lambda_min(Lambda), 0.5 s for the case study) of the synchronized runs of real feedback
  that finish with the grasp held; a winner only where its margin exceeds the spread across
  the seeds (--seeds N, at most {MAX_SEEDS}); ideal is the reference, not a contender.

exit status:
  0    every run finished, or --allow-stopped
  {EXIT_STOPPED}    a run stopped (diverged, or lost a point with fallback stop): everything is written,
       each stop a row of the comparison with its cause; --allow-stopped makes this 0 (also
       when no synchronized run finishes: the page says so and ranks nothing)
  2    bad input or an unusable --out, found before any run; nothing is written
  4, 130, 143, 1   as for every command (see visionsync --help)

examples:
  visionsync compare --out results/compare --allow-stopped
  visionsync compare pot_carry_vision --out results/cmp --video --video vision:nosync --quiet
  visionsync compare --out results/seeds --seeds 5 --pixel-noise 2 --allow-stopped
  visionsync compare two_cameras.toml --columns columns.toml --out results/own

columns of your own (--columns FILE.toml; each entry one column, after the others):
  [[columns]]
  mode = "fused"               # vision, vision_only or fused: the preset's joint sensor and bases
  sensors = ["side", "top"]    # the config's sensors of points it reads, in the cameras' place
  estimator = "dynamics"       # an estimator kind that takes points (column fused@side+top:dynamics)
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
    p.add_argument("--no-video", action="store_true", help="make no video (by default the best camera "
                   "mode's sync run is filmed where a camera mode runs and a GL backend renders)")
    p.add_argument("--camera", help="camera of the video (default: the config's first loop camera, "
                   "else the scene's)")
    p.add_argument("--seeds", default="1", metavar="N",
                   help=f"run every run with the seeds S .. S+N-1 (S: the config's seed), 1 to {MAX_SEEDS}: "
                   "every metric as the mean and range over them, every claim checked on each (default 1)")
    p.add_argument("--pixel-noise", type=float, default=None, metavar="SIGMA",
                   help="set every loop camera's pixel noise [grey levels] (noise-free cameras give the "
                   "same numbers on every seed)")
    p.add_argument("--transient", type=float, default=None, metavar="S",
                   help="start of the steady part [s] (default 5 / lambda_min(Lambda) of the config's "
                   "gains); must fall inside the run")
    p.add_argument("--estimators", default=",".join(ESTIMATORS), metavar="KINDS",
                   help="comma list of the camera modes' estimators, one column each, in this order "
                   f"(default {','.join(ESTIMATORS)}: the dynamics-model filter and beside it the kinematic "
                   "point filter; valid: every estimator.kind but passthrough, which an unknown one's "
                   "message lists)")
    p.add_argument("--column", action="append", default=[], metavar="MODE@SENSORS:ESTIMATOR",
                   help="a column of your own after the others (repeatable): a camera mode with the "
                   "config's sensors of points of those names (joined by +) in the cameras' place, e.g. "
                   "vision@mocap:dynamics")
    p.add_argument("--columns", metavar="FILE.toml",
                   help="columns of your own from a TOML file, after --column's: each [[columns]] entry a "
                   "camera mode (mode = vision, vision_only or fused), the config's sensors of points it "
                   "reads (sensors = [names]) and its estimator (estimator = KIND)")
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
    from visionsync.comparison.compare import check_estimators

    try:
        return check_estimators(e.strip() for e in text.split(",") if e.strip())
    except ConfigError as exc:
        raise ConfigError(f"--estimators {text!r}: {exc}") from None


def _columns_file(path: str | None) -> tuple[str, ...]:
    """The names of the user's columns of ``--columns FILE`` (none without it)."""
    from visionsync.comparison.compare import columns_from_toml
    from visionsync.inputs import read_text

    if path is None:
        return ()
    return columns_from_toml(read_text(path, "columns file", ConfigError), f"--columns {path}")


def compare(args: argparse.Namespace) -> int:
    """``--quiet``: errors only, here and in the workers (they log at this process's level, which
    :func:`visionsync.commands.args.quiet_logging` sets for the command)."""
    from visionsync.comparison.seeds import check_seeds

    videos = args.video or []
    if args.camera is not None and not videos:
        raise ConfigError("--camera chooses the camera of the video: it needs --video")
    if args.no_video and videos:
        raise ConfigError("--no-video and --video contradict each other: give one")
    seeds = check_seeds(args.seeds)
    # a config that is not there is refused before the comparison's stack is imported
    cfg = default_config() if args.config is None else config_from_argument(args.config)
    from visionsync.comparison.compare import (
        COMPARE_FILES,
        all_ok,
        any_sync_finished,
        check_estimators,
        check_transient,
        run_compare,
        with_pixel_noise,
    )

    estimators = _estimators(",".join([args.estimators, *args.column]))
    estimators = check_estimators((*estimators, *_columns_file(args.columns)))  # each entry checked
    cfg = with_pixel_noise(cfg, args.pixel_noise)
    check_transient(cfg, args.transient)  # refused at load, before the output is touched
    target = output_target(args.out, args, owns=COMPARE_FILES, key=("compare.json",))
    t0 = time.perf_counter()
    named = [v for v in videos if v]
    video: bool | str | list[str] = (
        (named + ([""] if "" in videos else [])) if named else True if videos else
        False if args.no_video else "default")
    argv = getattr(args, "argv", None)
    command = ["visionsync", *(argv if argv is not None else sys.argv[1:])]
    with _Progress(not args.quiet, sys.stderr.isatty()) as progress:
        res = run_compare(cfg, target, workers=args.workers, video=video, video_camera=args.camera,
                          estimators=estimators, command=command, seeds=seeds, transient_s=args.transient,
                          on_done=progress)
    stopped = not all_ok(res.document)
    if not args.quiet:
        print(res.table)
        if args.all_metrics:
            print("\nAll metrics:\n")
            print(res.all_metrics)
        took = time.perf_counter() - t0
        print(f"\nwrote {res.path} in {took:.1f} s (open {res.path / 'report.html'})")
        if not any_sync_finished(res.document):
            print("visionsync compare: note: no synchronized run of real feedback finished: nothing is "
                  "ranked",
                  file=sys.stderr)
        if stopped:
            print(f"visionsync compare: note: some runs stopped; their rows hold what they recorded and why "
                  f"(exit status {0 if args.allow_stopped else EXIT_STOPPED}"
                  f"{'' if args.allow_stopped else '; --allow-stopped makes it 0'})", file=sys.stderr)
    return EXIT_STOPPED if stopped and not args.allow_stopped else 0


class _Progress:
    """A line per finished run on stderr (a bar where stderr is a terminal); nothing when quiet."""

    def __init__(self, shown: bool, tty: bool) -> None:
        self.shown, self.tty = shown, tty
        self.bar: Any = None  # a tqdm bar while runs finish on a terminal

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()

    def __call__(self, done: Done) -> None:
        if not self.shown:
            return
        o, key = done.outcome, done.key
        what = " ".join(str(k) for k in key[:2])
        if key[2:]:  # the seed last; a counterfactual's variant before it
            what += f" ({', '.join([*(str(k) for k in key[2:-1]), f'seed {key[-1]}'])})"
        how = "ok" if o.status == "ok" else f"{o.status} at {o.stop.t:.2f} s" if o.stop else o.status
        text = f"{what}: {how}, {o.wall_s:.1f} s"
        if not self.tty:
            print(f"compare: run {done.index}/{done.total} done: {text}", file=sys.stderr, flush=True)
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=done.total, desc="compare", unit="run", file=sys.stderr)
        self.bar.set_postfix_str(text, refresh=False)
        self.bar.update(1)
        if done.index == done.total:
            self.bar.close()
            self.bar = None
