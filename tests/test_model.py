"""Body -> MJCF (SPEC §1.1-1.9), checked on the compiled MuJoCo model."""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest

from mjxevo import model
from mjxevo.body import modules as cat
from mjxevo.body.modules import ModuleType as T
from mjxevo.body.tree import Body, build_body
from mjxevo.config import Physics, semantics

REFERENCE = semantics("reference")
CLEAN = semantics("clean")


def golden_body() -> Body:
    """SPEC §1.9: core; FRONT = hinge(0) carrying a brick(0); LEFT = hinge(π/2); BACK = brick(0) whose
    FRONT = hinge(0)."""
    return build_body(
        [
            (T.CORE, -1, -1, 0),
            (T.HINGE, 0, 0, 0),  # 1: front hinge
            (T.BRICK, 1, 0, 0),  # 2: its brick
            (T.HINGE, 0, 3, 1),  # 3: left hinge, rotation π/2
            (T.BRICK, 0, 2, 0),  # 4: back brick
            (T.HINGE, 4, 0, 0),  # 5: back brick's front hinge
        ]
    )


def compile_model(body: Body, sem=REFERENCE, physics: Physics | None = None) -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_string(model.mjcf(body, sem, physics or Physics()))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


@pytest.fixture(scope="module")
def golden() -> tuple[mujoco.MjModel, mujoco.MjData]:
    return compile_model(golden_body())


# --- plain data ------------------------------------------------------------------------------------
def test_golden_module_frames() -> None:
    f = model.module_frames(golden_body())
    np.testing.assert_allclose(f[1].attachment, [0.0445, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f[2].attachment, [0.0445 + 0.083675, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f[3].attachment, [0, 0.0445, 0], atol=1e-12)
    np.testing.assert_allclose(f[4].attachment, [-0.0445, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f[5].attachment, [-0.0445 - 2 * 0.031443125, 0, 0], atol=1e-12)
    # left hinge: Rz(π/2)·Rx(π/2): local x -> +y, local y (joint axis) -> +z
    np.testing.assert_array_equal(f[3].orientation @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_array_equal(f[3].orientation @ [0, 1, 0], [0, 0, 1])
    np.testing.assert_array_equal(f[5].orientation, model.rot_z(2))


def test_golden_rigid_bodies() -> None:
    body = golden_body()
    rbs = model.rigid_bodies(body)
    assert [rb.hinge for rb in rbs] == [-1, *body.dof_modules] == [-1, 1, 5, 3]
    assert [rb.parent for rb in rbs] == [-1, 0, 0, 0]
    assert sorted(b.name for b in rbs[0].boxes) == ["m0_core", "m1_frame", "m3_frame", "m4_brick", "m5_frame"]
    assert [b.name for b in rbs[1].boxes] == ["m1_servo1", "m1_servo2", "m2_brick"]
    assert [b.name for b in rbs[2].boxes] == ["m5_servo1", "m5_servo2"]
    np.testing.assert_allclose(rbs[1].joint_position, [0.079025, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rbs[2].joint_position, [-0.141911, 0, 0], atol=1e-6)
    np.testing.assert_array_equal(rbs[3].joint_axis, [0, 0, 1])
    assert sum(len(rb.boxes) for rb in rbs) == 1 + 2 + 3 * 3


def test_nested_hinges_partition() -> None:
    # core -> hinge A -> brick -> (front) hinge B -> hinge C: B's frame rides on A's body, C's on B's.
    body = build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.BRICK, 1, 0, 0), (T.HINGE, 2, 0, 1), (T.HINGE, 3, 0, 0)])
    rbs = model.rigid_bodies(body)
    assert [rb.parent for rb in rbs] == [-1, 0, 1, 2]
    assert [b.name for b in rbs[1].boxes] == ["m1_servo1", "m1_servo2", "m2_brick", "m3_frame"]
    assert [b.name for b in rbs[2].boxes] == ["m3_servo1", "m3_servo2", "m4_frame"]
    m, _ = compile_model(body)
    np.testing.assert_allclose(m.body_mass[2:], [0.078 + 0.03 + 0.011, 0.078 + 0.011, 0.078])
    np.testing.assert_array_equal(m.body_parentid, [0, 0, 1, 2, 3])


def test_golden_aabb_and_spawn() -> None:
    lo, hi = model.aabb(golden_body())
    np.testing.assert_allclose(hi - lo, [0.382123, 0.172675, 0.0603], atol=1e-6)
    assert model.spawn_height(golden_body()) == pytest.approx(0.03015, abs=1e-12)
    assert model.spawn_height(build_body([(T.CORE, -1, -1, 0)])) == pytest.approx(0.03015, abs=1e-12)


def test_rotated_boxes_inertia_is_correct() -> None:
    """Row 17: box inertias rotated correctly. Box centres on the joint's x axis make the diagonal-only
    parallel-axis term exact, so MuJoCo's own inference from the geoms must agree."""
    body = build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.HINGE, 1, 0, 1), (T.BRICK, 2, 0, 1)])
    rb = model.rigid_bodies(body)[1]  # servo1 + servo2 + the rotated hinge's frame (rotation π/2)
    ours = model.inertial(rb)
    xml = model.mjcf(body, REFERENCE, Physics())
    xml = re.sub(r"<inertial[^>]*/>", "", xml)
    masses = {b.name: b.mass for b in model.all_boxes(body)}
    xml = re.sub(r'<geom name="(m\d+_\w+)"', lambda g: f'{g.group(0)} mass="{masses[g.group(1)]!r}"', xml)
    m = mujoco.MjModel.from_xml_string(xml)
    bid = m.body("servo0").id
    assert m.body_mass[bid] == pytest.approx(ours.mass, rel=1e-12)
    np.testing.assert_allclose(m.body_ipos[bid], ours.com, atol=1e-12)
    np.testing.assert_allclose(np.sort(m.body_inertia[bid]), np.sort(np.diag(ours.inertia)), rtol=1e-9)
    # the frame box (0.018 x 0.053 x 0.0166) rolled by π/2 swaps its y and z extents
    frame = next(b for b in rb.boxes if b.part == "frame")
    r = rb.joint_orientation.T @ frame.rotation
    np.testing.assert_allclose(np.diag(r @ model.box_inertia(frame.size, 1.0) @ r.T),
                               np.diag(model.box_inertia(frame.size[[0, 2, 1]], 1.0)), rtol=1e-12)


def test_parallel_axis_term_is_diagonal_only() -> None:
    # A brick on the servo carrying a hinge on its left slot puts a box off the joint's x axis.
    body = build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.BRICK, 1, 0, 0), (T.HINGE, 2, 2, 0)])
    inn = model.inertial(model.rigid_bodies(body)[1])
    assert inn.com[1] != 0
    assert np.all(inn.inertia[~np.eye(3, dtype=bool)] == 0)


# --- compiled golden model -------------------------------------------------------------------------
def test_golden_masses_and_poses(golden) -> None:
    m, _ = golden
    names = [m.body(i).name for i in range(m.nbody)]
    assert names == ["world", "origin", "servo0", "servo1", "servo2"]
    np.testing.assert_allclose(m.body_mass[1:], [0.763581, 0.108, 0.078, 0.078], atol=1e-6)
    assert m.body_mass.sum() == pytest.approx(1.027581, abs=1e-6)
    np.testing.assert_allclose(m.body_pos[1], [0, 0, 0.03015], atol=1e-12)
    np.testing.assert_allclose(m.body_pos[2], [0.079025, 0, 0], atol=1e-12)
    np.testing.assert_allclose(m.body_pos[3], [-0.141911, 0, 0], atol=1e-6)
    np.testing.assert_allclose(m.body_pos[4], [0, 0.079025, 0], atol=1e-12)
    np.testing.assert_allclose(m.body_ipos[1], [-0.02502, 0.001109, 0], atol=1e-6)
    np.testing.assert_allclose(m.body_ipos[2], [0.04097, 0, 0], atol=1e-5)
    np.testing.assert_allclose(m.body_ipos[3], [0.0257308, 0, 0], atol=1e-7)
    np.testing.assert_array_equal(m.body_quat[1], [0, 0, 0, 1])
    np.testing.assert_array_equal(m.qpos0[:7], [0, 0, 0.03015, 0, 0, 0, 1])


def test_golden_inertias(golden) -> None:
    m, _ = golden
    np.testing.assert_allclose(np.sort(m.body_inertia[2])[::-1], [1.32293e-4, 1.20759e-4, 4.29439e-5], rtol=2e-5)
    for b in (3, 4):
        np.testing.assert_allclose(np.sort(m.body_inertia[b])[::-1], [4.73054e-5, 3.65684e-5, 2.39670e-5], rtol=2e-5)


def test_golden_root_density_masses() -> None:
    # Reference root: geometry at density 1000 (SPEC §1.3).
    core = build_body([(T.CORE, -1, -1, 0)])
    brick = build_body([(T.CORE, -1, -1, 0), (T.BRICK, 0, 0, 0)])
    frame = build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0)])
    mc = compile_model(core)[0].body_mass[1]
    assert mc == pytest.approx(0.477636, abs=1e-6)
    assert compile_model(brick)[0].body_mass[1] - mc == pytest.approx(0.238467, abs=1e-6)
    assert compile_model(frame)[0].body_mass[1] - mc == pytest.approx(0.015826, abs=1e-6)


def test_golden_joints(golden) -> None:
    m, d = golden
    assert [m.joint(j).name for j in range(m.njnt)] == ["root", "hinge0", "hinge1", "hinge2"]
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    np.testing.assert_array_equal(m.jnt_bodyid[1:], [2, 3, 4])  # joint order = DoF order
    np.testing.assert_allclose(
        d.xanchor[1:], [[-0.07902, 0, 0.03015], [0.14191, 0, 0.03015], [0, -0.07902, 0.03015]], atol=1e-5
    )
    np.testing.assert_allclose(d.xaxis[1:], [[0, -1, 0], [0, 1, 0], [0, 0, 1]], atol=1e-12)
    assert np.all(m.jnt_limited[1:] == 1)
    np.testing.assert_allclose(m.jnt_range[1:], [[-1.047197551, 1.047197551]] * 3)
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0) and np.all(m.dof_frictionloss == 0)
    assert np.all(m.jnt_actfrclimited == 0)  # reference: no force limit


def test_golden_actuators(golden) -> None:
    m, _ = golden
    assert m.nu == 6
    np.testing.assert_array_equal(m.actuator_trnid[:, 0], [1, 1, 2, 2, 3, 3])
    np.testing.assert_array_equal(m.actuator_gainprm[0::2, 0], [1.0] * 3)
    np.testing.assert_array_equal(m.actuator_biasprm[0::2, :3], [[0, -1.0, 0]] * 3)
    np.testing.assert_array_equal(m.actuator_gainprm[1::2, 0], [0.05] * 3)
    np.testing.assert_array_equal(m.actuator_biasprm[1::2, :3], [[0, 0, -0.05]] * 3)
    assert np.all(m.actuator_ctrllimited == 0) and np.all(m.actuator_forcelimited == 0)


def test_ctrl_layout(golden) -> None:
    m, _ = golden
    d = mujoco.MjData(m)
    d.qpos[7:10] = [0.1, -0.2, 0.3]
    d.qvel[6:9] = [1.0, 2.0, -3.0]
    targets = np.array([0.5, -0.25, 0.75])
    d.ctrl[0::2] = targets
    d.ctrl[1::2] = 0.0
    mujoco.mj_forward(m, d)
    # net torque = 1.0·(target − q) − 0.05·q̇ (SPEC §1.4)
    np.testing.assert_allclose(d.qfrc_actuator[6:9], (targets - d.qpos[7:10]) - 0.05 * d.qvel[6:9], atol=1e-12)


def test_geoms_and_world(golden) -> None:
    m, _ = golden
    floor = m.geom("floor").id
    assert m.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE
    np.testing.assert_allclose(m.geom_size[floor], [10, 10, 1])
    np.testing.assert_allclose(m.geom_friction[floor], [1, 0.005, 0.0001])
    robot = np.arange(m.ngeom) != floor
    assert m.ngeom == 1 + 12  # no target cylinders
    assert np.all(m.geom_type[robot] == mujoco.mjtGeom.mjGEOM_BOX)
    np.testing.assert_allclose(m.geom_friction[robot], [[0.7, 0.1, 0.1]] * 12)
    assert np.all(m.geom_contype == 1) and np.all(m.geom_conaffinity == 1) and np.all(m.geom_condim == 3)
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -9.81])
    assert m.opt.timestep == 0.0005
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert (m.opt.iterations, m.opt.ls_iterations, m.opt.tolerance) == (100, 50, 1e-8)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL


def test_physics_options_are_written() -> None:
    p = Physics(integrator="implicitfast", timestep=0.005, solver="CG", iterations=4, ls_iterations=6,
                tolerance=1e-6, cone="elliptic")
    m, _ = compile_model(golden_body(), physics=p)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_CG
    assert (m.opt.timestep, m.opt.iterations, m.opt.ls_iterations, m.opt.tolerance) == (0.005, 4, 6, 1e-6)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


# --- clean profile ---------------------------------------------------------------------------------
def test_clean_profile_root_mass_force_limit_and_yaw() -> None:
    m, d = compile_model(golden_body(), CLEAN)
    assert m.body_mass[1] == pytest.approx(0.25 + 0.03 + 3 * 0.011, rel=1e-12)
    np.testing.assert_allclose(m.body_mass[2:], [0.108, 0.078, 0.078])
    assert np.all(m.jnt_actfrclimited[1:] == 1)
    np.testing.assert_allclose(m.jnt_actfrcrange[1:], [[-0.948013269, 0.948013269]] * 3)
    np.testing.assert_array_equal(m.body_quat[1], [1, 0, 0, 0])  # initial yaw 0
    np.testing.assert_allclose(d.xanchor[1:], [[0.079025, 0, 0.03015], [-0.141911, 0, 0.03015], [0, 0.079025, 0.03015]], atol=1e-6)
    # the clamp acts on the joint's total actuator force
    d.ctrl[0] = 1.0
    d.qpos[7] = -1.0
    mujoco.mj_forward(m, d)
    assert d.qfrc_actuator[6] == pytest.approx(0.948013269)


def test_yaw_quaternion() -> None:
    np.testing.assert_array_equal(model.yaw_quat(180), [0, 0, 0, 1])
    np.testing.assert_array_equal(model.yaw_quat(0), [1, 0, 0, 0])
    np.testing.assert_allclose(model.yaw_quat(60), [np.cos(np.pi / 6), 0, 0, np.sin(np.pi / 6)])


# --- self-collision --------------------------------------------------------------------------------
def _robot_contacts(m: mujoco.MjModel, d: mujoco.MjData) -> int:
    floor = m.geom("floor").id
    return sum(1 for c in d.contact[: d.ncon] if floor not in (c.geom1, c.geom2))


@pytest.mark.parametrize("self_collision", [True, False])
def test_self_collision_switch(self_collision: bool) -> None:
    # core -> hinge -> hinge -> brick, folded back under itself: the last body hits the core
    # (grandparent, so MuJoCo's parent-child filter does not apply).
    body = build_body([(T.CORE, -1, -1, 0), (T.HINGE, 0, 0, 0), (T.HINGE, 1, 0, 0), (T.BRICK, 2, 0, 0)])
    m, d = compile_model(body, physics=Physics(self_collision=self_collision))
    assert _robot_contacts(m, d) == 0
    floor_contacts = d.ncon
    assert floor_contacts > 0  # the robot rests on the floor either way
    d.qpos[7:9] = [-2.0, -2.0]
    mujoco.mj_forward(m, d)
    if self_collision:
        assert _robot_contacts(m, d) > 0
    else:
        assert _robot_contacts(m, d) == 0
        robot = np.arange(m.ngeom) != m.geom("floor").id
        assert np.all(m.geom_contype[robot] == model.ROBOT_CONTYPE_NO_SELF)
        assert np.all(m.geom_conaffinity[robot] == model.ROBOT_CONAFFINITY_NO_SELF)


def test_flat_robot_touches_floor_exactly() -> None:
    m, d = compile_model(golden_body())
    # lowest box corners lie on z = 0: contacts at zero penetration
    dists = [c.dist for c in d.contact[: d.ncon]]
    assert dists and max(abs(x) for x in dists) < 1e-12


def test_hinge_constants_match_catalogue() -> None:
    assert cat.HINGE_JOINT_OFFSET == pytest.approx(0.034525)
    assert cat.HINGE_SERVO_OFFSET + cat.HINGE_CHILD_OFFSET == pytest.approx(0.083675)
