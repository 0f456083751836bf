"""The ``vision-check`` report: what the measurement loop tallied, as plain JSON-ready values.

Errors are world-position errors [m] tallied per camera ``c`` and point ``p``; the report gives
them in millimetres (mean, 95th percentile, max) with detection rates, joint-angle errors, the
edge and corner fits of the rendered markers, and the frame times.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, TypedDict

import numpy as np
from numpy.typing import NDArray

from visionsync.config import VisionConfig
from visionsync.perception.edges import fit_shift_inset
from visionsync.perception.markers import MarkerLayout, MarkerSpec
from visionsync.rendering.render import gl_info
from visionsync.sensors.camera_setup import CameraSetup
from visionsync.vision_check.timing import FrameTimes

__all__ = ["ErrorStats", "VisionTally", "build_report", "model_comparison"]


class ErrorStats(TypedDict):
    """Statistics of position errors [mm] (``None`` without samples); ``n`` samples."""

    mean: float | None
    p95: float | None
    max: float | None
    n: int


def _stats_mm(errors_m: list[float]) -> ErrorStats:
    e = np.asarray([x for x in errors_m if np.isfinite(x)]) * 1e3
    if e.size == 0:
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {"mean": float(e.mean()), "p95": float(np.percentile(e, 95)), "max": float(e.max()),
            "n": int(e.size)}


@dataclass
class VisionTally:
    """What the measurement loop of ``vision-check`` accumulates over the poses.

    Per camera ``c`` and point ``p`` (``p#pnp``, ``p#blob``, ``p#blob_missing``: the other
    measurement routes); ``k`` is the pose index.

    Attributes:
        err: c -> p -> world-position errors of the fully visible frames [m].
        cmp_err: c -> camera-model label -> p -> the same through each model [m].
        seen: c -> p -> frames with the marker detected while fully visible.
        full: c -> p -> frames with the marker fully visible.
        full_any: p -> poses k with the marker fully visible in some camera.
        seen_any: p -> poses k with the marker detected (fully visible) in some camera.
        fused_err: p -> errors of the camera-fused measurement [m].
        q_err: arm -> |joint-angle errors| of the fused points, shape (2,) each, [deg].
        q_err_cam: arm -> c -> the same from one camera's points [deg].
        corner_fit: c -> (normal x, normal y, offset [px]) rows of ArUco corners vs truth.
        edge_fit: c -> the same rows of the rendered edges vs truth.
        wrong_ids: detections far from their marker's true centre.
        fig_rows: (camera index, marker id, x [m], y [m], error [m], u, v) rows for the figure.
    """

    err: dict[str, dict[str, list[float]]] = field(
        default_factory=lambda: defaultdict(lambda: defaultdict(list)))
    cmp_err: dict[str, dict[str, dict[str, list[float]]]] = field(
        default_factory=lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list))))
    seen: dict[str, dict[str, int]] = field(default_factory=lambda: defaultdict(lambda: defaultdict(int)))
    full: dict[str, dict[str, int]] = field(default_factory=lambda: defaultdict(lambda: defaultdict(int)))
    full_any: dict[str, set[int]] = field(default_factory=lambda: defaultdict(set))
    seen_any: dict[str, set[int]] = field(default_factory=lambda: defaultdict(set))
    fused_err: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    q_err: dict[str, list[NDArray[np.float64]]] = field(default_factory=lambda: defaultdict(list))
    q_err_cam: dict[str, dict[str, list[NDArray[np.float64]]]] = field(
        default_factory=lambda: defaultdict(lambda: defaultdict(list)))
    corner_fit: dict[str, list[NDArray[np.float64]]] = field(default_factory=lambda: defaultdict(list))
    edge_fit: dict[str, list[NDArray[np.float64]]] = field(default_factory=lambda: defaultdict(list))
    wrong_ids: int = 0
    fig_rows: list[list[float]] = field(default_factory=list)

def model_comparison(cmp_err: dict[str, dict[str, dict[str, list[float]]]],
                     setups: dict[str, CameraSetup], layout: MarkerLayout) -> dict[str, Any]:
    """The ``model_comparison`` section: per camera and point, error stats through each model."""
    out: dict[str, Any] = {}
    for c, s in setups.items():
        labels = list(s.models)
        points = {}
        for mk in sorted(layout.markers, key=lambda x: x.marker_id):
            entry: dict[str, Any] = {lab: _stats_mm(cmp_err[c][lab][mk.point]) for lab in labels}
            entry["ratio_mean"] = _ratio(entry, labels)
            points[mk.point] = entry
        pooled: dict[str, Any] = {}
        for group, keep in (("all_points", lambda p: True), ("end_effector", lambda p: p.endswith("/ee"))):
            g: dict[str, Any] = {
                lab: _stats_mm([e for p, v in cmp_err[c][lab].items() if keep(p) for e in v])
                for lab in labels
            }
            g["ratio_mean"] = _ratio(g, labels)
            pooled[group] = g
        out[c] = {
            "models": labels,
            "pipeline_model": s.chosen,
            "calibration_file": str(s.calibration_file) if s.calibration_file else None,
            "points": points,
            **pooled,
        }
    return out


def _ratio(entry: dict[str, Any], labels: list[str]) -> float | None:
    """Mean error through the calibrated model over that through the truth (None if absent)."""
    if "calibrated" not in labels:
        return None
    a, b = entry["calibrated"]["mean"], entry["truth"]["mean"]
    return float(a / b) if a is not None and b else None


def _rate(hits: int, misses: int) -> float | None:
    return hits / (hits + misses) if hits + misses else None


def _fit(chunks: list[NDArray[np.float64]]) -> dict[str, Any]:
    if not chunks:
        return {"shift_px": None, "inset_px": None, "rms_px": None, "n": 0}
    a = np.vstack(chunks)
    s, i, rms = fit_shift_inset(a[:, :2], a[:, 2])
    return {"shift_px": [float(s[0]), float(s[1])], "inset_px": i, "rms_px": rms,
            "n": int(len(a))}


def _point_in_camera(tally: VisionTally, c: str, p: str) -> dict[str, Any]:
    """Point ``p`` through camera ``c``: its detection rate and its errors by each route [mm]."""
    st = _stats_mm(tally.err[c][p])
    pnp = _stats_mm(tally.err[c][p + "#pnp"])
    blob = _stats_mm(tally.err[c][p + "#blob"])
    return {
        "detection_rate": (tally.seen[c][p] / tally.full[c][p]) if tally.full[c][p] else None,
        "fully_visible_frames": tally.full[c][p],
        "error_mm_mean": st["mean"], "error_mm_p95": st["p95"], "error_mm_max": st["max"],
        "pnp_error_mm_mean": pnp["mean"], "pnp_error_mm_max": pnp["max"],
        "blob_error_mm_mean": blob["mean"], "blob_error_mm_max": blob["max"],
        "blob_detection_rate": _rate(blob["n"], len(tally.err[c][p + "#blob_missing"])),
    }


def _point(tally: VisionTally, mk: MarkerSpec, names: list[str], rate: float | None) -> dict[str, Any]:
    """The ``points`` entry of marker ``mk``: the camera-fused errors [mm], the best single camera,
    and each camera's entry (``rate``: its detection rate in some camera)."""
    p = mk.point
    per_camera = {c: _point_in_camera(tally, c, p) for c in names}
    fz = _stats_mm(tally.fused_err[p])
    any_full = max(tally.full[c][p] for c in names)
    best = min((per_camera[c]["error_mm_mean"] for c in names
                if per_camera[c]["error_mm_mean"] is not None), default=None)
    return {
        "detection_rate": rate,
        "error_mm_mean": fz["mean"], "error_mm_p95": fz["p95"], "error_mm_max": fz["max"],
        "best_single_camera_error_mm_mean": best,
        "frames_fully_visible_in_some_camera": any_full,
        "marker_side_m": mk.side,
        "per_camera": per_camera,
    }


def _joint_angle_error(tally: VisionTally, arm: str, names: list[str]) -> dict[str, Any]:
    """The ``joint_angle_error_deg`` entry of ``arm``: from the fused points, and per camera the
    largest from that camera's points [deg]."""
    qe = np.array(tally.q_err[arm]).reshape(-1, 2)
    entry: dict[str, Any] = {
        "q1_deg_mean": float(qe[:, 0].mean()) if len(qe) else None,
        "q1_deg_max": float(qe[:, 0].max()) if len(qe) else None,
        "q2_deg_mean": float(qe[:, 1].mean()) if len(qe) else None,
        "q2_deg_max": float(qe[:, 1].max()) if len(qe) else None,
        "frames": int(len(qe)), "per_camera": {},
    }
    for c in names:
        qc = np.array(tally.q_err_cam[arm][c]).reshape(-1, 2)
        if len(qc):
            entry["per_camera"][c] = {"q1_deg_max": float(qc[:, 0].max()),
                                      "q2_deg_max": float(qc[:, 1].max()),
                                      "frames": int(len(qc))}
    return entry


def _timing(times: FrameTimes, names: list[str]) -> dict[str, Any]:
    """The frame times [ms]: the first camera's (render and detect, medians, against a bare
    render), then every camera's."""
    render = {c: float(np.median(times.render_ms[c])) for c in names}
    detect = {c: float(np.median(times.detect_ms[c])) for c in names}
    first = names[0]
    return {
        "render_ms": render[first],
        "detect_ms": detect[first],
        "bare_render_ms": times.bare_ms[first],
        "render_detect_ms": render[first] + detect[first],
        "ratio_render_detect_to_bare": (render[first] + detect[first]) / times.bare_ms[first],
        "ratio_render_to_bare": render[first] / times.bare_ms[first],
        "timing_camera": first,
        "per_camera_timing_ms": {c: {"render": render[c], "detect": detect[c], "bare": times.bare_ms[c]}
                                 for c in names},
    }


def build_report(cfg: VisionConfig, setups: dict[str, CameraSetup], names: list[str],
                 layout: MarkerLayout, arms: list[str], frames: int, tally: VisionTally,
                 times: FrameTimes, rejected: list[int], codec: str | None) -> dict[str, Any]:
    """The report of :func:`~visionsync.vision_check.check.run_vision_check` (all but
    ``model_comparison``)."""
    any_rate = {p: (len(tally.seen_any[p] & tally.full_any[p]) / len(tally.full_any[p]))
                if tally.full_any[p] else None for p in layout.by_point}
    points = {mk.point: _point(tally, mk, names, any_rate[mk.point])
              for mk in sorted(layout.markers, key=lambda x: x.marker_id)}
    timing = _timing(times, names)
    joint = {arm: _joint_angle_error(tally, arm, names) for arm in arms}
    return {
        "scene": cfg.scene,
        "resolution": [setups[names[0]].truth.width, setups[names[0]].truth.height],
        "cameras": names,
        "frames": frames,
        "shadows": any(s.cfg.shadows for s in setups.values()),
        "camera_setup": {
            c: {"resolution": [s.cfg.width, s.cfg.height], "shadows": s.cfg.shadows,
                "distortion": list(s.cfg.distortion), "model_source": s.cfg.model,
                "pipeline_model": s.chosen,
                "calibration_file": str(s.calibration_file) if s.calibration_file else None}
            for c, s in setups.items()
        },
        "gl": gl_info(),
        "points": points,
        **timing,
        "wrong_ids": int(tally.wrong_ids) + len(rejected),
        "corner_fit": {c: _fit(tally.corner_fit[c]) for c in names},
        "edge_fit": {c: _fit(tally.edge_fit[c]) for c in names},
        "joint_angle_error_deg": joint,
        "video_codec": codec,
    }
