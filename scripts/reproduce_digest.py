"""The portable reference of every run of ``reproduce`` and ``reproduce --sensitivity``.

A change to the loop must change nothing that works, on any machine that installs from the lock.
The reference (``tests/data/reproduce_reference.json`` and ``.npz``) holds, for each of the 66 runs:

- the SHA-256 of its physics and controller arrays (``KEYS``): the bit-for-bit check, made where
  the environment (Python, every installed version, the processor) is the one that wrote it;
- those arrays at every ``STRIDE``-th sample (and the last): the check within a relative tolerance
  made elsewhere (:data:`TOLERANCES`, :func:`compare`);
- the environment that wrote it (:func:`environment`) and each run's comparison class.

Two classes of run (docs/reproduction.md, "A portable reference", has the measurements):

- ``smooth``: every array a smooth function of the rounding, so every kept sample of every channel
  is compared, ``max |a - a_ref| / max |a_ref| <= TOLERANCES["smooth"]["pointwise"]``;
- ``quantized`` (joint feedback through the encoder's quantizer): a difference in the last bit can
  move an angle across a count boundary, after which the rates, torques and synchronization error
  differ by the quantization noise itself. The state and the integrals (``QUANTIZED_POINTWISE``)
  are compared sample by sample, and every array by its RMS per channel.

    .venv/bin/python scripts/reproduce_digest.py --write tests/data/reproduce_reference
    .venv/bin/python scripts/reproduce_digest.py --check tests/data/reproduce_reference
    .venv/bin/python scripts/reproduce_digest.py --deviation tests/data/reproduce_reference
    .venv/bin/python scripts/reproduce_digest.py --check tests/data/reproduce_reference --hot-path compiled

``--hot-path`` runs every run on that loop (``python``: the reference loop; ``compiled``: the C loop,
which refuses the runs it cannot take; default: the configs' ``auto``).

``--deviation`` prints how far each run here moves from the reference (the measurement behind the
tolerance in docs/reproduction.md, "A portable reference").
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
from concurrent.futures import ProcessPoolExecutor
from importlib import metadata
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

#: Arrays compared: the physics and the controller's signals (names kept across the refactor).
KEYS = ("t", "qpos", "tau", "theta_hat", "s", "eps", "eps_int", "q_meas", "q_dot_meas", "internal_force")
#: Every STRIDE-th sample is kept for the tolerance check (5001 samples -> 51 rows).
STRIDE = 100
#: Relative tolerances off the reference environment, 4 to 20 times the largest deviation measured
#: across MuJoCo 3.17-4.2, NumPy 2.2-2.4 and glibc's libm without its FMA variants, which is what a
#: processor without FMA runs (docs/reproduction.md, "A portable reference").
TOLERANCES: dict[str, dict[str, float]] = {
    "smooth": {"pointwise": 1e-7},
    "quantized": {"state": 1e-4, "integral": 5e-2, "rms": 0.5},
}
#: Scales below which an array is compared as if it were this large [SI]: the synchronization error
#: and its integral of two identical arms on mirrored paths are rounding alone (64 nm in the
#: horizontal dual-arm run), so their own size is no scale for a relative difference.
FLOORS = {"eps": 1e-5, "eps_int": 1e-5}
#: The arrays of a quantized run compared sample by sample, and the tolerance each takes: the
#: plant's state and its measurement, and the slow integrals (parameter estimate, ∫ε).
QUANTIZED_POINTWISE = {"t": "state", "qpos": "state", "q_meas": "state", "theta_hat": "integral",
                       "eps_int": "integral"}
#: Locked distributions that build and install but never compute.
BUILD_TOOLS = ("pip", "setuptools", "wheel")
#: Processor flags whose code paths differ in NumPy, OpenBLAS and MuJoCo builds.
CPU_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl", "avx512_fp16")


def _configs(hot_path=None):  # type: ignore[no-untyped-def]
    from visionsync.experiment.compiled import with_hot_path
    from visionsync.reproduction.reproduce import VARIANTS, study_configs

    out = {}
    for v in ("baseline", *VARIANTS):
        transform = None if v == "baseline" else VARIANTS[v][1]
        for (sid, run), cfg in study_configs(transform).items():
            out[f"{v}/{sid}/{run}"] = with_hot_path(cfg, hot_path)
    return out


def run_class(cfg) -> str:  # type: ignore[no-untyped-def]
    """``quantized`` where joint feedback goes through the encoder's quantizer, else ``smooth``."""
    from visionsync.config import config_feedback

    return "quantized" if config_feedback(cfg).kind in ("encoder", "fused") else "smooth"


def _compared(arrays: dict[str, np.ndarray]) -> list[str]:
    return sorted(n for n in arrays if n.split("/")[-1] in KEYS)


def digest_of(arrays: dict[str, np.ndarray], rows: int | None = None) -> str:
    """SHA-256 of the compared arrays, each cut to its first ``rows`` samples (None: all)."""
    h = hashlib.sha256()
    for name in _compared(arrays):
        a = np.ascontiguousarray(arrays[name][:rows], dtype=np.float64)
        h.update(name.encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def decimate(a: np.ndarray) -> np.ndarray:
    """Every STRIDE-th sample and the last, as float64 rows."""
    idx = np.unique(np.r_[np.arange(0, len(a), STRIDE), len(a) - 1]) if len(a) else np.arange(0)
    return np.ascontiguousarray(a[idx], dtype=np.float64)


def _one(cfg, rows):  # type: ignore[no-untyped-def]
    from visionsync.experiment.runner import run_experiment

    r = run_experiment(cfg)
    n = len(r.arrays["t"]) if rows is None else rows
    kept = {name: decimate(r.arrays[name][:n]) for name in _compared(r.arrays)}
    return f"{r.status}:{n}:{digest_of(r.arrays, n)}", kept


def runs(workers: int = 2, ref: dict[str, str] | None = None, hot_path: str | None = None
         ) -> dict[str, tuple[str, dict[str, np.ndarray]]]:
    """Digest and kept arrays per run; with ``ref``, a diverged run is cut to the reference's sample
    count (a diverged run records the tick that stopped it)."""
    cfgs = _configs(hot_path)
    rows = {k: int(v.split(":")[1]) if v.startswith("diverged") else None for k, v in (ref or {}).items()}
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        futs = {k: pool.submit(_one, c, rows.get(k)) for k, c in cfgs.items()}
        return {k: f.result() for k, f in futs.items()}


def digests(workers: int = 2, ref: dict[str, str] | None = None) -> dict[str, str]:
    """Digest per run (see :func:`runs`)."""
    return {k: d for k, (d, _) in runs(workers, ref).items()}


def _cpu() -> dict[str, Any]:
    """The processor as /proc/cpuinfo names it (vendor, family, model) and its ``CPU_FLAGS``."""
    info: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if not key.strip():
                break  # the first processor only
            info.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    flags = set(info.get("flags", "").split())
    return {
        "model": " ".join(info.get(k, "?") for k in ("vendor_id", "cpu family", "model", "model name")),
        "flags": [f for f in CPU_FLAGS if f in flags],
    }


def _runtime_distributions() -> list[str]:
    lock = Path(__file__).resolve().parents[1] / "requirements" / "main.lock"
    lines = lock.read_text().splitlines()
    names = [line.split("==")[0] for line in lines if "==" in line and line[0].isalnum()]
    return sorted(n.lower().replace("_", "-") for n in names if n not in BUILD_TOOLS)


def environment() -> dict[str, Any]:
    """What a run's floating point can depend on: the interpreter, the C library, the version of
    every runtime distribution (those of requirements/main.lock; tools such as pytest cannot move a
    number), and the processor."""
    packages = {}
    for name in _runtime_distributions():
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = None
    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "machine": platform.machine(),
        "libc": "-".join(platform.libc_ver()),
        "cpu": _cpu(),
        # glibc picks its libm variants (FMA or not) by processor, and this variable overrides it
        "glibc_tunables": os.environ.get("GLIBC_TUNABLES"),
        "packages": packages,
    }


def environment_differences(ref: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """What differs between two :func:`environment` records, one phrase each."""
    out = [f"{k} {ref.get(k)} -> {now.get(k)}"
           for k in ("python", "implementation", "machine", "libc", "glibc_tunables")
           if ref.get(k) != now.get(k)]
    if ref.get("cpu") != now.get("cpu"):
        out.append(f"processor {ref['cpu']['model']!r} {ref['cpu']['flags']} -> {now['cpu']['model']!r} "
                   f"{now['cpu']['flags']}")
    rp, np_ = ref.get("packages", {}), now.get("packages", {})
    for name in sorted(set(rp) | set(np_)):
        if rp.get(name) != np_.get(name):
            out.append(f"{name} {rp.get(name, 'absent')} -> {np_.get(name, 'absent')}")
    return out


def read_reference(stem: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The stored reference: the JSON record (``environment``, ``tolerances``, ``classes``, ``runs``:
    name -> ``status:samples:sha256``) and the kept arrays (``run|array`` -> rows).

    Raises:
        InputError: a file missing, unreadable or not the reference (its path and the cause).
    """
    from visionsync.errors import InputError
    from visionsync.inputs import MAX_SCENE_BYTES, check_input_file, read_text

    path = Path(f"{stem}.json")
    try:
        record = json.loads(read_text(path, "reference", InputError))
    except ValueError as exc:
        raise InputError(f"reference {str(path)!r} is not JSON ({exc})") from None
    if not isinstance(record, dict) or not {"environment", "tolerances", "runs"} <= set(record):
        raise InputError(f"reference {str(path)!r} is not a reference of this script (it lacks "
                         "environment, tolerances or runs)")
    npz = check_input_file(Path(f"{stem}.npz"), "reference arrays", InputError, MAX_SCENE_BYTES)
    try:
        with np.load(npz) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"reference arrays {str(npz)!r} cannot be read as .npz ({exc})") from None
    return record, arrays


def _is_reference(path: Path) -> str | None:
    """Whether ``path`` (the .json or the .npz of a stem) is a reference this script wrote, which
    ``--write`` may replace; why not, otherwise."""
    record = path.with_suffix(".json")
    try:
        with open(record, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError):
        return f"{record.name} is no reference of this script (not readable JSON)"
    if not isinstance(doc, dict) or not {"environment", "tolerances", "runs"} <= set(doc):
        return f"{record.name} is no reference of this script"
    if path.suffix == ".npz" and path.read_bytes()[:2] != b"PK":
        return "it is not a .npz archive"
    return None


def deviation(a: np.ndarray, ref: np.ndarray, floor: float = 0.0) -> float:
    """max |a - ref| / max(max |ref|, floor) over the samples, the largest over the channels (0/0 = 0;
    a shape or finiteness mismatch = inf)."""
    if a.shape != ref.shape or not np.array_equal(np.isfinite(a), np.isfinite(ref)):
        return float("inf")
    a2, r2 = _channels(a), _channels(np.where(np.isfinite(ref), ref, 0.0))
    a2 = np.where(np.isfinite(a2), a2, 0.0)
    scale = np.maximum(np.abs(r2).max(axis=0, initial=0.0), floor)
    return _relative(np.abs(a2 - r2).max(axis=0, initial=0.0), scale)


def rms_deviation(a: np.ndarray, ref: np.ndarray) -> float:
    """|rms(a) - rms(ref)| / rms(ref) per channel, the largest (a shape mismatch or a non-finite
    value = inf)."""
    if a.shape != ref.shape or not (np.isfinite(a).all() and np.isfinite(ref).all()):
        return float("inf")
    rms = [np.sqrt(np.mean(_channels(x) ** 2, axis=0)) if len(x) else np.zeros(0) for x in (a, ref)]
    return _relative(np.abs(rms[0] - rms[1]), rms[1])


def _channels(a: np.ndarray) -> np.ndarray:
    return a.reshape(len(a), -1) if a.ndim else a.reshape(1, 1)


def _relative(num: np.ndarray, scale: np.ndarray) -> float:
    rel = np.divide(num, scale, out=np.where(num > 0, np.inf, 0.0), where=scale > 0)
    return float(rel.max(initial=0.0))


def compare(
    record: dict[str, Any],
    ref_arrays: dict[str, np.ndarray],
    now: dict[str, tuple[str, dict[str, np.ndarray]]],
) -> dict[str, tuple[bool, float, str]]:
    """Per run: (bit for bit, its largest deviation as a fraction of its class's tolerance (<= 1:
    within), what moves most in words)."""
    out = {}
    for run, stored in record["runs"].items():
        digest, kept = now[run]
        status, rows = stored.split(":")[:2]
        if digest.split(":")[:2] != [status, rows]:
            out[run] = (False, float("inf"), f"status {digest.split(':')[0]}:{digest.split(':')[1]} samples, "
                        f"reference {status}:{rows}")
            continue
        names = sorted(k.split("|", 1)[1] for k in ref_arrays if k.split("|", 1)[0] == run)
        if names != sorted(kept):
            out[run] = (False, float("inf"), f"arrays {sorted(kept)}, reference {names}")
            continue
        klass = record.get("classes", {}).get(run, "smooth")
        tol = record["tolerances"][klass]
        checks: dict[str, tuple[float, float]] = {}  # what -> (deviation, tolerance)
        for n in names:
            a, ref = kept[n], ref_arrays[f"{run}|{n}"]
            floor = FLOORS.get(n.split("/")[-1], 0.0)
            if klass == "smooth":
                checks[f"{n} (sample by sample)"] = (deviation(a, ref, floor), tol["pointwise"])
                continue
            kind = QUANTIZED_POINTWISE.get(n.split("/")[-1])
            if kind is not None:
                checks[f"{n} (sample by sample)"] = (deviation(a, ref, floor), tol[kind])
            checks[f"{n} (RMS)"] = (rms_deviation(a, ref), tol["rms"])
        worst = max(checks, key=lambda w: checks[w][0] / checks[w][1]) if checks else ""
        dev, t = checks.get(worst, (0.0, 1.0))
        out[run] = (digest == stored, dev / t, f"{klass}: {worst} moves {dev:.2e} (tolerance {t:g})")
    return out


def write(stem: str, workers: int) -> None:
    """Run everything and write the reference: both files checked before the first run (a
    reference of this script may be replaced, nothing else), published together."""
    from visionsync.atomic import OutputTarget, atomic_files, to_json

    targets = [OutputTarget(Path(f"{stem}{ext}"), "file", force=True, label="--write", ours=_is_reference)
               .check() for ext in (".json", ".npz")]
    results = runs(workers)
    classes = {k: run_class(c) for k, c in _configs().items()}
    with atomic_files(targets) as (record, arrays):
        with open(arrays, "wb") as f:  # a file object: np.savez names no file of its own
            np.savez_compressed(f, **{f"{r}|{n}": a for r, (_, kept) in results.items()
                                      for n, a in kept.items()})
        record.write_text(json.dumps(to_json({
            "environment": environment(), "tolerances": TOLERANCES, "stride": STRIDE,
            "classes": dict(sorted(classes.items())),
            "runs": {r: d for r, (d, _) in sorted(results.items())}}), indent=2) + "\n", encoding="utf-8")
    print(f"wrote {len(results)} runs to {stem}.json and {stem}.npz")


def main() -> int:
    from visionsync.commands.args import add_workers

    p = argparse.ArgumentParser(prog="reproduce_digest.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", metavar="STEM")
    g.add_argument("--check", metavar="STEM")
    g.add_argument("--deviation", metavar="STEM")
    add_workers(p)
    p.add_argument("--hot-path", choices=("python", "compiled", "auto"), default=None,
                   help="the loop of every run (default: the configs' timing.hot_path, auto)")
    a = p.parse_args()
    if a.write:
        write(a.write, a.workers)
        return 0
    record, ref_arrays = read_reference(a.check or a.deviation)
    result = compare(record, ref_arrays, runs(a.workers, record["runs"], a.hot_path))
    differs = environment_differences(record["environment"], environment())
    print("environment: " + ("the reference's" if not differs else "differs: " + "; ".join(differs)))
    if a.deviation:
        for run, (same, frac, what) in sorted(result.items(), key=lambda kv: -kv[1][1]):
            print(f"{frac:10.3e} of its tolerance  {'bit for bit' if same else what}  {run}")
    same = [r for r, v in result.items() if v[0]]
    within = [r for r, v in result.items() if v[1] <= 1.0]
    print(f"{len(same)} of {len(result)} runs bit for bit; {len(within)} within their class's tolerance")
    if not differs:
        return 0 if len(same) == len(result) else 1
    return 0 if len(within) == len(result) else 1


if __name__ == "__main__":
    from visionsync.cli import run_script

    run_script("reproduce_digest.py", main)
