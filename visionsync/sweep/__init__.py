"""Sweeps: many experiments from one spec, on a local spawn pool or a Ray cluster, resumable.

* :mod:`~visionsync.sweep.spec` — the spec (base config, cases, grid, sample, seeds) and its
  expansion into validated cases keyed by a hash of their resolved config;
* :mod:`~visionsync.sweep.keys` — dotted config keys (``link.delay``, ``sensors.side.rate``);
* :mod:`~visionsync.sweep.task` — the task a worker runs for one case;
* :mod:`~visionsync.sweep.backends` — serial, local pool, Ray;
* :mod:`~visionsync.sweep.table` — the folder: one row per case, the CSV / Parquet table;
* :mod:`~visionsync.sweep.run` — :func:`run_sweep`;
* :mod:`~visionsync.sweep.figures` — curves, heatmaps, stability boundary;
* :mod:`~visionsync.sweep.studies` — the built-in studies (a spec, figures and a paragraph each).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from visionsync.sweep.backends import (
        BACKENDS,
        Backend,
        BackendError,
        LocalBackend,
        RayBackend,
        SerialBackend,
    )
    from visionsync.sweep.run import SweepResult, run_sweep
    from visionsync.sweep.spec import (
        Case,
        SampleSpec,
        SweepSpec,
        expand,
        load_spec,
        loads_spec,
        parse_spec,
        spec_hash,
    )
    from visionsync.sweep.table import SWEEP_FILES, SweepFolder, read_csv
    from visionsync.sweep.task import CaseJob, run_case

#: Where each public name lives: imported when first asked for, so that a module of the package
#: (the command line's light ones: ``backends``, ``tune_defaults``) is imported without the rest.
_HOME = {
    "visionsync.sweep.backends": ("BACKENDS", "Backend", "BackendError", "LocalBackend", "RayBackend",
                                  "SerialBackend"),
    "visionsync.sweep.run": ("SweepResult", "run_sweep"),
    "visionsync.sweep.spec": ("Case", "SampleSpec", "SweepSpec", "expand", "load_spec", "loads_spec",
                              "parse_spec", "spec_hash"),
    "visionsync.sweep.table": ("SWEEP_FILES", "SweepFolder", "read_csv"),
    "visionsync.sweep.task": ("CaseJob", "run_case"),
}
_MODULE = {name: module for module, names in _HOME.items() for name in names}


def __getattr__(name: str) -> Any:
    if name not in _MODULE:
        raise AttributeError(f"module 'visionsync.sweep' has no attribute {name!r}")
    return getattr(importlib.import_module(_MODULE[name]), name)

__all__ = [
    "BACKENDS",
    "Backend",
    "BackendError",
    "LocalBackend",
    "RayBackend",
    "SerialBackend",
    "SweepResult",
    "run_sweep",
    "Case",
    "SampleSpec",
    "SweepSpec",
    "expand",
    "load_spec",
    "loads_spec",
    "parse_spec",
    "spec_hash",
    "SWEEP_FILES",
    "SweepFolder",
    "read_csv",
    "CaseJob",
    "run_case",
]
