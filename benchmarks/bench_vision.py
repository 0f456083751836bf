"""Render + detect of one camera frame against a bare ``mujoco.Renderer.render()``, in one run.

    python benchmarks/bench_vision.py [--scene pot_carry] [--camera overhead]
                                      [--resolution 640x480] [--frames 100] [--shadows]

Both paths render the same scene, camera, size and poses, in alternating blocks (so drift of the
machine's load hits both); medians are printed with the ratio. No assertion: this is a
measurement, reported by ``vision-check`` as well.
"""

from __future__ import annotations

import argparse
import logging
import time

import mujoco
import numpy as np

from visionsync.geometry.camera import CameraModel
from visionsync.perception.detect import ArucoMarkerDetector
from visionsync.perception.markers import MarkerLayout
from visionsync.rendering.render import CameraRenderer, RenderSettings, gl_info
from visionsync.sensors.camera_setup import parse_resolution
from visionsync.sim.scene import Scene
from visionsync.vision_check.poses import set_pose, workspace_poses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="pot_carry")
    ap.add_argument("--camera", default="overhead")
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--shadows", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    w, h = parse_resolution(args.resolution)

    plant = Scene(args.scene, ())
    layout = MarkerLayout(plant.model, plant.data)
    plant = Scene(args.scene, tuple(layout.arms))
    m, d = plant.model, plant.data
    cam = CameraModel.from_mujoco(m, d, args.camera, w, h)
    poses = workspace_poses(plant, layout.arms, [cam], layout, np.random.default_rng(0), 20)
    ours = CameraRenderer(m, args.camera, RenderSettings(w, h, shadows=args.shadows))
    bare = mujoco.Renderer(m, height=h, width=w)
    detector = ArucoMarkerDetector(layout.dictionary, set(layout.by_id))
    t_r, t_d, t_b = [], [], []
    ours.render(d)
    bare.update_scene(d, camera=args.camera)
    bare.render()
    n = 0
    while n < args.frames:
        block = poses[: min(len(poses), args.frames - n)]
        for pose in block:
            set_pose(plant, pose)
            t0 = time.perf_counter()
            img = ours.render(d)
            t1 = time.perf_counter()
            detector.detect(img)
            t2 = time.perf_counter()
            t_r.append(t1 - t0)
            t_d.append(t2 - t1)
        for pose in block:
            set_pose(plant, pose)
            t0 = time.perf_counter()
            bare.update_scene(d, camera=args.camera)
            bare.render()
            t_b.append(time.perf_counter() - t0)
        n += len(block)
    ours.close()
    bare.close()
    r, dt, b = (1e3 * float(np.median(x)) for x in (t_r, t_d, t_b))
    info = gl_info()
    print(f"scene {args.scene}, camera {args.camera}, {w}x{h}, shadows {args.shadows}, "
          f"{n} frames, GL {info['backend']} / {info['gl_renderer']}")
    print(f"render      {r:7.2f} ms (median)")
    print(f"detect      {dt:7.2f} ms")
    print(f"render+det  {r + dt:7.2f} ms")
    print(f"bare render {b:7.2f} ms  (mujoco.Renderer.update_scene + render)")
    print(f"ratio       {(r + dt) / b:7.2f}  (render+detect / bare); render alone {r / b:.2f}")


if __name__ == "__main__":
    main()
