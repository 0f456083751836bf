"""``visionsync tune [BASE] --latency L``: the synchronous controller's gains (Λ, K_d, K_ε, β) of
least max synchronization error at a stated latency, beside the thesis's, with their margins to
instability."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from visionsync.commands.args import (
    add_force,
    add_max_cases,
    add_out,
    add_quiet,
    add_workers,
    count,
    number,
    output_target,
    progress,
    seed,
)
from visionsync.commands.run import EXIT_DIVERGED, config_from_argument
from visionsync.inputs import MAX_CASES_CEILING
from visionsync.sweep.tune_defaults import BOX_FACTOR, DEFAULT_PRESET, DEFAULT_TORQUE_MAX
from visionsync.sweep.tune_margin import MARGIN_FACTOR, MARGIN_RESOLUTION_S, MARGIN_TOP_S

__all__ = ["register", "tune"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "tune",
        help="search the gains (Λ, K_d, K_ε, β) of least max sync error at a stated latency, "
        "subject to stability and a torque bound; tuned beside the thesis's, with the latency margin",
        description="Searches Λ, K_d, K_ε, β (both arms alike) in log space, each within 1/F–F× the "
        "thesis's (--box F, default 10: Λ 1–100 1/s, K_d 8–800 N m s, K_ε 1–100 N/m, β 7.5–750 1/s): "
        "the thesis's gains (Λ 10, K_d 80, K_ε 10, β 75), a "
        "seeded Sobol' screen of half the budget, then a compass search. Objective: the worst "
        "max_abs_sync_error_m over the seeds; a candidate whose run does not finish ok, or whose peak "
        f"torque exceeds --torque-max, is never chosen. Margin: the largest latency (bisected over 0 to "
        f"max({MARGIN_FACTOR:g} L, {MARGIN_TOP_S * 1e3:g} ms), at most half the run, to "
        f"{MARGIN_RESOLUTION_S * 1e3:g} ms) at which every seed's run still finishes ok, minus L.",
    )
    p.add_argument(
        "base", nargs="?", default=None, metavar="BASE",
        help=f"experiment config (TOML file) or preset name; its gains are replaced (default: the "
        f"camera_latency study's camera loop: {DEFAULT_PRESET} on the lumped scene pot_carry_vertical, "
        "fast sensing, feedback vision through the 60 Hz side camera)",
    )
    p.add_argument(
        "--latency", type=number(0.0, unit=" s"), metavar="L",
        help="latency the gains are tuned for [s], set on every loop camera (a base whose feedback is "
        "not through cameras: feedback.latency); default: the base's own (one frame, 16.7 ms, for the "
        "default base)",
    )
    p.add_argument("--noise", type=number(0.0, unit=" grey levels"), metavar="SIGMA",
                   help="the loop cameras' pixel_noise [grey levels] (default: the base's)")
    p.add_argument("--delay", type=number(0.0, unit=" s"), metavar="D",
                   help="the link's one-way delay between the controllers [s] (default: the base's)")
    p.add_argument("--torque-max", type=_above(0.0, " N m"), default=DEFAULT_TORQUE_MAX, metavar="N",
                   help=f"peak torque bound [N m] (default {DEFAULT_TORQUE_MAX:g}, the thesis's Fig. 3.10)")
    p.add_argument("--object-max", type=_above(0.0, " m"), metavar="M",
                   help="also bound the pot's max position error, max_abs_object_error_m [m] (default: "
                   "none; without it the search may trade the carry's tracking for synchronization)")
    p.add_argument("--box", type=_above(1.0), default=BOX_FACTOR, metavar="F",
                   help=f"each gain within [1/F, F]x the thesis's, in log space (default {BOX_FACTOR:g})")
    p.add_argument("--budget", type=count(1, MAX_CASES_CEILING), default=64, metavar="N",
                   help="candidates the search evaluates, the thesis's included (default 64; margins aside)")
    p.add_argument("--seeds", type=count(1, MAX_CASES_CEILING), default=1, metavar="N",
                   help="run seeds per candidate, --seed .. --seed + N - 1 (default 1)")
    p.add_argument("--seed", type=seed, default=0, metavar="S",
                   help="seed of the Sobol' screen and the first run seed (default 0)")
    add_workers(p)
    add_max_cases(p, "--budget x --seeds")
    add_out(p, "a new folder for tune.json and tune.md (default: none)")
    add_force(p, "the results in --out (a folder that holds only tune files)")
    add_quiet(p)
    p.set_defaults(func=tune)


def _above(lo: float, unit: str = "") -> Callable[[str], float]:
    """A finite number > ``lo`` (the strict bound :func:`number` does not give)."""

    def parse(text: str) -> float:
        value = number(lo, unit=unit)(text)
        if value == lo:
            raise argparse.ArgumentTypeError(f"must be a number > {lo:g}{unit}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def tune(args: argparse.Namespace) -> int:
    if args.base is not None and args.base.endswith(".toml"):  # a file refused before the stack
        from visionsync.errors import ConfigError
        from visionsync.inputs import check_input_file

        check_input_file(args.base, "config file", ConfigError)
    from visionsync.sweep.tune import Conditions, SearchSpace, base_latency, default_base, run_tune, tune_size
    from visionsync.sweep.tune_report import TUNE_FILES, tune_table, write_tune

    tune_size(args.budget, args.seeds, args.max_cases)  # before the seeds are even listed
    base = default_base() if args.base is None else config_from_argument(args.base)
    name = args.base or f"{DEFAULT_PRESET} (pot_carry_vertical, fast sensing)"
    cond = Conditions(
        latency=base_latency(base) if args.latency is None else args.latency,
        noise=args.noise,
        delay=args.delay,
        torque_max=args.torque_max,
        object_max=args.object_max,
        seeds=tuple(range(args.seed, args.seed + args.seeds)),
    )
    target = (output_target(args.out, args, owns=TUNE_FILES, key=("tune.json",))
              if args.out is not None else None)
    res = run_tune(
        base,
        cond,
        budget=args.budget,
        seed=args.seed,
        workers=args.workers,
        space=SearchSpace(factor=args.box),
        base_name=name,
        progress=progress(args),
        max_cases=args.max_cases,
    )
    if not args.quiet:
        print(tune_table(res))
    written = f"; wrote {', '.join(str(p) for p in write_tune(res, target))}" if target is not None else ""
    if not args.quiet:
        print(f"\n{res.wall_s:.1f} s on {res.backend} ({res.workers} workers){written}")
    if res.best is None:
        print("visionsync tune: no candidate is feasible; tune.json says why each stopped", file=sys.stderr)
        return EXIT_DIVERGED
    return 0
