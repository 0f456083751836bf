"""``visionsync validate-fast``: can the fast sensing mode stand in for rendering, line by line?

Every point the built-in studies run in fast sensing (their quick variants: each line at a few of
its values) and the camera loop's target lines, rendered and fast, under the point filter and the
dynamics filter, over seeds (:mod:`visionsync.sweep.validate_fast`). Prints the table (mean largest
synchronization error rendered and fast, their ratio, within 20 %?) and writes it to
``calibration/fast_validation.json``, which ``sweep`` reads to warn, naming the line, when it runs
a point in fast sensing that is out of tolerance.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from visionsync.commands.args import add_force, add_out, add_quiet, add_workers, count
from visionsync.errors import ConfigError

__all__ = ["register", "run", "MAX_SEEDS"]

#: The most seeds a validation runs per point.
MAX_SEEDS = 20


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "validate-fast",
        help="the fast sensing mode against rendering on every study line and the camera targets",
        description=(__doc__ or "").split("\n\n", 1)[1] if __doc__ else None,
    )
    p.add_argument("--study", action="append", default=None, metavar="NAME",
                   help="a study to validate (repeatable; default: every study with fast lines)")
    p.add_argument("--no-targets", action="store_true", help="leave the camera loop's target lines out")
    p.add_argument("--seeds", type=count(1, MAX_SEEDS), default=3, metavar="N",
                   help=f"seeds per point, 1..{MAX_SEEDS} (default 3)")
    add_workers(p)
    add_out(p, "the table; default calibration/fast_validation.json", metavar="FILE")
    add_force(p, "an existing table")
    add_quiet(p)
    p.set_defaults(func=run)


def _ours(path: Path) -> str | None:
    """None where ``path`` is a table this command wrote (JSON with its tolerance and rows), else why not."""
    import json

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(doc, dict) and {"tolerance", "rows", "seeds"} <= set(doc):
            return None
    except (OSError, ValueError):
        pass
    return "it is not a fast-sensing validation table (JSON with tolerance, seeds and rows)"


def run(args: argparse.Namespace) -> int:
    from visionsync.atomic import check_output, write_json
    from visionsync.environment import versions
    from visionsync.sweep.fast_check import TOLERANCE, validation_path
    from visionsync.sweep.studies import get_study
    from visionsync.sweep.validate_fast import points, summary_table, validate

    for name in args.study or ():
        get_study(name)  # an unknown name: refused with the list before any run
    path = Path(args.out) if args.out is not None else validation_path()
    target = check_output(path, "file", force=args.force, label="--out", ours=_ours)
    pts = points(args.study, targets=not args.no_targets)
    if not pts:
        raise ConfigError(f"no fast-sensing line in {', '.join(args.study or [])}: nothing to validate")
    provenance = versions()  # the code the runs ran, not what the checkout holds once they are done
    t0 = time.perf_counter()
    rows = validate(pts, seeds=tuple(range(args.seeds)), workers=args.workers)
    doc = {"tolerance": TOLERANCE, "seeds": args.seeds, "points": len(pts),
           "wall_time_s": round(time.perf_counter() - t0, 1),
           "command": shlex.join(["visionsync", *sys.argv[1:]]), "versions": provenance, "rows": rows}
    write_json(target.path, doc)
    if not args.quiet:
        print(summary_table(rows))
        within = sum(bool(r["within"]) for r in rows)
        print(f"\n{within} of {len(rows)} lines within {100 * TOLERANCE:.0f} %; wrote {target.path}")
    return 0
