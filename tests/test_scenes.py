"""System tests over every shipped scene, and the plant's naming contract.

* every scene compiles, steps 1 s with zero torque without MuJoCo warnings and stays finite;
* every arm's D(q), C(q, q̇) q̇ and g(q) of the planar model equal MuJoCo's joint-space inertia
  and bias force at random states (the model of ch. 3 *is* the simulated plant);
* the committed files equal a fresh build of :data:`visionsync.sim.scenes.SCENES`;
* the plant rejects unknown scenes, missing arms and incomplete files with :class:`SceneError`.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

from visionsync.dynamics import PlanarArm
from visionsync.errors import SceneError
from visionsync.sim.scene import Scene, available_scenes
from visionsync.sim.scenes import SCENE_DIR, SCENES, build_xml

SCENE_NAMES = available_scenes()


def _arm_prefixes(model: mujoco.MjModel) -> tuple[str, ...]:
    """Arms are the prefixes P that have a joint ``P/shoulder``."""
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    return tuple(n[: -len("/shoulder")] for n in names if n and n.endswith("/shoulder"))


def _plant(scene: str) -> Scene:
    model = mujoco.MjModel.from_xml_path(str(SCENE_DIR / f"{scene}.xml"))
    return Scene(scene, _arm_prefixes(model))


def test_scene_list_is_the_generator_list() -> None:
    assert SCENE_NAMES, "no scene files found"
    assert set(SCENE_NAMES) == set(SCENES)


@pytest.mark.parametrize("scene", SCENE_NAMES)
def test_scene_compiles_and_steps_one_second(scene: str) -> None:
    model = mujoco.MjModel.from_xml_path(str(SCENE_DIR / f"{scene}.xml"))
    data = mujoco.MjData(model)
    assert _arm_prefixes(model), "every scene has at least one arm"
    n = round(1.0 / model.opt.timestep)
    data.ctrl[:] = 0.0
    mujoco.mj_step(model, data, n)
    assert data.time == pytest.approx(1.0, abs=0.5 * model.opt.timestep)
    warnings = {mujoco.mjtWarning(i).name: data.warning[i].number for i in range(len(data.warning))}
    assert all(v == 0 for v in warnings.values()), warnings
    for name in ("qpos", "qvel", "qacc", "xpos", "efc_force"):
        assert np.all(np.isfinite(getattr(data, name))), name


@pytest.mark.parametrize("scene", SCENE_NAMES)
def test_arm_dynamics_equal_mujoco(scene: str) -> None:
    """D, C q̇ and g of every arm equal mj_fullM and qfrc_bias at random states, to 1e-9."""
    plant = _plant(scene)
    m, d = plant.model, plant.data
    rng = np.random.default_rng(100 + SCENE_NAMES.index(scene))
    M = np.zeros((m.nv, m.nv))
    qpos0 = m.qpos0.copy()
    for _ in range(25):
        d.qpos[:] = qpos0 + rng.uniform(-0.3, 0.3, m.nq)  # the pot's dofs (if any) move too
        d.qvel[:] = rng.uniform(-3.0, 3.0, m.nv)
        for P in plant.arms:
            plant.set_joint_state(P, rng.uniform(-math.pi, math.pi, 2), rng.uniform(-5.0, 5.0, 2))
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)  # MuJoCo 4 signature: (model, data, dst)
        for P, h in plant.arms.items():
            arm = PlanarArm(h.params, h.gravity_base)
            q1, q2, w1, w2 = plant.joint_state(P)
            q, qd = np.array([q1, q2]), np.array([w1, w2])
            dofs = list(h.dof)
            np.testing.assert_allclose(M[np.ix_(dofs, dofs)], arm.mass_matrix(q), rtol=0, atol=1e-9)
            # The arm is its own kinematic tree: no inertial coupling to any other dof.
            others = [k for k in range(m.nv) if k not in dofs]
            np.testing.assert_array_equal(M[np.ix_(dofs, others)], 0.0)
            bias = arm.coriolis(q, qd) @ qd + arm.gravity_torque(q)
            np.testing.assert_allclose(d.qfrc_bias[dofs], bias, rtol=0, atol=1e-9)
        # Gravity alone: MuJoCo's bias at zero velocity.
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        for P, h in plant.arms.items():
            arm = PlanarArm(h.params, h.gravity_base)
            q1, q2, _, _ = plant.joint_state(P)
            np.testing.assert_allclose(
                d.qfrc_bias[list(h.dof)], arm.gravity_torque([q1, q2]), rtol=0, atol=1e-9
            )


def test_vertical_scenes_have_in_plane_gravity_and_horizontal_none() -> None:
    for scene in SCENE_NAMES:
        plant = _plant(scene)
        for h in plant.arms.values():
            g = h.gravity_base
            if SCENES[scene].plane == "vertical":
                np.testing.assert_allclose(g, [0.0, -9.81], atol=1e-12)
            else:
                np.testing.assert_allclose(g, [0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("scene", SCENE_NAMES)
def test_committed_scene_equals_fresh_build(scene: str, tmp_path: Path) -> None:
    """The file in scenes/ is exactly what the generator writes (textures compared pixel-wise)."""
    text = build_xml(SCENES[scene], tmp_path)
    committed = (SCENE_DIR / f"{scene}.xml").read_text()
    assert text == committed, f"scenes/{scene}.xml is stale: run `visionsync scenes --build`"
    fresh = sorted((tmp_path / "textures").glob("*.png"))
    assert fresh, "the build wrote no marker texture"
    for png in fresh:
        shipped = SCENE_DIR / "textures" / png.name
        assert shipped.is_file(), f"texture {png.name} is not committed"
        a = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(shipped), cv2.IMREAD_UNCHANGED)
        assert a is not None and b is not None
        assert np.array_equal(a, b), png.name


@pytest.mark.parametrize("scene", SCENE_NAMES)
def test_plant_reads_the_scene_definition(scene: str) -> None:
    """Arm parameters and base poses read by Scene equal the generator's SceneDef."""
    sdef = SCENES[scene]
    plant = Scene(scene, tuple(a.prefix for a in sdef.arms))
    assert set(plant.arms) == {a.prefix for a in sdef.arms}
    assert set(_arm_prefixes(plant.model)) == set(plant.arms)
    for placement in sdef.arms:
        h = plant.arms[placement.prefix]
        for field in ("l1", "lc1", "m1", "I1", "l2", "lc2", "m2", "I2"):
            expected = getattr(placement.params, field)
            assert getattr(h.params, field) == pytest.approx(expected, rel=1e-12), field
        np.testing.assert_allclose(h.base_in_task[:2], placement.base, rtol=0, atol=1e-12)
        assert h.base_in_task[2] == pytest.approx(placement.heading, abs=1e-12)
    assert plant.coupled == (sdef.pot == "coupled")
    assert plant.has_pot == (sdef.pot != "none")


# ------------------------------------------------------------------ errors
def test_unknown_scene_lists_available() -> None:
    listed = ", ".join(SCENE_NAMES)
    with pytest.raises(SceneError, match=rf"unknown scene 'no_such_scene'; available: {listed}$"):
        Scene("no_such_scene", ("arm",))


def test_missing_scene_file() -> None:
    with pytest.raises(SceneError, match=r"scene file '.*nowhere\.xml' does not exist"):
        Scene("/nonexistent/nowhere.xml", ("arm",))


def test_missing_arm_prefix_lists_available_joints() -> None:
    expected = r"scene has no joint named 'left/shoulder'; available joints: arm/shoulder, arm/elbow$"
    with pytest.raises(SceneError, match=expected):
        Scene("single_arm", ("left",))


# A minimal hand-written scene following the naming contract of visionsync.sim.scenes.
_MJCF = """
<mujoco model="hand_made">
  <option timestep="0.001"/>
  <worldbody>
    <site name="task"/>
    <body name="a/base" pos="0.1 0.2 0">
      <site name="a/base"/>
      <body name="a/link1">
        <joint name="a/shoulder" type="hinge" axis="0 0 1"/>
        <inertial pos="0.3 0 0" mass="1.5" diaginertia="0.02 0.02 0.02"/>
        <geom type="capsule" fromto="0 0 0 0.6 0 0" size="0.02" mass="0"/>
        <body name="a/link2" pos="0.6 0 0">
          <joint name="a/elbow" type="hinge" axis="0 0 1"/>
          <inertial pos="0.2 0 0" mass="0.7" diaginertia="0.01 0.01 0.01"/>
          <site name="a/elbow"/>
          <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02" mass="0"/>
          <site name="a/ee" pos="0.5 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="a/shoulder" joint="a/shoulder"/>
    <motor name="a/elbow" joint="a/elbow"/>
  </actuator>
</mujoco>
"""


def test_hand_made_scene_follows_contract(tmp_path: Path) -> None:
    path = tmp_path / "hand_made.xml"
    path.write_text(_MJCF)
    plant = Scene(path, ("a",))
    p = plant.arms["a"].params
    assert (p.l1, p.lc1, p.m1, p.I1, p.l2, p.lc2, p.m2, p.I2) == pytest.approx(
        (0.6, 0.3, 1.5, 0.02, 0.5, 0.2, 0.7, 0.01), rel=1e-12
    )
    np.testing.assert_allclose(plant.arms["a"].base_in_task, (0.1, 0.2, 0.0), atol=1e-12)


@pytest.mark.parametrize(
    ("remove", "kind", "name", "available"),
    [
        ('          <site name="a/ee" pos="0.5 0 0"/>\n', "site", "a/ee", "task, a/base, a/elbow"),
        ('    <motor name="a/elbow" joint="a/elbow"/>\n', "actuator", "a/elbow", "a/shoulder"),
    ],
)
def test_scene_lacking_required_element(
    tmp_path: Path, remove: str, kind: str, name: str, available: str
) -> None:
    assert remove in _MJCF
    path = tmp_path / "incomplete.xml"
    path.write_text(_MJCF.replace(remove, ""))
    expected = rf"scene has no {kind} named '{name}'; available {kind}s: {available}$"
    with pytest.raises(SceneError, match=expected):
        Scene(path, ("a",))


def test_scene_without_task_site_uses_world_origin_and_first_base_axes(tmp_path: Path) -> None:
    # A vertical-plane arm (base rotated +90 deg about world x) and no task site: the task frame
    # is the world origin with the base's axes, so the arm still moves in the task plane.
    text = _MJCF.replace('    <site name="task"/>\n', "").replace(
        '<body name="a/base" pos="0.1 0.2 0">',
        '<body name="a/base" pos="0.1 0 0.2" quat="0.7071068 0.7071068 0 0">',
    )
    path = tmp_path / "no_task.xml"
    path.write_text(text)
    plant = Scene(path, ("a",))
    np.testing.assert_allclose(plant.arms["a"].base_in_task, (0.1, 0.2, 0.0), atol=1e-7)
    np.testing.assert_allclose(plant.arms["a"].gravity_base, (0.0, -9.81), atol=1e-6)


def test_scene_that_does_not_compile(tmp_path: Path) -> None:
    path = tmp_path / "broken.xml"
    path.write_text(_MJCF.replace('axis="0 0 1"/>', 'axis="0 0 1" bogus="1"/>', 1))
    with pytest.raises(SceneError, match=r"scene '.*broken\.xml' does not compile"):
        Scene(path, ("a",))


def test_scene_with_off_axis_centre_of_mass(tmp_path: Path) -> None:
    path = tmp_path / "off_axis.xml"
    path.write_text(_MJCF.replace('<inertial pos="0.3 0 0"', '<inertial pos="0.3 0.01 0"'))
    with pytest.raises(SceneError, match=r"arm 'a': centre of mass of link1 must lie on the link x axis"):
        Scene(path, ("a",))


def test_task_frame_round_trip_and_named_torques() -> None:
    plant = Scene("pot_carry_vertical", ("left", "right"))
    rng = np.random.default_rng(5)
    p_task = rng.uniform(-1, 1, (10, 2))
    p_world = plant.task_to_world(p_task)
    # the vertical task plane is the world x-z plane through the origin
    np.testing.assert_allclose(p_world[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(plant.world_to_task(p_world), p_task, atol=1e-12)
    plant.set_torque("right", 1.5, -2.5)
    h = plant.arms["right"]
    assert (plant.data.ctrl[h.actuators[0]], plant.data.ctrl[h.actuators[1]]) == (1.5, -2.5)
    assert not plant.data.ctrl[list(plant.arms["left"].actuators)].any()
