"""``visionsync consistency CONFIG --seeds N``: the dynamics filter's NEES and NIS against their
chi-square bounds over N runs, and its RMS errors of q, q̇ and d."""

from __future__ import annotations

import argparse
import sys
import time

from visionsync.commands.args import (
    add_force,
    add_max_cases,
    add_out,
    add_quiet,
    add_workers,
    count,
    number,
    output_target,
    seed,
)
from visionsync.commands.run import EXIT_DIVERGED, config_from_argument
from visionsync.errors import ConfigError
from visionsync.inputs import MAX_CASES_CEILING

__all__ = ["register", "consistency"]

#: What ``--out`` holds.
CONSISTENCY_FILES = ("consistency.json",)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "consistency",
        help="is the dynamics filter tuned? NEES and NIS over N seeds against their 95 %% chi-square bounds",
        description="Runs CONFIG (estimator.kind = 'dynamics') with seeds S .. S + N - 1, recorded at the "
        "control rate, and prints per arm: the N-run average NEES of [q, q_dot] against the simulator's true "
        "joint state (4 dof) and the NIS of every camera point and encoder reading (2 dof each), each "
        "against the two-sided 95 %% interval chi2(N dof) / N, with the fraction of the run (after --skip) "
        "inside, above and below it; and the RMS errors of q, q_dot and d (d against what the nominal "
        "model needs to explain the true motion of each control tick). Exit status 3 when a run did not "
        "finish ok (the statistics are over what every run recorded).",
    )
    p.add_argument("config", metavar="CONFIG", help="experiment config (TOML file) or preset name")
    p.add_argument("--seeds", type=count(1, MAX_CASES_CEILING), default=20, metavar="N",
                   help="runs, N >= 2 (default 20; at most --max-cases)")
    p.add_argument("--seed", type=seed, default=0, metavar="S", help="the first seed (default 0)")
    p.add_argument("--skip", type=number(0.0, unit=" s"), default=0.5, metavar="T",
                   help="the start-up transient left out of the statistics [s] (default 0.5)")
    add_workers(p)
    add_max_cases(p, "--seeds")
    add_out(p, "a new folder for consistency.json (default: none)")
    add_force(p, "the result in --out (a folder that holds only consistency.json)")
    add_quiet(p)
    p.set_defaults(func=consistency)


def consistency(args: argparse.Namespace) -> int:
    if args.seeds < 2:
        raise ConfigError(
            f"--seeds {args.seeds}: consistency needs at least 2 seeds (the chi-square bounds of an "
            "average over N runs)"
        )
    if args.seeds > args.max_cases:  # counted before a seed is listed
        raise ConfigError(f"--seeds {args.seeds:,} runs more than the limit of {args.max_cases:,}; lower "
                          "--seeds, or raise the limit with --max-cases N")
    cfg = config_from_argument(args.config)
    if cfg.estimator.kind != "dynamics":
        raise ConfigError(
            f"{args.config}: consistency measures the dynamics filter; estimator.kind must be 'dynamics', "
            f"got {cfg.estimator.kind!r}"
        )
    if args.skip >= cfg.duration:
        raise ConfigError(f"--skip {args.skip:g} s leaves nothing of the {cfg.duration:g} s run")
    from visionsync.comparison.consistency import (  # SciPy and the runner: after the checks above
        check_runs,
        consistency_runs,
        consistency_table,
        not_ok,
        summarize,
    )

    check_runs(cfg, args.seeds)  # what every run keeps, in memory at once, before the first
    target = (output_target(args.out, args, owns=CONSISTENCY_FILES, key=CONSISTENCY_FILES)
              if args.out is not None else None)
    t0 = time.perf_counter()
    runs = consistency_runs(cfg, range(args.seed, args.seed + args.seeds), workers=args.workers)
    summary = summarize(runs, [a.name for a in cfg.arms], skip=args.skip)
    if not args.quiet:
        print(consistency_table(summary))
        print(f"\n{len(runs)} runs in {time.perf_counter() - t0:.1f} s")
    if target is not None:
        from visionsync.atomic import atomic_dir, write_json

        with atomic_dir(target) as tmp:
            write_json(tmp / "consistency.json", {"config": args.config, **summary})
        if not args.quiet:
            print(f"wrote {target.path / 'consistency.json'}")
    bad = not_ok(runs)
    if bad:  # as every command: a run that diverged is exit status 3, its results written
        print(f"visionsync consistency: {bad}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0
