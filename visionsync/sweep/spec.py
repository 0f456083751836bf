"""A sweep spec: a base config, what varies, the seeds; expanded into validated cases.

A spec (TOML, or the same mapping built in code by a study)::

    name = "delay_vs_gain"
    base = "pot_carry_encoder"          # a preset, or a config file (relative to this file)
    seeds = 3                           # 0, 1, 2; or a list [0, 7, 11]
    metrics = ["max_abs_sync_error_m"]  # what the figures plot (the table has every metric)

    [set]                               # fixed overrides of every case
    duration = 5.0

    [[cases]]                           # a list of variants ...
    "controller.coupling.kind" = "none"
    [[cases]]
    "controller.coupling.kind" = "cross"

    [grid]                              # ... crossed with a full factorial grid ...
    "link.delay" = {start = 0.0, stop = 0.05, step = 0.01}
    "controller.coupling.k_eps" = [10.0, 100.0]   # a number sets every entry of a vector

    [sample]                            # ... crossed with a seeded random or Sobol sample
    method = "sobol"                    # "random" | "sobol" (scipy.stats.qmc, scrambled)
    n = 16                              # a power of 2 for sobol
    seed = 0
    ranges = {"controller.coupling.beta" = [25.0, 300.0]}
    log = ["controller.coupling.beta"]  # sampled uniformly in log

Every part is optional, but at least one of ``cases``, ``grid`` and ``sample`` must give a case.
The cases are every variant of ``cases`` × every grid point × every sample point, each run once
per seed (the config's ``seed``). A key may appear in one part only. Everything is checked when the
spec is loaded: unknown spec keys and unknown config keys (with near matches), empty grids, the
sweep's size (counted from the parts' sizes before anything is built: beyond ``max_cases``,
:data:`MAX_CASES` unless raised, it is refused with the count), and, when it is expanded, each
case's resolved config (types, ranges, gains), so no work starts on a spec that would fail
half-way. Cases that resolve to the same config are run once. A relative file path (the base,
a ``scene``, a camera's calibration ``model``) is read against the spec's folder.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import logging
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from visionsync.config import ExperimentConfig, anchor_paths, from_dict, load_config, to_dict
from visionsync.errors import ConfigError
from visionsync.inputs import (
    MAX_CASES,  # cases x seeds, counted from the parts' sizes first
    read_text,
)
from visionsync.presets import load_preset, preset_names
from visionsync.sweep.keys import check_key, display_value, get_key, key_type, set_key

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "SampleSpec",
    "SweepSpec",
    "Case",
    "parse_spec",
    "loads_spec",
    "load_spec",
    "resolve_base",
    "expand",
    "with_settings",
    "spec_document",
    "spec_hash",
    "case_hash",
    "MAX_CASES",
    "PROGRESS_CASES",
    "check_size",
    "DEFAULT_METRICS",
]

log = logging.getLogger(__name__)

#: An expansion at least this large shows its progress.
PROGRESS_CASES = 2_000
_RAISE = "narrow it, or raise the limit with --max-cases N"
#: Figures plot these when the spec names none.
DEFAULT_METRICS = ("max_abs_sync_error_m", "rms_sync_error_m")

_TOP = ("name", "description", "base", "seeds", "metrics", "set", "cases", "grid", "sample")
_SAMPLE = ("method", "n", "seed", "ranges", "log")
_RANGE = ("start", "stop", "step", "num")


@dataclass(frozen=True)
class SampleSpec:
    """A seeded sample of ``n`` points in the box ``ranges`` (key -> (low, high)).

    Attributes:
        method: ``"random"`` (uniform) or ``"sobol"`` (scrambled Sobol', ``n`` a power of 2).
        n: number of points.
        seed: seed of the sampler.
        ranges: low and high of each key.
        log: keys sampled uniformly in log (their ranges must be > 0).
    """

    method: str
    n: int
    seed: int
    ranges: Mapping[str, tuple[float, float]]
    log: tuple[str, ...] = ()

    def points(self) -> list[dict[str, float]]:
        """The sample points, in the order drawn."""
        keys = list(self.ranges)
        if self.method == "sobol":
            from scipy.stats import qmc

            u = qmc.Sobol(d=len(keys), scramble=True, seed=self.seed).random_base2(int(math.log2(self.n)))
        else:
            u = np.random.default_rng(self.seed).random((self.n, len(keys)))
        out = []
        for row in u:
            point = {}
            for k, x in zip(keys, row):
                lo, hi = self.ranges[k]
                if k in self.log:
                    point[k] = float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo))))
                else:
                    point[k] = float(lo + x * (hi - lo))
            out.append(point)
        return out


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (see the module's docstring for the TOML form).

    Attributes:
        name: the sweep's name (the folder's results and figures carry it).
        base: the resolved base config.
        base_source: what the spec named as its base (a preset's name or a file).
        description: free text.
        seeds: the seeds every case is run with.
        metrics: the metrics the figures plot.
        fixed: dotted key -> value set in every case (``[set]``).
        cases: the variants (``[[cases]]``), each dotted key -> value.
        grid: dotted key -> its values, crossed (``[grid]``).
        sample: the sampled box (``[sample]``), or None.
    """

    name: str
    base: ExperimentConfig
    base_source: str = ""
    description: str = ""
    seeds: tuple[int, ...] = (0,)
    metrics: tuple[str, ...] = DEFAULT_METRICS
    fixed: Mapping[str, Any] = field(default_factory=dict)
    cases: tuple[Mapping[str, Any], ...] = ()
    grid: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    sample: SampleSpec | None = None
    max_cases: int = MAX_CASES

    @property
    def size(self) -> int:
        """Cases × seeds before duplicates are merged (an upper bound of ``len(expand(spec))``),
        counted from the parts' sizes."""
        return (len(self.cases) or 1) * math.prod(len(v) for v in self.grid.values()) * (
            self.sample.n if self.sample is not None else 1) * len(self.seeds)

    def size_text(self) -> str:
        """How :attr:`size` is made: ``3 [[cases]] x 10 x 4 grid values x 2 seeds``."""
        parts = [f"{len(self.cases)} [[cases]]"] if self.cases else []
        if self.grid:
            parts.append(" x ".join(str(len(v)) for v in self.grid.values())
                         + (" grid values" if len(self.grid) > 1 else " grid value" + "s" * (
                             len(next(iter(self.grid.values()))) != 1)))
        if self.sample is not None:
            parts.append(f"{self.sample.n} sample points")
        parts.append(f"{len(self.seeds)} seed{'s' * (len(self.seeds) != 1)}")
        return " x ".join(parts)

    @property
    def swept_keys(self) -> list[str]:
        """The keys that vary, in the order the table shows them (cases, grid, sample)."""
        keys: list[str] = []
        for c in self.cases:
            keys += [k for k in c if k not in keys]
        keys += [k for k in self.grid if k not in keys]
        if self.sample is not None:
            keys += [k for k in self.sample.ranges if k not in keys]
        return keys


class Case(NamedTuple):
    """One run of a sweep.

    Attributes:
        number: position in the sweep (the table's row order).
        key: hash of the resolved config (seed included): the row's identity.
        params: each swept key's value in the resolved config, as the table shows it.
        seed: the run's seed.
        config: the resolved, validated config.
    """

    number: int
    key: str
    params: dict[str, Any]
    seed: int
    config: ExperimentConfig


# ------------------------------------------------------------------ reading
def _unknown_key(key: str, valid: Sequence[str], where: str) -> ConfigError:
    near = difflib.get_close_matches(key, valid, n=2, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
    return ConfigError(f"{where}: unknown key {key!r}{hint} (valid keys: {', '.join(valid)})")


def _flatten(
    table: Mapping[str, Any], where: str, stop_at_ranges: bool = False, prefix: str = ""
) -> dict[str, Any]:
    """``{"link": {"delay": x}}`` (TOML's unquoted dotted keys) as ``{"link.delay": x}``."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not (stop_at_ranges and v and set(v) <= set(_RANGE)):
            if not v:
                raise ConfigError(f"{where}: {key!r} is an empty table; give a value")
            out.update(_flatten(v, where, stop_at_ranges, f"{key}."))
        else:
            out[key] = v
    return out


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _non_finite(value: Any) -> float | None:
    """The first NaN or infinity in ``value`` (a number, or an array or table of them), or None."""
    if isinstance(value, float) and not math.isfinite(value):
        return value
    items = value.values() if isinstance(value, Mapping) else value if isinstance(value, list) else ()
    for v in items:
        bad = _non_finite(v)
        if bad is not None:
            return bad
    return None


def _check_finite(values: Mapping[str, Any], where: str) -> None:
    """Every value a spec sets is finite: TOML reads ``nan`` and ``inf``, no config value is either
    (and the spec's hash, its identity, holds none). Refused before anything is built."""
    for key, value in values.items():
        bad = _non_finite(value)
        if bad is not None:
            shown = "" if value is bad else f" (in {value!r})"
            raise ConfigError(f"{where} {key!r} = {bad!r}{shown}: a config value must be a finite number; "
                              "nan and inf are not config values")


def _count(n: float) -> str:
    return f"{n:,.0f}" if n < 1e12 else f"{n:.3g}"


def _too_many(n: float, limit: int, what: str, unit: str = "values") -> None:
    """ConfigError when one part alone (a range, the seeds, a sample) is beyond ``limit``."""
    if n > limit:
        raise ConfigError(f"{what} gives {_count(n)} {unit}, more than the limit of {limit:,} cases a "
                          f"sweep may have; {_RAISE}")


_PATH_KEYS = re.compile(r"scene|cameras\.\d+\.model")


def _anchored(values: dict[str, Any], root: Path | None) -> dict[str, Any]:
    """``values`` (dotted key -> value) with a relative file path of ``scene`` or a camera's
    ``model`` read against the spec's folder ``root``, as a config file's own are
    (:func:`visionsync.config.anchor_paths`)."""
    if root is None:
        return values
    out = {}
    for k, v in values.items():
        if _PATH_KEYS.fullmatch(k) and isinstance(v, str) and v:
            v = anchor_paths({"scene": v} if k == "scene" else {"cameras": [{"model": v}]},
                             root.absolute())
            v = v["scene"] if k == "scene" else v["cameras"][0]["model"]
        out[k] = v
    return out


def _range_values(key: str, spec: Mapping[str, Any], where: str, limit: int = MAX_CASES) -> tuple[float, ...]:
    if "start" not in spec or "stop" not in spec or ("step" in spec) == ("num" in spec):
        raise ConfigError(
            f"{where} {key!r}: a range is {{start, stop, step}} or {{start, stop, num}}, got {dict(spec)}"
        )
    start, stop = (
        _number(spec["start"], f"{where} {key!r} start"),
        _number(spec["stop"], f"{where} {key!r} stop"),
    )
    if "num" in spec:
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise ConfigError(f"{where} {key!r}: num must be an integer >= 1, got {num!r}")
        _too_many(num, limit, f"{where} {key!r}: the range {start:g}..{stop:g} in {num} steps")
        return tuple(float(v) for v in np.linspace(start, stop, num))
    step = _number(spec["step"], f"{where} {key!r} step")
    if step <= 0 or stop < start:
        raise ConfigError(f"{where} {key!r}: a range needs step > 0 and stop >= start, got {dict(spec)}")
    count = (stop - start) / step + 1  # counted before anything is built: a step of 1e-300 too
    _too_many(count, limit, f"{where} {key!r}: the range {start:g}..{stop:g} step {step:g}")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    # round to the step's decimals so 0.1 + 0.05 shows as 0.15 (and hashes as the value typed)
    decimals = max(0, -int(math.floor(math.log10(step))) + 6)
    return tuple(round(start + i * step, decimals) for i in range(n))


def _seeds(value: Any, where: str, limit: int = MAX_CASES) -> tuple[int, ...]:
    if isinstance(value, bool):
        raise ConfigError(f"{where}: seeds must be a count >= 1 or a list of integers >= 0, got {value!r}")
    if isinstance(value, int):
        if value < 1:
            raise ConfigError(f"{where}: seeds must be a count >= 1 or a list of integers >= 0, got {value}")
        _too_many(value, limit, f"{where}: seeds = {value}", "seeds")
        return tuple(range(value))
    if (
        isinstance(value, list)
        and value
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
    ):
        if len(set(value)) != len(value):
            raise ConfigError(f"{where}: seeds repeat: {value}")
        return tuple(value)
    raise ConfigError(
        f"{where}: seeds must be a count >= 1 or a non-empty list of integers >= 0, got {value!r}"
    )


def resolve_base(base: Any, root: Path | None, where: str) -> ExperimentConfig:
    """The base config a spec names: ``preset:NAME``, a preset's name, or a TOML file."""
    if isinstance(base, ExperimentConfig):
        return base
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{where}: base must name a preset or a config file, got {base!r}")
    if base.startswith("preset:"):
        return load_preset(base[len("preset:") :])
    path = Path(base)
    if not path.is_absolute() and root is not None:
        path = root / path
    if base in preset_names() and not path.is_file():
        return load_preset(base)
    if path.exists() or base.endswith(".toml") or "/" in base:
        return load_config(path)
    raise ConfigError(
        f"{where}: base {base!r} is no config file and no preset; presets: {', '.join(preset_names())}"
    )


def parse_spec(
    data: Mapping[str, Any], source: str = "sweep", root: Path | None = None, name: str | None = None,
    max_cases: int = MAX_CASES,
) -> SweepSpec:
    """Validate a spec mapping (a parsed TOML file, or one built in code).

    Args:
        data: the mapping.
        source: how messages name it (the file).
        root: folder a relative ``base`` file is read from.
        name: the name when ``data`` has none (a file's stem).
        max_cases: the most cases (× seeds) accepted, counted from the parts' sizes before any
            is built; a range or a seed count beyond it is refused as soon as it is read.
    """
    if isinstance(max_cases, bool) or not isinstance(max_cases, int) or max_cases < 1:
        raise ConfigError(f"max_cases must be an integer >= 1, got {max_cases!r}")
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: a sweep spec is a table, got {type(data).__name__}")
    for k in data:
        if k not in _TOP:
            raise _unknown_key(k, _TOP, source)
    if "base" not in data:
        raise ConfigError(f"{source}: missing required key 'base' (a preset or a config file)")
    base = resolve_base(data["base"], root, source)
    base_dict = to_dict(base)
    sweep_name = data.get("name", name or "sweep")
    if not isinstance(sweep_name, str) or not sweep_name:
        raise ConfigError(f"{source}: name must be a non-empty string, got {sweep_name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: description must be a string, got {description!r}")
    seeds = _seeds(data.get("seeds", [0]), source, max_cases)
    metrics = data.get("metrics", list(DEFAULT_METRICS))
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise ConfigError(f"{source}: metrics must be a non-empty list of metric names, got {metrics!r}")

    def table(key: str) -> Mapping[str, Any]:
        v = data.get(key, {})
        if not isinstance(v, Mapping):
            raise ConfigError(f"{source}: [{key}] must be a table, got {v!r}")
        return v

    fixed = _anchored(_flatten(table("set"), f"{source} [set]"), root)
    _check_finite(fixed, f"{source} [set]")
    raw_cases = data.get("cases", [])
    if not isinstance(raw_cases, list) or not all(isinstance(c, Mapping) for c in raw_cases):
        raise ConfigError(f"{source}: cases must be an array of tables ([[cases]]), got {raw_cases!r}")
    if "cases" in data and not raw_cases:
        raise ConfigError(f"{source}: cases is empty; give at least one [[cases]] table, or leave it out")
    cases = tuple(_anchored(_flatten(c, f"{source} [[cases]] {i}"), root) for i, c in enumerate(raw_cases))
    for i, c in enumerate(cases):
        _check_finite(c, f"{source} [[cases]] {i}")
    grid = _parse_grid(table("grid"), source, root, max_cases)
    if "grid" in data and not grid:
        raise ConfigError(f"{source}: [grid] is empty; give each key its values, or leave it out")
    sample = _parse_sample(data["sample"], source, max_cases) if "sample" in data else None
    if not cases and not grid and sample is None:
        raise ConfigError(f"{source}: the sweep has no cases: give [grid], [[cases]] or [sample]")

    _check_parts(base_dict, source, fixed, cases, grid, sample)
    spec = SweepSpec(
        sweep_name,
        base,
        data["base"] if isinstance(data["base"], str) else "",
        description,
        seeds,
        tuple(metrics),
        fixed,
        cases,
        grid,
        sample,
        max_cases,
    )
    check_size(spec)  # counted before any case is built
    return spec


def _parse_grid(table: Mapping[str, Any], source: str, root: Path | None, max_cases: int
                ) -> dict[str, tuple[Any, ...]]:
    """``[grid]``: each key's list or range of values (a range counted before it is built), each
    value finite, a relative file path read against the spec's folder."""
    grid: dict[str, tuple[Any, ...]] = {}
    for k, v in _flatten(table, f"{source} [grid]", stop_at_ranges=True).items():
        if isinstance(v, Mapping):
            values = _range_values(k, v, f"{source} [grid]", max_cases)
        elif isinstance(v, list):
            values = tuple(v)
        else:
            raise ConfigError(
                f"{source} [grid] {k!r}: give a list of values or a range {{start, stop, step}}, got {v!r}"
            )
        if not values:
            raise ConfigError(f"{source} [grid] {k!r} is empty: every grid key needs at least one value")
        _check_finite({k: list(values)}, f"{source} [grid]")
        grid[k] = tuple(_anchored({k: v}, root)[k] for v in values)
    return grid


def _check_parts(base_dict: dict[str, Any], source: str, fixed: Mapping[str, Any],
                 cases: Sequence[Mapping[str, Any]], grid: Mapping[str, Any], sample: SampleSpec | None
                 ) -> None:
    """Every key of every part is a config key, and a key varies in one part only (a whole array
    and a key inside it never meet ambiguously)."""
    owner: dict[str, str] = {}
    seen_in: dict[str, list[str]] = {}
    parts: list[tuple[str, Sequence[str]]] = [("[set]", list(fixed))]
    parts += [(f"[[cases]] {i}", list(c)) for i, c in enumerate(cases)]
    parts += [("[grid]", list(grid)), ("[sample]", list(sample.ranges) if sample else [])]
    for part, keys in parts:
        for k in keys:
            try:
                check_key(base_dict, k)
            except ConfigError as exc:
                raise ConfigError(f"{source} {part}: {exc}") from None
            other = owner.get(k)
            if other is not None and not (other.startswith("[[cases]]") and part.startswith("[[cases]]")):
                raise ConfigError(
                    f"{source}: {k!r} is given in both {other} and {part}; a key varies in one "
                    "part of the sweep only"
                )
            for o, wheres in seen_in.items():  # a whole array (sensors) and a key inside it (sensors.side.x)
                if o == k or not (k.startswith(o + ".") or o.startswith(k + ".")):
                    continue
                inner = k if k.startswith(o + ".") else o
                meet = [w for w in wheres if not _apart(w, part, (w if inner == o else part) == "[set]")]
                if meet:
                    raise ConfigError(
                        f"{source}: {o!r} ({meet[0]}) and {k!r} ({part}) overlap: one sets the other's "
                        "value; give the keys inside it with the whole array"
                    )
            owner[k] = part
            seen_in.setdefault(k, []).append(part)


def _parse_sample(raw: Any, source: str, limit: int = MAX_CASES) -> SampleSpec:
    where = f"{source} [sample]"
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where} must be a table, got {raw!r}")
    for k in raw:
        if k not in _SAMPLE:
            raise _unknown_key(k, _SAMPLE, where)
    method = raw.get("method", "random")
    if method not in ("random", "sobol"):
        raise ConfigError(f"{where}: method must be 'random' or 'sobol', got {method!r}")
    n = raw.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"{where}: n must be an integer >= 1, got {n!r}")
    _too_many(n, limit, f"{where}: n = {n}", "sample points")
    if method == "sobol" and n & (n - 1):
        below = 1 << (n.bit_length() - 1)
        raise ConfigError(
            f"{where}: a Sobol' sample keeps its balance only for n a power of 2; "
            f"got {n} (use {below} or {below * 2})"
        )
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{where}: seed must be an integer >= 0, got {seed!r}")
    ranges_raw = raw.get("ranges")
    if not isinstance(ranges_raw, Mapping) or not ranges_raw:
        raise ConfigError(f"{where}: ranges must be a non-empty table of key = [low, high]")
    ranges: dict[str, tuple[float, float]] = {}
    for k, v in _flatten(ranges_raw, where).items():
        if not isinstance(v, list) or len(v) != 2:
            raise ConfigError(f"{where} {k!r}: a range is [low, high], got {v!r}")
        lo, hi = _number(v[0], f"{where} {k!r} low"), _number(v[1], f"{where} {k!r} high")
        if not lo < hi:
            raise ConfigError(f"{where} {k!r}: low must be below high, got [{lo:g}, {hi:g}]")
        ranges[k] = (lo, hi)
    log = raw.get("log", [])
    if not isinstance(log, list) or not all(isinstance(k, str) for k in log):
        raise ConfigError(f"{where}: log must be a list of keys of ranges, got {log!r}")
    for k in log:
        if k not in ranges:
            raise ConfigError(f"{where}: log key {k!r} is not in ranges ({', '.join(ranges)})")
        if ranges[k][0] <= 0:
            raise ConfigError(
                f"{where}: {k!r} is sampled in log, so its range must be > 0, got {list(ranges[k])}"
            )
    return SampleSpec(method, n, seed, ranges, tuple(log))


def loads_spec(
    text: str, source: str = "<string>", root: Path | None = None, name: str | None = None,
    max_cases: int = MAX_CASES,
) -> SweepSpec:
    """Parse and validate a spec from TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc
    return parse_spec(data, source, root, name, max_cases)


def load_spec(path: str | Path, max_cases: int = MAX_CASES) -> SweepSpec:
    """Read and validate a sweep spec file (TOML); a relative ``base`` is read beside it."""
    p = Path(path)
    return loads_spec(read_text(p, "sweep spec", ConfigError), str(p), p.parent, p.stem, max_cases)


# ------------------------------------------------------------------ expanding
def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def case_hash(config_dict: Mapping[str, Any]) -> str:
    """The identity of a case: a hash of its resolved config (seed included; name and
    description left out, so two sweeps that run the same config share its row)."""
    d = {k: v for k, v in config_dict.items() if k not in ("name", "description")}
    return hashlib.sha256(_canonical(d).encode()).hexdigest()[:16]


def _coerce(value: Any, tp: Any) -> Any:
    if tp is int and isinstance(value, float) and not isinstance(value, bool):
        return round(value)  # a sampled integer key (camera width, counts per rev)
    return value


def _label(point: Mapping[str, Any], seed: int) -> str:
    items = ", ".join(f"{k}={v!r}" for k, v in point.items())
    return f"({items}{', ' if items else ''}seed {seed})"


def check_size(spec: SweepSpec) -> int:
    """The sweep's size (:attr:`SweepSpec.size`); ConfigError naming it and how it is made when it
    is beyond ``spec.max_cases``."""
    total = spec.size
    if total > spec.max_cases:
        raise ConfigError(f"sweep {spec.name!r} has {_count(total)} cases ({spec.size_text()}), more "
                          f"than the limit of {spec.max_cases:,}; {_RAISE}")
    return total


def expand(spec: SweepSpec, progress: bool = False) -> list[Case]:
    """Every case of ``spec``, each resolved and validated, duplicates merged; ConfigError for the
    first case whose config is invalid (naming the case), before any case is run.

    The cases are counted first (:func:`check_size`); an expansion of :data:`PROGRESS_CASES` or
    more is logged, and with ``progress`` shows a bar on stderr."""
    total = check_size(spec)
    variants = list(spec.cases) or [{}]
    sample_points: list[dict[str, Any]] = spec.sample.points() if spec.sample is not None else [{}]
    base = to_dict(spec.base)
    keys = spec.swept_keys
    fixed = json.loads(json.dumps(base))
    for k, v in spec.fixed.items():
        set_key(fixed, k, _coerce(v, key_type(base, k)))
    out: list[Case] = []
    seen: set[str] = set()
    grid_points = (dict(zip(spec.grid, vals)) for vals in itertools.product(*spec.grid.values()))
    bar = None
    if total >= PROGRESS_CASES:
        log.info("sweep %s: checking %d cases", spec.name, total)
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, desc=f"{spec.name}: checking", unit="case", file=sys.stderr,
                       dynamic_ncols=True, leave=False)
    try:
        for variant, gp, sp in itertools.product(variants, grid_points, sample_points):
            _expand_point(spec, {**variant, **gp, **sp}, base, keys, fixed, seen, out)
            if bar is not None:
                bar.update(len(spec.seeds))
    finally:
        if bar is not None:
            bar.close()
    return out


def _expand_point(spec: SweepSpec, point: dict[str, Any], base: dict[str, Any], keys: list[str],
                  fixed: dict[str, Any], seen: set[str], out: list[Case]) -> None:
    """One point of the sweep, under every seed, appended to ``out`` (duplicates merged)."""
    for seed in spec.seeds:
        data = json.loads(json.dumps(fixed))
        for k, v in point.items():
            set_key(data, k, _coerce(v, key_type(base, k)))
        for k, v in spec.fixed.items():  # [set]'s keys inside an array the case gives whole
            if any(k.startswith(o + ".") for o in point):
                set_key(data, k, _coerce(v, key_type(base, k)))
        data["seed"] = seed
        data["name"] = spec.name
        try:
            cfg = from_dict(ExperimentConfig, data)
        except ConfigError as exc:
            raise ConfigError(f"sweep {spec.name!r}, case {_label(point, seed)}: {exc}") from None
        resolved = to_dict(cfg)
        key = case_hash(resolved)
        if key in seen:
            continue
        seen.add(key)
        params = {k: display_value(get_key(resolved, k)) for k in keys}
        out.append(Case(len(out), key, params, seed, cfg))


def spec_document(spec: SweepSpec) -> dict[str, Any]:
    """The spec as plain data, its base resolved in full (what :func:`spec_hash` hashes)."""
    doc: dict[str, Any] = {
        "name": spec.name,
        "description": spec.description,
        "base": to_dict(spec.base),
        "seeds": list(spec.seeds),
        "metrics": list(spec.metrics),
        "set": dict(spec.fixed),
        "cases": [dict(c) for c in spec.cases],
        "grid": {k: list(v) for k, v in spec.grid.items()},
    }
    if spec.sample is not None:
        s = dataclasses.asdict(spec.sample)
        s["ranges"] = {k: list(v) for k, v in spec.sample.ranges.items()}
        s["log"] = list(spec.sample.log)
        doc["sample"] = s
    return doc


def _apart(a: str, b: str, inner_in_set: bool) -> bool:
    """Whether a whole array and a key inside it, given in parts ``a`` and ``b``, never meet
    ambiguously: in two different ``[[cases]]`` (never in one point), or the key inside in ``[set]``
    and the array in a case (``[set]``'s key is applied again inside the case's array)."""
    cases = a.startswith("[[cases]]") and b.startswith("[[cases]]")
    return (cases and a != b) or (inner_in_set and "[set]" in (a, b) and (a + b).count("[[cases]]") == 1)


def with_settings(spec: SweepSpec, settings: Mapping[str, Any], source: str = "--set") -> SweepSpec:
    """``spec`` with more keys fixed in every case (added to ``[set]``, replacing a value it
    fixes or a ``[[cases]]`` table sets), validated as a spec is: a key its grid or sample varies,
    or an unknown key, is a ConfigError."""
    if not settings:
        return spec
    _check_finite(settings, source)
    doc = spec_document(spec)
    doc["base"] = spec.base
    doc["set"] = {**doc["set"], **settings}
    doc["cases"] = [{k: v for k, v in c.items() if k not in settings} for c in doc["cases"]]
    if doc["cases"] and not any(doc["cases"]):
        doc["cases"] = []
    for part in ("cases", "grid"):  # an empty part is absent in a spec's TOML form
        if not doc[part]:
            del doc[part]
    return parse_spec(doc, source=source, max_cases=spec.max_cases)


def spec_hash(spec: SweepSpec) -> str:
    """A hash of what the sweep runs (its cases and seeds; the figures' metrics left out)."""
    doc = spec_document(spec)
    doc.pop("metrics")
    doc.pop("description")
    return hashlib.sha256(_canonical(doc).encode()).hexdigest()[:16]
