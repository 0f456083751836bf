"""``visionsync reproduce --out DIR``: the thesis's four studies, figures and summary."""

from __future__ import annotations

import argparse
import sys
import time

from visionsync.commands.args import (
    add_force,
    add_hot_path,
    add_out,
    add_quiet,
    add_workers,
    output_target,
    progress,
)
from visionsync.commands.run import EXIT_DIVERGED


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("reproduce", help="re-run the thesis's studies of ch. 3-5 (figures, summary.json)")
    add_out(p, "a new reproduce folder", required=True)
    add_force(p, "an existing reproduce folder (one that holds only its own files)")
    add_workers(p)
    add_quiet(p)
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument(
        "--sensitivity",
        action="store_true",
        help="instead: re-run every study under each interpretation variant (docs/reproduction.md)",
    )
    add_hot_path(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from visionsync.reproduction.reproduce import REPRODUCE_FILES, reproduce, sensitivity, summary_table

    target = output_target(args.out, args, owns=REPRODUCE_FILES, key=("summary.json", "sensitivity.json"))
    t0 = time.perf_counter()
    if args.sensitivity:
        sensitivity(target, workers=args.workers, progress=progress(args), hot_path=args.hot_path)
        if not args.quiet:
            print((target.dest / "sensitivity.md").read_text(encoding="utf-8"))
            print(f"wrote {args.out}/sensitivity.json in {time.perf_counter() - t0:.1f} s")
        return 0
    summ = reproduce(
        target, workers=args.workers, progress=progress(args), figures=not args.no_figures,
        hot_path=args.hot_path,
    )
    if not args.quiet:
        print(summary_table(summ))
        print(f"wrote {args.out}/summary.json and figures in {time.perf_counter() - t0:.1f} s")
    bad = [f"{sid}/{run}" for sid, s in summ.items() for run, st in s["status"].items() if st != "ok"]
    if bad:
        print(f"visionsync reproduce: diverged runs: {', '.join(bad)}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0
