"""Where the fast sensing mode was validated against rendering, and the warning a sweep gives on a
point it was found out of tolerance on (the table: ``visionsync validate-fast``,
:mod:`visionsync.sweep.validate_fast`)."""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Iterable
from pathlib import Path

from visionsync import paths as _paths
from visionsync.config import ExperimentConfig, to_dict

__all__ = ["TOLERANCE", "validation_path", "point_signature", "portable_path", "check_fast_points"]

log = logging.getLogger(__name__)

#: The fast mode stands in where its mean largest synchronization error is within 20 % of rendering's.
TOLERANCE = 0.20


def validation_path() -> Path:
    """``calibration/fast_validation.json``."""
    return _paths.calibration_file("fast_validation.json")


def point_signature(cfg: ExperimentConfig) -> str:
    """What identifies a point: the config with its seed, name and description, every camera's
    sensing and the estimator kind left out, a camera-model file by its place in the calibration
    folder rather than its absolute path (12 hex digits)."""
    d = to_dict(cfg)
    for k in ("seed", "name", "description"):
        d.pop(k, None)
    for s in d.get("sensors", []):
        s.pop("sensing", None)
        model = s.get("model")
        if isinstance(model, str) and Path(model).is_absolute():
            s["model"] = portable_path(Path(model))
    d.get("estimator", {}).pop("kind", None)
    text = json.dumps(d, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def portable_path(path: Path) -> str:
    """A camera-model file named the same on every machine: relative to the calibration folder
    where it lies in it, else its name."""
    try:
        return "calibration/" + path.resolve().relative_to(_paths.CALIBRATION_DIR.resolve()).as_posix()
    except ValueError:
        return path.name


def check_fast_points(configs: Iterable[ExperimentConfig], table: Path | None = None) -> list[str]:
    """Warn for every configuration run in fast sensing on a point the stored validation finds out of
    tolerance (under its estimator), naming the line; returns the warnings. A point the table does
    not hold is not warned about (``visionsync validate-fast`` measures it)."""
    path = table or validation_path()
    if not path.is_file():
        return []
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        rows = {(r["signature"], r["estimator"]): r for r in doc["rows"]}
    except (OSError, ValueError, KeyError, TypeError):
        log.warning("%s is not a fast-sensing validation table; fast points are not checked", path)
        return []
    out: list[str] = []
    seen: set[tuple[str, str]] = set()
    for cfg in configs:
        if not any(c.sensing == "fast" for c in cfg.cameras):
            continue
        key = (point_signature(cfg), cfg.estimator.kind)
        row = rows.get(key)
        if row is None or row["within"] or key in seen:
            continue
        seen.add(key)
        ratio = row.get("ratio")  # null in the file where one of the two stops
        why = ("one of the two stops" if ratio is None or math.isnan(ratio)
               else f"fast / rendered = {ratio:.2f} of the largest synchronization error")
        msg = (f"fast sensing is out of tolerance on line '{row['line']}' with the {row['estimator']} "
               f"estimator ({why}, validated in {path.name}): run it rendered "
               "(--set sensors.NAME.sensing=rendered)")
        log.warning(msg)
        out.append(msg)
    return out
