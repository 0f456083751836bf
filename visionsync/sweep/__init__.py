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

from visionsync.sweep.backends import BACKENDS, Backend, BackendError, LocalBackend, RayBackend, SerialBackend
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
