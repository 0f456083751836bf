"""``visionsync camera-error``: measure a scene camera's error on an experiment's own trajectories.

Renders the trajectory of CONFIG (driven by its true state) through the camera as the loop would
— its resolution, optics, lens, exposure and sub-frames from the config's ``[[sensors]]`` entry of
that camera — at every pixel-noise level asked, fits the error model
(:mod:`visionsync.calibration.error_model`) and adds it, as the entry of that camera setup, to
``calibration/<scene>_<camera>.error.json`` (an entry of the same setup is replaced only with
``--force``), with the figure of the error against the pose beside it,
``<scene>_<camera>.error.<setup id>.png``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from visionsync.commands.args import add_force, add_out, add_quiet
from visionsync.errors import ConfigError, OutputError, OutputExistsError

__all__ = ["register", "run", "NOISE_CAP"]

#: The most pixel-noise levels one measurement renders.
NOISE_CAP = 16


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "camera-error",
        help="measure a scene camera's error on an experiment's trajectories (R and fast sensing read it)",
        description=(__doc__ or "").split("\n\n", 1)[1].replace("%", "%%") if __doc__ else None,
    )
    p.add_argument("config", metavar="CONFIG", nargs="?", default="pot_carry_vision",
                   help="experiment config (TOML file) or preset whose trajectory is rendered "
                   "(default pot_carry_vision)")
    p.add_argument("--scene", default=None, help="the scene (default: the config's)")
    p.add_argument("--camera", required=True, help="the scene camera; its options from the config's "
                   "[[sensors]] entry of that name, else the defaults")
    p.add_argument("--pixel-noise", default="0,2,5,10,20,40", metavar="LEVELS",
                   help="pixel-noise levels to measure [grey levels], from 0, ascending "
                   "(default 0,2,5,10,20,40: the built-in studies' levels)")
    add_out(p, "the error-model file; default calibration/<scene>_<camera>.error.json", metavar="FILE")
    add_force(p, "the file's entry of the same camera setup")
    p.add_argument("--json", action="store_true", help="print the measured entry as JSON")
    add_quiet(p)
    p.set_defaults(func=run)


def _levels(text: str) -> tuple[float, ...]:
    import math

    try:
        levels = tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError:
        raise ConfigError(f"--pixel-noise must be comma-separated numbers, got {text!r}") from None
    if not levels or levels[0] != 0.0 or any(not math.isfinite(v) for v in levels) or any(
            b <= a for a, b in zip(levels, levels[1:])):
        raise ConfigError(f"--pixel-noise must start at 0 and ascend, got {text!r}")
    if len(levels) > NOISE_CAP or levels[-1] > 255.0:
        raise ConfigError(f"--pixel-noise: at most {NOISE_CAP} levels of 0..255 grey levels, got {text!r}")
    return levels


def _existing(path: Path, scene: str, camera: str, setup: dict[str, Any], force: bool) -> Any:
    """The file at ``path`` to add the entry to (None: a new file); OutputError where it is not a
    camera error model of this scene camera, or already holds this setup and ``force`` is not set."""
    from visionsync.calibration.error_model import describe_setup, read_error_models, setup_id
    from visionsync.errors import CalibrationError

    if not path.exists():
        return None
    try:
        models = read_error_models(path, scene, camera)
    except CalibrationError as exc:
        raise OutputError(f"--out {str(path)!r} is not a camera error model this command can add to "
                          f"({exc}); choose another --out") from None
    if models.entry(setup) is not None and not force:
        raise OutputExistsError(f"{str(path)!r} already holds the error model of {describe_setup(setup)} "
                                f"(setup {setup_id(setup)}); --force replaces it")
    return models


def run(args: argparse.Namespace) -> int:
    import dataclasses as dc

    from visionsync.commands.run import config_from_argument

    levels = _levels(args.pixel_noise)
    cfg = config_from_argument(args.config)  # a bad config is refused before the heavy imports

    from visionsync.atomic import atomic_write, check_output
    from visionsync.calibration.error_model import ErrorModelFile, error_model_path, setup_of
    from visionsync.sim.scene import resolve_scene_path
    from visionsync.vision_check.camera_error import camera_of, error_figure, measure_camera_error

    if args.scene is not None:
        cfg = dc.replace(cfg, scene=args.scene)
    scene = resolve_scene_path(cfg.scene).stem
    cam_cfg = camera_of(cfg, args.camera)
    path = Path(args.out) if args.out is not None else error_model_path(scene, args.camera)
    setup = setup_of(cam_cfg)
    existing = _existing(path, scene, args.camera, setup, args.force)
    # Writable, not a folder, checked before the work; an existing file is ours (read above) and
    # gets this entry added (or its own replaced, with --force).
    check_output(path, "file", force=True, label="--out", ours=lambda p: None)
    t0 = time.perf_counter()
    command = shlex.join(["visionsync", *sys.argv[1:]])
    model, frames = measure_camera_error(cfg, args.camera, levels, command=command)
    figure = path.with_name(f"{path.name.removesuffix('.json')}.{model.id}.png")
    model = dc.replace(model, provenance={**model.provenance, "figure": figure.name,
                                          "wall_time_s": round(time.perf_counter() - t0, 1)})
    doc = (existing or ErrorModelFile(path, scene, args.camera, ())).with_entry(model)
    fig = error_figure(model, frames)
    atomic_write(figure, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    atomic_write(path, lambda tmp: tmp.write_text(doc.to_json(), encoding="utf-8"))
    if args.json:
        print(json.dumps(model.to_dict(), indent=1))
    elif not args.quiet:
        print(_summary(model, frames, path, figure))
    return 0


def _summary(model: Any, frames: Any, path: Path, figure: Path) -> str:
    """The measured model per point: frames, the RMS per axis at each level beside the pipeline's
    expected error and the noise-free error in the base frame the camera measured at start-up
    (what the estimator sees), the pose part's core, tail and correlation length."""
    import numpy as np

    levels = [lv.pixel_noise for lv in next(iter(model.points.values())).levels]
    head = f"{'point':<12} {'frames':>6} " + " ".join(f"{f'rms@{lv:g}':>8}" for lv in levels) + \
        f" {'pipeline':>8} {'base fr.':>8} {'core':>7} {'tail':>6} {'corr px':>7}"
    lines = [f"{model.scene} / {model.camera}, setup {model.id}: error per axis [mm] on "
             f"{model.provenance.get('frames')} frames of {model.provenance.get('config')}",
             head, "-" * len(head)]
    for name, pm in model.points.items():
        pipe = float(np.nanmedian(frames[0.0].sigma[name])) * 1e3
        rms = " ".join(f"{1e3 * lv.rms:>8.4f}" for lv in pm.levels)
        eb = frames[0.0].base_frame_error(name)
        base = f"{1e3 * float(np.sqrt(np.nanmean(eb ** 2))):>8.4f}" if eb is not None else f"{'':>8}"
        lines.append(f"{name:<12} {pm.frames:>6} {rms} {pipe:>8.4f} {base} {1e3 * pm.core_sigma:>7.4f} "
                     f"{100 * pm.tail_p:>5.1f}% {pm.corr_px:>7.2f}")
    lines += ["", "R of the loop's estimators (measured: the cores, the tails left to the robust update) "
              "over the error measured, per axis, on these frames:",
              f"{'point':<12} " + " ".join(f"{f'@{lv:g}':>8}" for lv in levels)]
    for name, pm in model.points.items():
        ratios = [r_ratio(pm, frames[lv], name, lv) for lv in levels]
        lines.append(f"{name:<12} " + " ".join(f"{r:>8.2f}" for r in ratios))
    lines.append(f"wrote {path} and {figure}")
    return "\n".join(lines)


def r_ratio(pm: Any, frames: Any, point: str, level: float) -> float:
    """The RMS over ``frames`` of the 1-sigma a measured R assumes for ``point`` at ``level`` grey
    levels, at each frame's pixel (the mixtures' cores: what the estimators take as R, their tails
    left to the robust update), over the RMS per axis of the error measured there."""
    import numpy as np

    e = frames.plane_error(point)
    seen = np.all(np.isfinite(e), axis=1)
    if not seen.any():
        return float("nan")
    sig = [pm.sigma(u, v, level, tails=False) for u, v in frames.uv[point][seen]]
    return float(np.sqrt(np.mean(np.square(sig))) / np.sqrt(np.mean(e[seen] ** 2)))
