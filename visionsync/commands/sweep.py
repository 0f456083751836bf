"""``visionsync sweep SWEEP.toml --out DIR``: many experiments from one spec, resumable;
``--study NAME`` runs a built-in study, ``--list`` lists them."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from visionsync.commands.args import add_force, add_max_cases, add_out, add_quiet, add_workers, progress
from visionsync.commands.run import EXIT_DIVERGED
from visionsync.errors import ConfigError
from visionsync.inputs import check_input_file
from visionsync.sweep.backends import BACKENDS  # light: the parser is built before heavy imports

if TYPE_CHECKING:
    from visionsync.atomic import OutputTarget
    from visionsync.sweep.run import SweepResult
    from visionsync.sweep.spec import SweepSpec
    from visionsync.sweep.studies import Study

__all__ = ["register", "sweep"]

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a sweep spec (grid, list, random or Sobol sample over config keys, x seeds) "
        "on a local pool or Ray; or a built-in study (--study, --list)",
    )
    p.add_argument("spec", nargs="?", help="sweep spec (TOML; see docs/studies.md, 'Sweep specs')")
    p.add_argument(
        "--study",
        metavar="NAME",
        help="run a built-in study instead of a spec (--list names them); 'all': every study in "
        "turn, each into OUT/NAME (with --docs: the whole of docs/studies.md regenerated)",
    )
    p.add_argument("--list", action="store_true", help="list the built-in studies and exit")
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        type=_setting,
        help="fix a config key in every case of the spec or study (repeatable; VALUE in TOML, a bare "
        "word is a string), e.g. --set sensors.side.sensing=rendered",
    )
    p.add_argument("--quick", action="store_true", help="with --study: its few-case variant")
    add_out(p, "the sweep's folder (new, or one to --resume)")
    add_workers(p)
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: a spawn process pool here (default); ray: a Ray cluster (--address) or a "
        "local Ray instance",
    )
    p.add_argument("--address", help="with --backend ray: the cluster's head, host:port")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in --out (the same spec): finished cases are skipped",
    )
    add_force(p, "the results in --out (a folder that holds only sweep files)")
    p.add_argument("--no-figures", action="store_true", help="skip figures/*.png")
    p.add_argument(
        "--docs",
        type=Path,
        metavar="FILE",
        help="with --study: also replace the study's section of FILE (docs/studies.md) and copy "
        "its figures beside it",
    )
    add_max_cases(p, "cases x seeds")
    add_quiet(p)
    p.set_defaults(func=sweep)


def _setting(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> (key, value): VALUE read as TOML, else taken as a string."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (a dotted config key), got {text!r}")
    try:
        parsed: Any = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return key.strip(), parsed


def _list() -> int:
    from visionsync.sweep.studies import STUDIES

    width = max(len(n) for n in STUDIES)
    for s in STUDIES.values():
        print(f"{s.name:<{width}}  {s.summary}")
    return 0


def _check(args: argparse.Namespace) -> None:
    if args.list:
        return
    if (args.spec is None) == (args.study is None):
        raise ConfigError(
            "give a sweep spec (SWEEP.toml) or --study NAME (one of them; --list names the studies)"
        )
    if args.out is None:
        raise ConfigError("--out DIR is required: the folder the sweep writes (or resumes)")
    if args.address and args.backend != "ray":
        raise ConfigError("--address names a Ray cluster: it needs --backend ray")
    if args.study is None and (args.quick or args.docs):
        raise ConfigError(f"{'--quick' if args.quick else '--docs'} goes with --study NAME")


def _toml_value(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def _summary(res: SweepResult) -> str:
    counts = ", ".join(f"{s} {n}" for s, n in res.counts.items())
    return (
        f"sweep {res.spec.name}: {len(res.cases)} cases ({res.ran} run now, {res.skipped} done before): "
        f"{counts}; {res.wall_s:.1f} s on {res.backend} ({res.workers} workers)"
    )


#: ``--study all``: every built-in study in turn.
ALL = "all"


def sweep(args: argparse.Namespace) -> int:
    _check(args)
    if args.list:
        return _list()
    if args.spec is not None and not args.study:  # refused before the spec's stack is imported
        check_input_file(args.spec, "sweep spec", ConfigError)
    from visionsync.sweep.spec import spec_hash
    from visionsync.sweep.table import SweepFolder

    # A spec file is read before the studies' stack is imported: a bad one is refused at once.
    file_spec = _spec(args, None) if not args.study else None
    from visionsync.sweep.studies import STUDIES, check_docs, get_study

    # Every output is checked before the first case runs: the studies' folders and --docs.
    docs = check_docs(args.docs) if args.docs is not None else None
    studies: list[Study | None] = (list(STUDIES.values()) if args.study == ALL
                                   else [get_study(args.study)] if args.study else [None])
    plans = []
    for study in studies:
        spec = file_spec if study is None and file_spec is not None else _spec(args, study)
        out = args.out / study.name if args.study == ALL and study is not None else args.out
        SweepFolder.open(out, spec_hash(spec), resume=args.resume, force=args.force)
        plans.append((study, spec, out))
    return max(_sweep(args, study, spec, out, docs) for study, spec, out in plans)


def _spec(args: argparse.Namespace, study: Study | None) -> SweepSpec:
    """The spec of ``study`` (or of the spec file), with ``--set`` and ``--max-cases``."""
    from visionsync.sweep.spec import load_spec, with_settings

    if study is None:
        spec = load_spec(args.spec, max_cases=args.max_cases)
    else:
        spec = dataclasses.replace(study.spec(args.quick), max_cases=args.max_cases)
    return with_settings(spec, dict(args.set))


def _study_files(args: argparse.Namespace, study: Study, res: SweepResult, out: Path,
                 docs: OutputTarget | None) -> list[str]:
    """A study's report (and with ``--docs`` its section of the document) written; what was
    written, its paragraph printed (unless ``--quiet``)."""
    from visionsync.sweep.studies import update_docs, write_report

    rep = study.report(res, out / "figures")
    files = [str(p) for p in write_report(study, rep, out, args.quick)]
    files.append(f"{len(rep.figures)} figures in {out / 'figures'}")
    if args.docs is not None:
        command = (
            "visionsync sweep --study "
            + shlex.quote(study.name)
            + (" --quick" if args.quick else "")
            + "".join(f" --set {shlex.quote(f'{k}={_toml_value(v)}')}" for k, v in args.set)
            + " --out DIR --docs "
            + shlex.quote(str(args.docs))
        )
        tally = ", ".join(f"{n} {s}" for s, n in res.counts.items() if n)
        note = f"{len(res.cases)} cases ({tally})" + (
            f", {res.wall_s:.0f} s on the {res.backend} backend with {res.workers} workers."
            if res.ran == len(res.cases)
            else "."
        )
        files.append(str(update_docs(docs or args.docs, study, rep, command, note)))
    if not args.quiet:
        print()
        print(rep.paragraph)
        print()
    return files


def _sweep(args: argparse.Namespace, study: Study | None, spec: SweepSpec, out: Path,
           docs: OutputTarget | None) -> int:
    """One spec or one study into ``out``; the exit status."""
    from visionsync.sweep.run import run_sweep

    try:
        res = run_sweep(
            spec,
            out,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            resume=args.resume,
            force=args.force,
            progress=progress(args),
            figures=not args.no_figures and study is None,
        )
    except KeyboardInterrupt:
        if (out / "cases").is_dir():
            print(
                f"visionsync sweep: the finished cases are kept in {out}; run the same command with "
                "--resume to continue",
                file=sys.stderr,
            )
        raise
    files = _study_files(args, study, res, out, docs) if study is not None else []
    if not args.quiet:
        print(_summary(res))
        files = [str(p) for p in res.files] + (
            [f"{len(res.figures)} figures in {out / 'figures'}"] if res.figures else []) + files
        print("wrote " + ", ".join(files))
    counts = res.counts
    bad = counts["error"] + counts["failed"] + (0 if study is not None else counts["diverged"])
    if bad:
        print(
            f"visionsync sweep: {bad} of {len(res.cases)} cases did not finish ok; their rows say why "
            "(status, message)",
            file=sys.stderr,
        )
        return EXIT_DIVERGED
    return 0
