"""``visionsync calibrate``: calibrate a scene camera from rendered ChArUco views."""

from __future__ import annotations

import argparse
import json
from typing import Any

from visionsync.calibrate.settings import MAX_TILT_DEG, MIN_VIEWS
from visionsync.commands.args import add_force, add_out, add_quiet, count, number, progress, seed
from visionsync.inputs import (
    CAMERA_BLUR_PX,
    CAMERA_MULTISAMPLE,
    MAX_BLUR_PX,
    MAX_IMAGE_SIDE,
    MAX_MULTISAMPLE,
    MAX_POSES,
    MAX_VIEWS,
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "calibrate",
        help="calibrate a scene camera (intrinsics, distortion, pose) from rendered ChArUco views",
        description="Move a ChArUco board through planned poses, render and detect it, "
        "calibrate with cv2.calibrateCamera, estimate the camera pose by two routes and score "
        "every parameter against MuJoCo's ground truth.",
    )
    p.add_argument("--scene", required=True, help="scene name (see `visionsync scenes`) or MJCF")
    p.add_argument("--camera", required=True, help="camera name in the scene")
    p.add_argument("--views", type=count(MIN_VIEWS, MAX_VIEWS), default=30,
                   help=f"board views to render, {MIN_VIEWS}..{MAX_VIEWS:,} (default 30)")
    p.add_argument("--distortion", default="0,0,0,0,0", metavar="k1,k2,p1,p2,k3",
                   help="lens distortion applied to every frame (default none)")
    p.add_argument("--blur", type=number(0.0, MAX_BLUR_PX, " px"), default=CAMERA_BLUR_PX, metavar="PX",
                   help=f"the lens's Gaussian PSF 1-sigma, 0..{MAX_BLUR_PX:g} px (default "
                   f"{CAMERA_BLUR_PX:g}, the loop cameras' default)")
    p.add_argument("--multisample", type=count(0, MAX_MULTISAMPLE), default=CAMERA_MULTISAMPLE, metavar="N",
                   help=f"offscreen samples per pixel, 0..{MAX_MULTISAMPLE} (default {CAMERA_MULTISAMPLE}: "
                   "none)")
    p.add_argument("--width", type=count(1, MAX_IMAGE_SIDE), default=640,
                   help="image width [px] (default 640)")
    p.add_argument("--height", type=count(1, MAX_IMAGE_SIDE), default=480,
                   help="image height [px] (default 480)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the view planner (>= 0)")
    p.add_argument("--max-tilt", type=number(0.0, MAX_TILT_DEG, " deg"), default=30.0, metavar="DEG",
                   help=f"largest board tilt, 0..{MAX_TILT_DEG:g} deg (0 gives a degenerate, "
                   "fronto-parallel set)")
    add_out(p, "the calibration file (default calibration/<scene>_<camera>.yaml); an existing file is "
            "never replaced without --force", metavar="FILE")
    add_force(p, "existing calibration files (in a checkout the default path holds the shipped "
              "calibration the vision check and the tests read)")
    p.add_argument("--format", choices=("opencv", "ros", "both"), default="both",
                   help="file layout: OpenCV FileStorage YAML, ROS camera_info YAML, or both "
                   "(<stem>.ros.yaml next to the OpenCV file)")
    p.add_argument("--check-poses", type=count(0, MAX_POSES), default=20, metavar="N",
                   help="workspace poses for the world-error comparison true vs calibrated "
                   "model (default 20, 0 skips it)")
    p.add_argument("--no-write", action="store_true", help="report only; write no file")
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from visionsync.paths import resolve_scene_path

    resolve_scene_path(args.scene)  # an unknown scene refused before the renderer's stack is imported
    from visionsync.calibrate.driver import CalibrateConfig, output_targets, run_calibration
    from visionsync.geometry.lens import parse_distortion

    cfg = CalibrateConfig(
        scene=args.scene, camera=args.camera, views=args.views, width=args.width,
        height=args.height, dist=parse_distortion(args.distortion), seed=args.seed,
        multisample=args.multisample, blur=args.blur,
        max_tilt_deg=args.max_tilt, out=args.out, fmt=args.format, write=not args.no_write,
        check_poses=args.check_poses, force=args.force,
    )
    output_targets(cfg)  # the files are checked before anything is rendered
    result = run_calibration(cfg, progress=progress(args))
    report = result.report
    if args.json:
        print(json.dumps(report, indent=2))
    elif not args.quiet:
        print(_summary(report))
    return 0


def _summary(r: dict[str, Any]) -> str:
    e, est, tru = r["errors"], r["estimated"], r["truth"]
    lines = [
        f"{r['scene']} / {r['camera']} {r['image_size'][0]}x{r['image_size'][1]}: "
        f"{r['views_used']} of {r['views_requested']} views used, RMS {r['rms_px']:.4f} px, "
        f"{r['wall_time_s']:.1f} s",
    ]
    for view, why in r["rejected"].items():
        lines.append(f"  rejected view {view}: {why}")
    for k in ("fx", "fy", "cx", "cy"):
        lines.append(f"  {k}: {est[k]:10.4f} px   truth {tru[k]:10.4f}   error "
                     f"{e[k + '_px']:+8.4f} px ({e[k + '_pct']:+.4f} %)")
    names = ("k1", "k2", "p1", "p2", "k3")
    for k, a, b in zip(names, est["dist"], tru["dist"], strict=True):
        lines.append(f"  {k}: {a:+.5f}   truth {b:+.5f}   error {a - b:+.5f}")
    for route, x in r["extrinsics"].items():
        if "error" in x:
            lines.append(f"  pose by {route}: unavailable ({x['error']})")
        else:
            lines.append(f"  pose by {route} ({x['points']} points): position error "
                         f"{x['camera_position_error_mm']:.3f} mm, orientation error "
                         f"{x['camera_orientation_error_deg']:.4f} deg")
            for key, what in (("uncertainty", "residuals"),
                              ("uncertainty_at_corner_sigma", "corner sigma")):
                u = x.get(key)
                if u:
                    axis = ", ".join(f"{v:+.2f}" for v in u["weakest_rotation_axis_world"])
                    lines.append(f"    1-sigma ({what}, {u['sigma_px']:.3f} px): position "
                                 f"{u['sigma_position_mm_norm']:.3f} mm, weakest rotation "
                                 f"{u['sigma_weakest_rotation_deg']:.4f} deg about ({axis})")
    check = r.get("world_error_mm")
    if check:
        for label, s in check["end_effector"].items():
            if s["mean"] is not None:
                lines.append(f"  end-effector world error through the {label} model: mean "
                             f"{s['mean']:.3f} mm, p95 {s['p95']:.3f} mm, max {s['max']:.3f} mm "
                             f"({s['n']} detections in {check['poses']} poses)")
    for path in r["files"]:
        lines.append(f"  wrote {path}")
    return "\n".join(lines)
