"""``visionsync vision-check``: how well the simulated cameras see the markers, in millimetres."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from visionsync.errors import ConfigError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "vision-check",
        help="render a scene over workspace poses, detect markers, score against ground truth",
        description=(
            "Render the scene from its camera(s) over arm poses covering the workspace, detect "
            "every ArUco marker (and colour blob), convert to world positions and report, per "
            "point, the detection rate and the position error against MuJoCo's ground truth, "
            "plus render/detect time per frame next to a bare Renderer.render()."
        ),
    )
    p.add_argument("--scene", default="pot_carry", help="scene name or MJCF path")
    p.add_argument("--camera", action="append", default=[],
                   help="camera to use (repeatable; default: every camera of the scene)")
    p.add_argument("--resolution", default="640x480", help="WxH (default 640x480)")
    p.add_argument("--poses", type=int, default=60, help="number of arm poses (default 60)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pose sampler")
    p.add_argument("--shadows", action="store_true", help="render shadows (slow on a CPU)")
    p.add_argument("--no-blobs", action="store_true", help="skip the colour-blob detector")
    p.add_argument("--out", type=Path, default=Path("results/vision_check"),
                   help="folder for report.json and error_vs_position.png")
    p.add_argument("--video", action="store_true", help="also write video.mp4 (H.264)")
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.set_defaults(func=run)


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _summary(report: dict[str, Any]) -> str:
    lines = [f"scene {report['scene']}, cameras {', '.join(report['cameras'])}, "
             f"{report['resolution'][0]}x{report['resolution'][1]}, {report['frames']} poses, "
             f"GL {report['gl']['backend']} / {report['gl']['gl_renderer']}"]
    lines.append(f"{'point':14s} {'camera':9s} {'det.rate':>8s} {'mean':>7s} {'p95':>7s} "
                 f"{'max':>7s} {'pnp mean':>9s} {'blob mean':>9s}  [mm]")

    def f(x: float | None, w: int = 7) -> str:
        return f"{x:{w}.3f}" if x is not None else " " * (w - 1) + "-"

    for p, e in report["points"].items():
        for c, s in e["per_camera"].items():
            lines.append(f"{p:14s} {c:9s} {f(s['detection_rate'], 8)} {f(s['error_mm_mean'])} "
                         f"{f(s['error_mm_p95'])} {f(s['error_mm_max'])} "
                         f"{f(s['pnp_error_mm_mean'], 9)} {f(s['blob_error_mm_mean'], 9)}")
        lines.append(f"{p:14s} {'fused':9s} {f(e['detection_rate'], 8)} {f(e['error_mm_mean'])} "
                     f"{f(e['error_mm_p95'])} {f(e['error_mm_max'])}")
    lines.append(f"wrong ids: {report['wrong_ids']}")
    for c in report["cameras"]:
        cf, ef = report["corner_fit"][c], report["edge_fit"][c]
        if cf["n"] and ef["n"]:
            lines.append(
                f"{c}: ArUco corners inset {cf['inset_px']:+.3f} px, shift "
                f"({cf['shift_px'][0]:+.3f}, {cf['shift_px'][1]:+.3f}) px; rendered edges inset "
                f"{ef['inset_px']:+.3f} px, shift ({ef['shift_px'][0]:+.3f}, "
                f"{ef['shift_px'][1]:+.3f}) px (edge rms {ef['rms_px']:.3f} px)")
    for arm, j in report["joint_angle_error_deg"].items():
        if j["frames"]:
            lines.append(f"{arm}: joint angles from fused markers, |dq1| mean {j['q1_deg_mean']:.3f}"
                         f" max {j['q1_deg_max']:.3f} deg, |dq2| mean {j['q2_deg_mean']:.3f} max "
                         f"{j['q2_deg_max']:.3f} deg")
    lines.append(
        f"timing ({report['timing_camera']}): render {report['render_ms']:.2f} ms + detect "
        f"{report['detect_ms']:.2f} ms = {report['render_detect_ms']:.2f} ms per frame; bare "
        f"Renderer.render() {report['bare_render_ms']:.2f} ms; ratio "
        f"{report['ratio_render_detect_to_bare']:.2f} (render alone "
        f"{report['ratio_render_to_bare']:.2f})")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from visionsync.experiment.vision_check import VisionCheckConfig, parse_resolution, run_vision_check
    from visionsync.experiment.vision_plots import error_vs_position

    width, height = parse_resolution(args.resolution)
    if args.poses < 1:
        raise ConfigError(f"--poses must be >= 1, got {args.poses}")
    cfg = VisionCheckConfig(scene=args.scene, cameras=tuple(args.camera), width=width,
                            height=height, n_poses=args.poses, seed=args.seed,
                            shadows=args.shadows, blobs=not args.no_blobs)
    video = args.out / "video.mp4" if args.video else None
    if video is not None:
        video.parent.mkdir(parents=True, exist_ok=True)
    report, arrays = run_vision_check(cfg, video=video)
    text = json.dumps(report, indent=2, allow_nan=False)
    _atomic_write(args.out / "report.json", text.encode())
    fig = error_vs_position(arrays, report)
    fig_path = args.out / "error_vs_position.png"
    tmp = fig_path.with_name(".error_vs_position.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, fig_path)
    log.info("wrote %s, %s%s", args.out / "report.json", fig_path,
             f", {video}" if video is not None else "")
    if args.json:
        sys.stdout.write(text + "\n")
    else:
        sys.stdout.write(_summary(report) + "\n")
    return 0
