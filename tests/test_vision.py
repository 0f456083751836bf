"""Marker vision against MuJoCo's ground truth: detection, plane intersection, PnP, blobs,
occlusion, fusion, joint angles, and the camera-model check that does not rely on ArUco.

Budgets (640x480 overhead camera, 1.3 m above the table, 2.2 mm per pixel at the arm plane):
end-effector error mean <= 0.3 mm and max <= 1 mm (the issue's targets).
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

from visionsync.dynamics.arm import PlanarKinematics
from visionsync.errors import RenderError, SceneError
from visionsync.geometry.camera import CameraModel
from visionsync.perception.detect import ArucoMarkerDetector, BlobDetector
from visionsync.perception.edges import corner_offsets, edge_offsets, fit_shift_inset
from visionsync.perception.markers import MarkerLayout
from visionsync.perception.pose import (
    fuse,
    joint_angles_from_points,
    measure_blobs,
    measure_markers,
)
from visionsync.rendering.render import CameraRenderer, RenderSettings, ensure_gl_backend
from visionsync.sim.markers import BLOB_GROUP, aruco_texture, texture_name
from visionsync.sim.scene import Scene
from visionsync.sim.scenes import SCENE_DIR, SCENES

EE_MEAN_MM, EE_MAX_MM = 0.3, 1.0


class Rig:
    """The pot scene with both cameras' renderers, models and the detectors."""

    def __init__(self) -> None:
        self.plant = Scene("pot_carry", ("left", "right"))
        self.m, self.d = self.plant.model, self.plant.data
        self.layout = MarkerLayout(self.m, self.d)
        self.cams = {c: CameraModel.from_mujoco(self.m, self.d, c, 640, 480)
                     for c in ("overhead", "oblique")}
        self.renderers = {c: CameraRenderer(self.m, c) for c in self.cams}
        self.detector = ArucoMarkerDetector(self.layout.dictionary, set(self.layout.by_id))

    def pose(self, q: dict[str, tuple[float, float]]) -> None:
        from visionsync.vision_check.poses import set_pose

        set_pose(self.plant, {k: np.array(v) for k, v in q.items()})

    def measure(self, camera: str):
        img = self.renderers[camera].render(self.d)
        dets = self.detector.detect(img)
        return img, dets, measure_markers(self.layout, self.cams[camera], dets, self.d.time)

    def truth(self, point: str) -> np.ndarray:
        return self.d.site_xpos[self.layout.by_point[point].point_site]


@pytest.fixture(scope="module")
def rig() -> Rig:
    try:
        ensure_gl_backend()
    except RenderError as exc:
        pytest.skip(f"no OpenGL backend on this machine: {exc}")
    r = Rig()
    yield r
    for x in r.renderers.values():
        x.close()


#: A pose with the pot task's grasp (left EE at (-0.1, 0.4), right at (0.1, 0.4)), elbows up.
def _task_pose(rig: Rig) -> dict[str, tuple[float, float]]:
    out = {}
    for p, x in (("left", (-0.1, 0.4)), ("right", (0.1, 0.4))):
        h = rig.plant.arms[p]
        kin = PlanarKinematics(h.params.l1, h.params.l2)
        xb = h.from_task(np.array(x))
        out[p] = tuple(kin.ik(xb, kin.elbow_sign(xb, "up")))
    return out


@pytest.mark.render
def test_rendered_edges_match_projection_aruco_corners_inset(rig: Rig) -> None:
    """Camera model exact to << 0.1 px (no ArUco involved); ArUco corners sit inside.

    A half-pixel slip of the principal point would show as a 0.5 px shift of the rendered
    edges; the fit's standard error over ~500 edge samples of 0.05 px rms is ~0.003 px.
    """
    rig.pose(_task_pose(rig))
    img, dets, _ = rig.measure("overhead")
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    edges, corners = [], []
    for det in dets:
        mk = rig.layout.by_id[det.marker_id]
        true_uv = rig.cams["overhead"].project(mk.corners_world(rig.d))
        es = edge_offsets(gray, true_uv, det.side_px / 6)
        edges.append(np.column_stack([es.normals, es.offsets]))
        n, o = corner_offsets(det.corners, true_uv)
        corners.append(np.column_stack([n, o]))
    e = np.vstack(edges)
    shift, inset, rms = fit_shift_inset(e[:, :2], e[:, 2])
    assert len(e) > 150
    assert np.all(np.abs(shift) < 0.03) and abs(inset) < 0.03, (shift, inset, rms)
    c = np.vstack(corners)
    c_shift, c_inset, _ = fit_shift_inset(c[:, :2], c[:, 2])
    assert 0.1 < c_inset < 0.8  # the detector's inward bias, not the camera model's
    assert np.all(np.abs(c_shift) < 0.1)


# Left end-effector targets in the task frame: image centre, near the left, bottom and top
# edges of the overhead image (>= 35 px from the border), each with both elbow branches.
_TARGETS = [(0.0, 0.25), (-0.62, 0.25), (-0.4, -0.2), (-0.3, 0.66), (-0.55, 0.55)]


@pytest.mark.render
@pytest.mark.parametrize("elbow", ["up", "down"])
def test_marker_at_known_poses_within_target(rig: Rig, elbow: str) -> None:
    h = rig.plant.arms["left"]
    kin = PlanarKinematics(h.params.l1, h.params.l2)
    errors = []
    for target in _TARGETS:
        xb = h.from_task(np.array(target))
        q = kin.ik(xb, kin.elbow_sign(xb, elbow))
        rig.pose({"left": tuple(q), "right": (math.pi / 2, 0.4)})
        _, dets, meas = rig.measure("overhead")
        ids = sorted(d.marker_id for d in dets)
        assert len(ids) == len(set(ids)) and set(ids) <= set(rig.layout.by_id)
        m = meas["left/ee"]
        assert m.seen and m.camera == "overhead" and m.method == "plane" and m.sigma < 1e-3
        errors.append(np.linalg.norm(m.p_world - rig.truth("left/ee")) * 1e3)
    assert max(errors) <= EE_MAX_MM, errors
    assert np.mean(errors) <= EE_MEAN_MM, errors


@pytest.mark.render
def test_pnp_reported_and_far_less_accurate_in_depth(rig: Rig) -> None:
    rig.pose(_task_pose(rig))
    _, _, meas = rig.measure("overhead")
    m = meas["left/ee"]
    e_plane = np.linalg.norm(m.p_world - rig.truth("left/ee"))
    e_pnp = np.linalg.norm(m.p_world_pnp - rig.truth("left/ee"))
    # A 0.3 px corner bias on a ~32 px marker scales PnP's depth by ~2 %: ~25 mm at 1.26 m.
    assert e_pnp < 0.06
    assert e_pnp > 5 * e_plane


@pytest.mark.render
def test_hidden_marker_is_missing_and_segmentation_says_occluded(rig: Rig) -> None:
    rig.pose(_task_pose(rig))
    # Put the (mocap) pot right under the left end effector: its lid marker is covered by the
    # larger end-effector plate above it.
    d = rig.d
    d.mocap_pos[rig.plant.pot_mocap] = rig.truth("left/ee") * np.array([1, 1, 0])
    mujoco.mj_forward(rig.m, d)
    _, dets, meas = rig.measure("overhead")
    assert not meas["pot"].seen and math.isinf(meas["pot"].sigma)
    assert np.all(np.isnan(meas["pot"].p_world))
    assert meas["left/ee"].seen
    seg = rig.renderers["overhead"].segmentation(d)
    pot_plate = rig.layout.by_point["pot"].geom
    assert (seg == pot_plate).sum() == 0
    assert (seg == rig.layout.by_point["left/ee"].geom).sum() > 500


@pytest.mark.slow
@pytest.mark.render
def test_fusion_of_two_cameras_no_worse_than_the_better(rig: Rig) -> None:
    """Inverse-variance fusion over 12 poses: mean and rms within 5 % of the better camera.

    With the expected errors ranked right, the fused error is at most the better one's in
    expectation (not frame by frame: the max is only held to the 1 mm budget); 5 % covers the
    sampling noise of 12 poses x 6 arm markers.
    """
    from visionsync.vision_check.check import FULL_VIEW_FRACTION, plate_area_px
    from visionsync.vision_check.poses import workspace_poses

    rng = np.random.default_rng(7)
    poses = workspace_poses(rig.plant, ["left", "right"], list(rig.cams.values()), rig.layout,
                            rng, 12)
    errs = {"overhead": [], "oblique": [], "fused": []}
    for pose in poses:
        rig.pose({k: tuple(v) for k, v in pose.items()})
        meas = {c: rig.measure(c)[2] for c in rig.cams}
        counts = {c: np.bincount(rig.renderers[c].segmentation(rig.d).ravel() + 1,
                                 minlength=rig.m.ngeom + 1)[1:] for c in rig.cams}
        for mk in rig.layout.markers:
            # Fully visible in both cameras (plates of crossing arms may overlap).
            fully = all(counts[c][mk.geom] >= FULL_VIEW_FRACTION
                        * plate_area_px(rig.cams[c], rig.m, rig.d, mk.geom)[0] for c in rig.cams)
            if mk.point == "pot" or not fully:
                continue
            assert all(meas[c][mk.point].seen for c in rig.cams)
            t = rig.truth(mk.point)
            for c in rig.cams:
                errs[c].append(np.linalg.norm(meas[c][mk.point].p_world - t))
            f = fuse([meas[c][mk.point] for c in rig.cams])
            assert f.sigma < min(meas[c][mk.point].sigma for c in rig.cams)
            errs["fused"].append(np.linalg.norm(f.p_world - t))
    best = min(("overhead", "oblique"), key=lambda c: np.mean(errs[c]))
    assert len(errs["fused"]) >= 60
    assert np.mean(errs["fused"]) <= 1.05 * np.mean(errs[best])
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errs.items()}
    assert rms["fused"] <= 1.05 * rms[best]
    assert np.max(errs["fused"]) <= EE_MAX_MM * 1e-3


@pytest.mark.render
def test_vision_only_joint_angles_within_bound(rig: Rig) -> None:
    """|dq1| <= 2 e / l1 and |dq2| <= 2 e / l1 + 2 e / l2 for point errors e <= 1 mm."""
    rig.pose(_task_pose(rig))
    _, _, meas = rig.measure("overhead")
    for arm in ("left", "right"):
        frame = rig.layout.arm_frame(arm)
        q = joint_angles_from_points(frame, *(meas[f"{arm}/{n}"].p_world
                                              for n in ("base", "elbow", "ee")))
        q_true = np.array(rig.plant.joint_state(arm)[:2])
        p = rig.plant.arms[arm].params
        e = 1e-3
        assert abs(q[0] - q_true[0]) <= 2 * e / p.l1
        assert abs(q[1] - q_true[1]) <= 2 * e / p.l1 + 2 * e / p.l2


@pytest.mark.render
def test_blob_detector_finds_every_blob(rig: Rig) -> None:
    rig.pose(_task_pose(rig))
    with CameraRenderer(rig.m, "overhead", RenderSettings(geom_groups=(0, 1, BLOB_GROUP))) as r:
        img = r.render(rig.d)
    det = BlobDetector({p: b.hue for p, b in rig.layout.blobs.items()})
    meas = measure_blobs(rig.layout, rig.cams["overhead"], det.detect(img), 0.0)
    assert set(meas) == set(rig.layout.by_point)
    for p, m in meas.items():
        assert m.seen and m.method == "blob", p
        assert np.linalg.norm(m.p_world - rig.truth(p)) < 1e-3, p


# --------------------------------------------------------------------------- no GL needed
def test_duplicate_marker_id_rejected() -> None:
    spec = mujoco.MjSpec.from_file(str(SCENE_DIR / "pot_carry.xml"))
    spec.numeric("aruco/pot").data = [0.0, 0.05, 1.0]  # id of left/base
    model = spec.compile()
    with pytest.raises(SceneError, match="marker id 0 is used twice.*left/base.*pot"):
        MarkerLayout(model, mujoco.MjData(model))


def test_small_marker_warns_with_computed_size(caplog: pytest.LogCaptureFixture) -> None:
    model = mujoco.MjModel.from_xml_path(str(SCENE_DIR / "pot_carry.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    layout = MarkerLayout(model, data)
    cam = CameraModel.from_mujoco(model, data, "overhead", 320, 240)
    with caplog.at_level(logging.WARNING):
        small = layout.check_pixel_size(cam, data)
    assert "left/ee" in small and 14 < small["left/ee"] < 18  # 0.07 m at 4.4 mm/px ~ 16 px
    assert "px wide in camera 'overhead' at 320x240" in caplog.text
    assert not layout.check_pixel_size(CameraModel.from_mujoco(model, data, "overhead", 640,
                                                               480), data)


def test_marker_textures_reproducible() -> None:
    ids = sorted({i for s in SCENES.values() for i in s.marker_ids().values()})
    for i in ids:
        committed = cv2.imread(str(SCENE_DIR / "textures" / texture_name(i)), cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(committed, aruco_texture(i))


@pytest.mark.render
@pytest.mark.slow
def test_vision_check_cli_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from visionsync.cli import main

    rc = main(["vision-check", "--scene", "pot_carry", "--camera", "overhead", "--poses", "4",
               "--no-blobs", "--out", str(tmp_path), "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    for p in ("left/ee", "right/ee", "left/elbow", "left/base", "pot"):
        entry = report["points"][p]
        for k in ("detection_rate", "error_mm_mean", "error_mm_p95", "error_mm_max"):
            assert k in entry
    assert report["points"]["left/ee"]["error_mm_max"] <= EE_MAX_MM
    for k in ("render_ms", "detect_ms", "bare_render_ms"):
        assert report[k] > 0
    assert (tmp_path / "report.json").is_file() and (tmp_path / "error_vs_position.png").is_file()


def test_vision_check_bad_input_messages(capsys: pytest.CaptureFixture[str]) -> None:
    from visionsync.cli import main

    assert main(["vision-check", "--scene", "nope"]) == 2
    assert "available: " in capsys.readouterr().err
    assert main(["vision-check", "--resolution", "640by480"]) == 2
    assert "640x480" in capsys.readouterr().err


def test_the_diagonal_centre_is_the_homogeneous_cross_products_bit_for_bit() -> None:
    """The diagonals' intersection written out on floats gives np.cross's bits on 4000 quads
    (random ones and marker-like squares under noise), and the centre of a square under a
    perspective map is the map of its centre (to 1e-9 px)."""
    from visionsync.perception.detect import diagonal_centre

    def reference(c: np.ndarray) -> np.ndarray:
        p0, p1, p2, p3 = (np.append(v, 1.0) for v in c)
        x = np.cross(np.cross(p0, p2), np.cross(p1, p3))
        return np.asarray(x[:2] / x[2])

    rng = np.random.default_rng(11)
    square = np.array([[0.0, 0.0], [30.0, 1.0], [31.0, 29.0], [1.0, 30.0]])
    for k in range(4000):
        noisy = square + rng.uniform(0, 600, 2) + rng.normal(0, 3, (4, 2))
        c = rng.uniform(0, 640, (4, 2)) if k % 2 else noisy
        assert diagonal_centre(c).tobytes() == reference(c).tobytes()
    H = np.array([[1.1, 0.05, 30.0], [-0.02, 0.95, 12.0], [2e-4, -1e-4, 1.0]])
    unit = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    img = np.array([(H @ [x, y, 1.0])[:2] / (H @ [x, y, 1.0])[2] for x, y in unit])
    centre = H @ [0.5, 0.5, 1.0]
    assert np.allclose(diagonal_centre(img), centre[:2] / centre[2], atol=1e-9)
