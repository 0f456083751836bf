"""``visionsync vision-check``: how well the simulated cameras see the markers, in millimetres.

Report (``report.json``, and stdout with ``--json``), besides the per-point detection rates and
errors through the pipeline's own camera model (``points``), timing and diagnostics:

* ``camera_setup``: per camera ``resolution`` [px], ``shadows``, ``distortion`` (k1, k2, p1, p2,
  k3 of the rendered frames), ``model_source`` (``auto`` / ``truth`` / ``calibration`` / path as
  configured), ``pipeline_model`` (``truth`` or ``calibrated``: what ``points`` was measured with)
  and ``calibration_file`` (the file behind ``calibrated``, or null).
* ``model_comparison``: per camera, the same frames measured through every available model:
  ``models`` (``["truth"]`` or ``["truth", "calibrated"]``), ``pipeline_model``,
  ``calibration_file``; ``points`` -> point -> ``truth`` / ``calibrated`` -> ``n``, ``mean``,
  ``p95``, ``max`` [mm] of the world-position error in the frames where the marker is fully
  visible, and ``ratio_mean`` (calibrated mean / truth mean; null without a calibration); and the
  same pooled over ``all_points`` and over the ``end_effector`` points.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from visionsync.atomic import atomic_dir, write_text
from visionsync.commands.args import (
    add_force,
    add_out,
    add_quiet,
    count,
    number,
    output_target,
    progress,
    seed,
)
from visionsync.errors import ConfigError
from visionsync.inputs import (
    CAMERA_BLUR_PX,
    CAMERA_MULTISAMPLE,
    MAX_BLUR_PX,
    MAX_MULTISAMPLE,
    MAX_POSES,
    check_input_file,
)

if TYPE_CHECKING:
    from visionsync.config import VisionConfig

log = logging.getLogger(__name__)

#: What a vision-check folder holds (``--force`` replaces one that holds nothing else).
VISION_FILES = ("report.json", "error_vs_position.png", "video.mp4")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "vision-check",
        help="render a scene over workspace poses, detect markers, score against ground truth",
        description=(
            "Render the scene from its camera(s) over arm poses covering the workspace, detect "
            "every ArUco marker (and colour blob), convert to world positions and report, per "
            "point, the detection rate and the position error against MuJoCo's ground truth, "
            "plus render/detect time per frame next to a bare Renderer.render(). The pipeline "
            "measures with the camera model --camera-model chooses, and the report also gives "
            "every point's world error through the ground-truth model and through the "
            "calibrated one (when a calibration file exists): the cost of calibration error. "
            "Settings come from --config FILE.toml (a [[cameras]] table per camera: name, "
            "width, height, shadows, distortion, model); flags given on the command line "
            "override the file."
        ),
        epilog=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", type=Path, default=None, metavar="FILE.toml",
                   help="vision config (scene, poses, seed, blobs, [[cameras]])")
    p.add_argument("--scene", default=None, help="scene name or MJCF path (default pot_carry)")
    p.add_argument("--camera", action="append", default=[],
                   help="camera to use (repeatable; default: the config's cameras, else every "
                   "camera of the scene)")
    p.add_argument("--resolution", default=None, help="WxH for every camera (default 640x480)")
    p.add_argument("--poses", type=count(1, MAX_POSES), default=None,
                   help=f"number of arm poses, 1..{MAX_POSES:,} (default 60)")
    p.add_argument("--seed", type=seed, default=None, help="seed of the pose sampler, >= 0 (default 0)")
    p.add_argument("--shadows", action="store_true", default=None,
                   help="render shadows (slow on a CPU)")
    p.add_argument("--no-blobs", action="store_true", help="skip the colour-blob detector")
    p.add_argument("--distortion", default=None, metavar="k1,k2,p1,p2,k3",
                   help="lens distortion of every camera's frames (default none)")
    p.add_argument("--blur", type=number(0.0, MAX_BLUR_PX, " px"), default=None, metavar="PX",
                   help=f"the lens's Gaussian PSF 1-sigma of every camera, 0..{MAX_BLUR_PX:g} px "
                   f"(default {CAMERA_BLUR_PX:g})")
    p.add_argument("--multisample", type=count(0, MAX_MULTISAMPLE), default=None, metavar="N",
                   help=f"offscreen samples per pixel of every camera (default {CAMERA_MULTISAMPLE}: none)")
    p.add_argument("--camera-model", default=None, metavar="{auto,truth,pinhole,calibration,PATH}",
                   help="camera model of the pipeline: auto (calibration/<scene>_<camera>.yaml "
                   "when present, else truth; the default), truth, pinhole (the true intrinsics "
                   "without the lens: an uncalibrated camera), calibration (that file, required) or "
                   "the path of a calibration file")
    add_out(p, "a new folder for report.json and error_vs_position.png (default results/vision_check)",
            default=Path("results/vision_check"))
    add_force(p, "an existing vision-check folder (one that holds only its own files)")
    p.add_argument("--video", action="store_true", help="also write video.mp4 (H.264)")
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    add_quiet(p)
    p.set_defaults(func=run)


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
    for c, cmp in report.get("model_comparison", {}).items():
        setup = report["camera_setup"][c]
        dist = ", ".join(f"{v:g}" for v in setup["distortion"])
        lines.append(f"{c}: world error through each camera model (lens distortion {dist}; "
                     f"pipeline uses {cmp['pipeline_model']}"
                     + (f", file {cmp['calibration_file']}" if cmp["calibration_file"] else "")
                     + ")")
        labels = cmp["models"]
        head = "".join(f" {lab + ' mean':>15s} {lab + ' max':>14s}" for lab in labels)
        lines.append(f"  {'point':14s}{head} {'ratio':>6s}  [mm]")
        rows = list(cmp["points"].items()) + [("all points", cmp["all_points"]),
                                              ("end effectors", cmp["end_effector"])]
        for p, e in rows:
            vals = "".join(f" {f(e[lab]['mean'], 15)} {f(e[lab]['max'], 14)}" for lab in labels)
            ratio = f"{e['ratio_mean']:6.2f}" if e["ratio_mean"] is not None else "     -"
            lines.append(f"  {p:14s}{vals} {ratio}")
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


def _vision_config(args: argparse.Namespace) -> VisionConfig:
    """The config file (or the defaults), with every flag given on the command line applied."""
    from dataclasses import replace

    from visionsync.config import CAMERA_MODEL_SOURCES, CameraConfig, VisionConfig, load_vision_config

    # the file first: a bad one is refused before the camera's stack is imported
    cfg = load_vision_config(args.config) if args.config is not None else VisionConfig()

    from visionsync.geometry.lens import parse_distortion
    from visionsync.sensors.camera_setup import parse_resolution

    top: dict[str, Any] = {}
    if args.scene is not None:
        top["scene"] = args.scene
    if args.poses is not None:
        top["poses"] = args.poses
    if args.seed is not None:
        top["seed"] = args.seed
    if args.no_blobs:
        top["blobs"] = False
    cam: dict[str, Any] = {}
    if args.resolution is not None:
        cam["width"], cam["height"] = parse_resolution(args.resolution)
    if args.shadows:
        cam["shadows"] = True
    if args.distortion is not None:
        cam["distortion"] = parse_distortion(args.distortion)
    if args.blur is not None:
        cam["blur"] = args.blur
    if args.multisample is not None:
        cam["multisample"] = args.multisample
    if args.camera_model is not None:
        if not args.camera_model.strip():
            raise ConfigError(f"--camera-model must be one of {', '.join(CAMERA_MODEL_SOURCES)} or "
                              "a calibration file path")
        cam["model"] = args.camera_model
    cameras = list(cfg.cameras)
    if args.camera:
        by_name = {c.name: c for c in cameras}
        cameras = [by_name.get(n, CameraConfig(name=n)) for n in args.camera]
    if cam and not cameras:
        # Every camera of the scene, each with the flags applied.
        cameras = [CameraConfig(name=n) for n in _scene_cameras(top.get("scene", cfg.scene))]
    cameras = [replace(c, **cam) for c in cameras]
    return replace(cfg, cameras=tuple(cameras), **top)


def _scene_cameras(scene: str) -> list[str]:
    import mujoco

    from visionsync.geometry.camera import camera_names
    from visionsync.sim.scene import resolve_scene_path

    return camera_names(mujoco.MjModel.from_xml_path(str(resolve_scene_path(scene))))


def _auto_models(cfg: VisionConfig) -> tuple[VisionConfig, dict[str, str]]:
    """``auto`` never measures with a calibration made through another lens than the frames'.

    Such a camera falls back to the ground-truth model, with a note (logged, and in the report
    as ``camera_setup.<camera>.model_note``); the calibration is still compared. An explicit
    ``calibration`` or path is used as asked (the vision check warns of the mismatch).
    """
    from dataclasses import replace

    from visionsync.calibration.files import default_calibration_name, lens_mismatch, read_calibration
    from visionsync.config import CameraConfig
    from visionsync.paths import calibration_file

    notes: dict[str, str] = {}
    cameras = []
    for c in cfg.cameras or [CameraConfig(name=n) for n in _scene_cameras(cfg.scene)]:
        path = calibration_file(default_calibration_name(cfg.scene, c.name))
        if c.model == "auto" and path.is_file():
            why = lens_mismatch(read_calibration(path), c.distortion)
            if why is not None:
                notes[c.name] = (f"--camera-model auto: {path} not used ({why}); measuring with the "
                                 "ground-truth model")
                log.warning("camera %r: %s", c.name, notes[c.name])
                c = replace(c, model="truth")
        cameras.append(c)
    if not notes:
        return cfg, notes
    return replace(cfg, cameras=tuple(cameras)), notes


def run(args: argparse.Namespace) -> int:
    if args.config is not None:  # a file that is not there refused before the config's stack loads
        check_input_file(args.config, "config file", ConfigError)
    cfg = _vision_config(args)
    # before anything is rendered, or the renderer imported
    target = output_target(args.out, args, owns=VISION_FILES, key=("report.json",))
    from visionsync.plots.run import save_figure
    from visionsync.plots.vision import error_vs_position
    from visionsync.vision_check.check import run_vision_check

    cfg, notes = _auto_models(cfg)
    with atomic_dir(target) as tmp:  # published whole, the video included, or not at all
        video = tmp / "video.mp4" if args.video else None
        report, arrays = run_vision_check(cfg, video=video, progress=progress(args) and not args.json)
        for cam, note in notes.items():
            report["camera_setup"][cam]["model_source"] = "auto"
            report["camera_setup"][cam]["model_note"] = note
        text = json.dumps(report, indent=2, allow_nan=False)
        write_text(tmp / "report.json", text)
        save_figure(error_vs_position(arrays, report), tmp / "error_vs_position.png")
    log.info("wrote %s (report.json, error_vs_position.png%s)", args.out,
             ", video.mp4" if args.video else "")
    if args.json:
        sys.stdout.write(text + "\n")
    elif not args.quiet:
        sys.stdout.write(_summary(report) + "\n")
    return 0
