"""What each mode of a comparison is, in one line, from its resolved config.

For every column: the sensors it uses, its estimator, the base pose its controllers believe, its
fallback when a camera point is lost, and the keys in which its config differs from the base
config (:func:`config_differences`). Everything is read from the run's resolved config and what
the run recorded (the base pose the cameras measured), not from the mode's name alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from visionsync.comparison.headline import display_names
from visionsync.comparison.rows import RunRow, encoder_of
from visionsync.config import ExperimentConfig, LoopCameraConfig, to_dict
from visionsync.config.kinds import entries_measuring, estimator_kind, kind_of

__all__ = ["ModeLine", "mode_lines", "config_differences", "camera_text"]


@dataclass(frozen=True)
class ModeLine:
    """One column described (each field a phrase; ``column`` as the prose names it)."""

    column: str
    sensors: str
    estimator: str
    base: str
    fallback: str
    differences: tuple[str, ...]

    def text(self) -> str:
        """The line as a sentence."""
        diff = ", ".join(self.differences) if self.differences else "nothing"
        return (f"{self.column}: sensors {self.sensors}; estimator {self.estimator}; believed base "
                f"{self.base}; fallback {self.fallback}. Differs from the base config in {diff}.")


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
        out = {}
        if prefix == "sensors":  # the list by its names, then each entry by its name
            out[prefix] = [str(v.get("name")) for v in value]
        for i, v in enumerate(value):
            out.update(_flatten(v, f"{prefix}[{v.get('name', i) if prefix == 'sensors' else i}]"))
        return out
    return {prefix: value}


def _value(v: Any) -> str:
    if isinstance(v, bool):  # as TOML writes it
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def config_differences(cfg: ExperimentConfig, base: ExperimentConfig) -> list[str]:
    """``key = value`` of every key (TOML names, dotted; ``arms[1].base_error``) in which ``cfg``
    differs from ``base``, the name aside."""
    a, b = _flatten(to_dict(cfg)), _flatten(to_dict(base))
    out = [f"{k} = {_value(a.get(k))}" for k in a if k != "name" and a.get(k) != b.get(k)
           and not (k.startswith("sensors[") and k.split(".")[0] not in {j.split(".")[0] for j in b})]
    return out  # a sensor the base has not: its name in the list, not its every key


def camera_text(cam: LoopCameraConfig) -> str:
    """``'side' (640×480, 60 Hz, one frame late)``."""
    frames = cam.latency * cam.rate
    late = ("one frame late" if abs(frames - 1) < 1e-6 else "no latency" if cam.latency == 0
            else f"{1e3 * cam.latency:.0f} ms late")
    extra = f", {cam.sensing} sensing" if cam.sensing != "rendered" else ""
    return f"'{cam.name}' ({cam.width}×{cam.height}, {cam.rate:g} Hz, {late}{extra})"


def _encoders(cfg: ExperimentConfig) -> str:
    n = encoder_of(cfg).counts_per_rev
    bits = math.log2(n)
    counts = f"{bits:.0f}-bit" if bits == int(bits) else f"{n}-count"
    return f"{counts} encoders"


def _points(cfg: ExperimentConfig) -> str:
    """The sensors of points of a config as a phrase: ``camera 'side' (...)``, or each one as its
    kind describes it where another kind than the camera measures points (motion capture)."""
    points = entries_measuring(cfg.sensors, "points")
    if all(p in cfg.cameras for p in points):
        return "camera " + " and ".join(camera_text(c) for c in cfg.cameras)
    return " and ".join("camera " + camera_text(p) if p in cfg.cameras else kind_of(p).describe(p, cfg)
                        for p in points)


def _sensors(row: RunRow) -> str:
    """The row's sensors in words: its preset's template (:attr:`~visionsync.comparison.rows.
    Preset.sensors`) filled from its config."""
    cfg = row.config
    enc = encoder_of(cfg)
    return row.spec.preset.sensors.format(points=_points(cfg) if row.camera else "", encoders=_encoders(cfg),
                                          cutoff=enc.velocity_cutoff_hz)


def _estimator(row: RunRow) -> str:
    e = row.config.estimator
    if e.kind == "passthrough":
        return "none (measurements passed through)"
    if e.kind == "finite_difference":
        return f"finite difference through a {e.cutoff_hz:g} Hz low-pass"
    if e.kind == "kalman":
        if e.base_bias:
            return "a Kalman filter of [x, v, b] per arm (b: the hand-measured base's bias)"
        unit = "m²/s³" if e.model == "cv" else "m²/s⁵"
        text = f"a Kalman filter per camera point ({e.model}, q = {e.q:g} {unit})"
        if "joint" in row.config.measures and not e.base_bias and e.velocity == "encoder":
            text += ", the position carried by the encoders"
        return text
    return estimator_kind(e.kind).describe(row.config)  # a kind's own words


def _offsets(cfg: ExperimentConfig) -> list[str]:
    out = []
    for a in cfg.arms:
        dx, dy, dh = a.base_error
        if any(a.base_error):
            text = f"{a.name} ({1e3 * dx:g}, {1e3 * dy:g}) mm"
            out.append(text + (f", {dh:g}°" if dh else ""))
    return out


def _base(row: RunRow, base: ExperimentConfig) -> str:
    off = _offsets(row.config)
    if row.spec.preset.exact_bases:
        removed = _offsets(base)
        return (f"the true poses ({row.mode} also removes the base error of the config: "
                + "; ".join(removed) + ")" if removed else "the true poses")
    if row.camera and not row.config.estimator.base_bias:  # the bases the sensors measured
        measured = [math.hypot(e[0], e[1]) for e in row.base_error.values()] if row.base_error else []
        tail = f" ({max(measured):.2f} mm off at most)" if measured else ""
        what = "the camera" if row.config.cameras else "its sensors of points"
        return f"the poses {what} measured at start-up" + tail
    hand = "hand-measured, " + ("; ".join(off) + " off" if off else "exact")
    if row.config.estimator.base_bias:
        return hand + " (the filter estimates the error as a bias)"
    return hand


def _fallback(row: RunRow) -> str:
    if not row.camera:
        return "— (no camera)"
    e = row.config.estimator
    what = {"encoder": "the encoders", "hold": "hold the last estimate", "stop": "stop the run"}[e.fallback]
    return f"{what} once a point is unseen for {e.max_coast:g} s"


def mode_lines(rows: Sequence[RunRow], base: ExperimentConfig) -> list[ModeLine]:
    """One :class:`ModeLine` per column of ``rows`` (from its sync run's config)."""
    names = display_names(rows)
    out = []
    seen: set[str] = set()
    for r in rows:
        if r.column in seen or r.run != "sync":
            continue
        seen.add(r.column)
        out.append(ModeLine(names[r.column], _sensors(r), _estimator(r), _base(r, base), _fallback(r),
                            tuple(config_differences(r.config, base))))
    return out
