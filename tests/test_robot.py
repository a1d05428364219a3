"""Robot description: Pinocchio vs MuJoCo on random states, conversions, bad input."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hybrid_hac.errors import ConfigError, InputError, RobotModelError
from hybrid_hac.robot import (
    LEG_NAMES,
    available_robots,
    load_robot,
    quat_to_rotmat_wxyz,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
)
from hybrid_hac.robot_params import RobotParams

ROBOT_NAMES = ["go1", "a1"]
N_STATES = 50


def _random_mj_state(robot, layout, rng):
    qpos = np.zeros(19)
    qpos[0:3] = rng.uniform(-1, 1, 3) + [0, 0, 0.5]
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    qpos[layout.qpos_joints] = rng.uniform(lo, hi)
    qvel = rng.normal(scale=2.0, size=18)
    return qpos, qvel


def _velocity_map(robot, layout, qpos):
    """T with qvel_mujoco = T v_pinocchio."""
    R = quat_to_rotmat_wxyz(qpos[3:7])
    T = np.zeros((18, 18))
    T[0:3, 0:3] = R
    T[3:6, 3:6] = np.eye(3)
    T[layout.qvel_joints, robot.pin_joint_v_index] = 1.0
    return T


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot(request):
    return load_robot(request.param)


def test_joint_order_canonical(robot):
    assert robot.joint_names[:3] == ("FR_hip_joint", "FR_thigh_joint", "FR_calf_joint")
    assert [n.split("_")[0] for n in robot.joint_names[::3]] == list(LEG_NAMES)
    # Pinocchio orders legs FL, FR, RL, RR: canonical legs 1, 0, 3, 2.
    assert robot.pin_leg_order.tolist() == [1, 0, 3, 2]
    x = np.arange(12.0)
    assert np.array_equal(robot.pin_to_canonical_joints(robot.canonical_to_pin_joints(x)), x)
    pm = robot.pin_model
    for i, name in enumerate(robot.joint_names):
        assert pm.joints[pm.getJointId(name)].idx_v == robot.pin_joint_v_index[i]


def test_pinocchio_vs_mujoco_dynamics(robot):
    """Mass, M, C v + g, foot positions and Jacobians agree on random states."""
    _check_pinocchio_vs_mujoco(robot)


OTHER_GO1 = RobotParams(
    trunk_mass_offset=-0.36,
    trunk_com_offset=(0.01, -0.005, 0.008),
    payload_mass=1.2,
    payload_position=(0.12, 0.03, 0.06),
    joint_damping=tuple(np.linspace(1.0, 2.0, 12)),
    joint_friction=tuple(np.linspace(0.1, 0.4, 12)),
    armature=tuple(np.linspace(0.005, 0.015, 12)),
    motor_strength=0.9,
    imu_position=(-0.02, -0.05, 0.01),
    foot_radius=0.025,
)
"""A Go1 other than the URDF's in every parameter RobotParams holds."""


def test_robot_params_reach_both_engines_alike():
    """With every parameter changed, the two engines still agree (mass, M with the
    armature, bias, feet), and each parameter is where it belongs: the trunk's mass and
    centre of mass worked by hand (payload: the combined point), the damping,
    friction and armature in both models, the IMU and the feet's radius."""
    p = OTHER_GO1
    robot = load_robot("go1", p)
    nominal = load_robot("go1")
    _check_pinocchio_vs_mujoco(robot)
    assert robot.total_mass == pytest.approx(nominal.total_mass - 0.36 + 1.2, abs=1e-9)
    pm, pm0 = robot.pin_model, nominal.pin_model
    trunk = pm.getJointId("root_joint") if pm.existJointName("root_joint") else 1
    i0, i1 = pm0.inertias[trunk], pm.inertias[trunk]
    # Pinocchio's trunk body is the URDF's trunk link and the links fixed to it: move
    # the trunk link's own mass (m_t at c_t in the URDF) and add the payload.
    import xml.etree.ElementTree as ET

    links = {k.get("name"): k for k in ET.fromstring(nominal.urdf_xml).findall("link")}
    m_t = float(links["trunk"].find("inertial/mass").get("value"))
    c_t = np.array([float(v) for v in links["trunk"].find("inertial/origin").get("xyz").split()])
    m_imu = float(links["imu_link"].find("inertial/mass").get("value"))  # moves with the IMU
    moment = (
        i0.mass * i0.lever
        - m_t * c_t
        + (m_t - 0.36) * (c_t + np.array(p.trunk_com_offset))
        + 1.2 * np.array(p.payload_position)
        + m_imu * (np.array(p.imu_position) - nominal.imu_position)
    )
    assert i1.mass == pytest.approx(i0.mass - 0.36 + 1.2, abs=1e-9)
    np.testing.assert_allclose(i1.lever, moment / i1.mass, atol=1e-9)
    np.testing.assert_allclose(robot.joint_damping, p.joint_damping)
    np.testing.assert_allclose(robot.joint_friction, p.joint_friction)
    np.testing.assert_allclose(np.asarray(pm.armature)[robot.pin_joint_v_index], p.armature)
    m = robot.mujoco_model()
    dofs = robot.mujoco_layout.qvel_joints
    np.testing.assert_allclose(m.dof_damping[dofs], p.joint_damping)
    np.testing.assert_allclose(m.dof_frictionloss[dofs], p.joint_friction)
    np.testing.assert_allclose(m.dof_armature[dofs], p.armature)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], 0.9 * robot.kp)
    np.testing.assert_allclose(robot.imu_position, p.imu_position)
    feet = [m.geom(f"{f}_sphere").id for f in robot.foot_names]
    np.testing.assert_allclose(m.geom_size[feet, 0], 0.025)
    assert load_robot("go1", RobotParams()) is not robot
    assert load_robot("go1", RobotParams()).urdf_xml == nominal.urdf_xml


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"joint_damping": [1.0] * 11}, "joint_damping"),
        ({"armature": [-0.01] * 12}, "armature"),
        ({"motor_strength": 0.0}, "motor_strength"),
        ({"imu_position": (0, float("nan"), 0)}, "imu_position"),
        ({"foot_radius": -1.0}, "foot_radius"),
    ],
)
def test_robot_params_errors_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=f"RobotParams.{field}"):
        RobotParams(**kwargs)
    with pytest.raises(ConfigError, match="trunk_mass_offset"):
        load_robot("go1", RobotParams(trunk_mass_offset=-100.0))
    assert RobotParams.from_dict(OTHER_GO1.to_dict()) == OTHER_GO1
    with pytest.raises(ConfigError, match="unknown fields"):
        RobotParams.from_dict({"dampin": 1})


def _check_pinocchio_vs_mujoco(robot):
    m = robot.mujoco_model(floor="none")
    d = mujoco.MjData(m)
    layout = robot.mujoco_layout
    pm = robot.pin_model
    pd = pm.createData()
    assert abs(sum(m.body_mass) - robot.total_mass) < 1e-9
    assert abs(pin.computeTotalMass(pm) - robot.total_mass) < 1e-12
    rng = np.random.default_rng(0)
    foot_sites = [m.site(f"{leg}_foot").id for leg in LEG_NAMES]
    foot_frames = [pm.getFrameId(f) for f in robot.foot_names]
    for _ in range(N_STATES):
        qpos, qvel = _random_mj_state(robot, layout, rng)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(m, d)
        q, v = robot.mujoco_to_pin_state(qpos, qvel)
        T = _velocity_map(robot, layout, qpos)
        M_mj = np.zeros((18, 18))
        mujoco.mj_fullM(m, d, M_mj)
        M_pin = pin.crba(pm, pd, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        M_expect = T.T @ M_mj @ T
        np.testing.assert_allclose(M_pin, M_expect, rtol=1e-6, atol=1e-6 * np.abs(M_expect).max())
        # Bias: b_pin = T^T (b_mj + M_mj Tdot v), Tdot v = [R (w x v_lin_local), 0, 0].
        R = T[0:3, 0:3]
        Tdot_v = np.zeros(18)
        Tdot_v[0:3] = R @ np.cross(v[3:6], v[0:3])
        b_expect = T.T @ (d.qfrc_bias + M_mj @ Tdot_v)
        b_pin = pin.nonLinearEffects(pm, pd, q, v)
        np.testing.assert_allclose(b_pin, b_expect, rtol=1e-6, atol=1e-6 * np.abs(b_expect).max())
        pin.computeJointJacobians(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        for site, frame in zip(foot_sites, foot_frames):
            np.testing.assert_allclose(pd.oMf[frame].translation, d.site_xpos[site], atol=1e-9)
            jacp = np.zeros((3, 18))
            mujoco.mj_jacSite(m, d, jacp, None, site)
            J_pin = pin.getFrameJacobian(pm, pd, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
            np.testing.assert_allclose(J_pin, jacp @ T, rtol=1e-6, atol=1e-9)


def test_state_conversion_round_trip(robot):
    rng = np.random.default_rng(1)
    layout = robot.mujoco_layout
    for _ in range(20):
        qpos, qvel = _random_mj_state(robot, layout, rng)
        q, v = robot.mujoco_to_pin_state(qpos, qvel)
        # Pinocchio quaternion is (x, y, z, w); the linear velocity is in the trunk frame.
        np.testing.assert_allclose(q[3:7], quat_wxyz_to_xyzw(qpos[3:7]))
        R = quat_to_rotmat_wxyz(qpos[3:7])
        np.testing.assert_allclose(R @ v[0:3], qvel[0:3], atol=1e-12)
        qpos2, qvel2 = robot.pin_to_mujoco_state(q, v)
        np.testing.assert_allclose(qpos2, qpos, atol=1e-12)
        np.testing.assert_allclose(qvel2, qvel, atol=1e-12)
    qq = rng.normal(size=(5, 4))
    np.testing.assert_allclose(quat_xyzw_to_wxyz(quat_wxyz_to_xyzw(qq)), qq)


def test_quaternion_matches_pinocchio():
    rng = np.random.default_rng(2)
    for _ in range(10):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        R_pin = pin.Quaternion(*quat_wxyz_to_xyzw(quat)[[3, 0, 1, 2]]).toRotationMatrix()
        np.testing.assert_allclose(quat_to_rotmat_wxyz(quat), R_pin, atol=1e-12)


def test_standing_simulation_stays_up(robot):
    """1 s under the PD actuators with small action noise: trunk above 0.2 m, no warning."""
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    rng = np.random.default_rng(3)
    for _ in range(int(1.0 / m.opt.timestep)):
        d.ctrl[:] = robot.default_joint_pos + rng.normal(scale=0.05, size=12)
        mujoco.mj_step(m, d)
        assert d.qpos[2] > 0.2
    assert all(w.number == 0 for w in d.warning)
    touch = d.sensordata[robot.mujoco_layout.sensors["foot_touch"]]
    # All four feet carry the weight: the normal forces add up to m g (within 10 %).
    assert abs(touch.sum() - robot.total_mass * 9.81) < 0.1 * robot.total_mass * 9.81


def test_pd_actuator_law(robot):
    """Actuator torque is kp (q* - q) - kd dq, clipped at the URDF effort."""
    m = robot.mujoco_model(floor="none")
    d = mujoco.MjData(m)
    layout = robot.mujoco_layout
    d.qpos[:] = robot.default_mujoco_qpos()
    d.qvel[layout.qvel_joints] = np.linspace(-1, 1, 12)
    target = robot.default_joint_pos + np.linspace(-0.3, 0.3, 12)
    target[0] += 5.0  # saturates
    d.ctrl[:] = target
    mujoco.mj_forward(m, d)
    tau = d.sensordata[layout.sensors["joint_torque"]]
    expect = robot.kp * (target - robot.default_joint_pos) - robot.kd * np.linspace(-1, 1, 12)
    expect = np.clip(expect, -robot.torque_limits, robot.torque_limits)
    np.testing.assert_allclose(tau, expect, atol=1e-9)
    assert tau[0] == pytest.approx(robot.torque_limits[0])


def test_unknown_robot_lists_available():
    with pytest.raises(RobotModelError, match="available robots: a1, go1"):
        load_robot("spot")
    assert set(available_robots()) >= {"go1", "a1"}


def test_missing_example_robot_data(monkeypatch, tmp_path):
    import importlib.metadata

    from hybrid_hac import robot as robot_mod

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "distribution", missing)
    with pytest.raises(RobotModelError, match="pip install example-robot-data"):
        robot_mod.robots_dir()
    monkeypatch.setenv("EXAMPLE_ROBOT_DATA_ROBOTS_DIR", str(tmp_path / "nope"))
    with pytest.raises(RobotModelError, match="is not a folder"):
        robot_mod.robots_dir()


def test_wrong_joint_vector_length(robot):
    with pytest.raises(InputError, match="expected 12 values in the order FR_hip_joint"):
        robot.canonical_to_pin_joints(np.zeros(11))
    with pytest.raises(InputError, match=r"qpos \(19,\)"):
        robot.mujoco_to_pin_state(np.zeros(18), np.zeros(18))


def test_trunk_sensors_report_the_trunk_frame(robot):
    m = robot.mujoco_model(floor="none")
    d = mujoco.MjData(m)
    rng = np.random.default_rng(4)
    qpos, qvel = _random_mj_state(robot, robot.mujoco_layout, rng)
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    mujoco.mj_forward(m, d)
    s = robot.mujoco_layout.sensors
    quat = d.sensordata[s["trunk_quat"]]
    assert np.allclose(quat, qpos[3:7]) or np.allclose(quat, -qpos[3:7])
    np.testing.assert_allclose(d.sensordata[s["trunk_pos"]], qpos[0:3], atol=1e-12)
    np.testing.assert_allclose(d.sensordata[s["trunk_linvel_world"]], qvel[0:3], atol=1e-9)
    # The gyro (IMU site, no rotation w.r.t. the trunk) reads the trunk-frame angular velocity.
    np.testing.assert_allclose(d.sensordata[s["gyro"]], qvel[3:6], atol=1e-9)


def test_foot_geoms_are_found_in_models_with_and_without_floor(robot):
    from hybrid_hac.robot import mujoco_layout

    for floor in ("none", "plane"):
        m = robot.mujoco_model(floor=floor)
        lay = mujoco_layout(robot, m)
        for g in lay.foot_geoms:
            assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
            assert m.geom_size[g][0] == pytest.approx(robot.foot_radius)


def test_joint_stops_are_hard(robot):
    """The PD pushes a calf 0.6 rad past its URDF range while the robot stands: the
    stop holds it within 0.03 rad (MuJoCo's default soft limit gave 0.19 rad)."""
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    target = robot.default_joint_pos.copy()
    calf = 3 * 3 + 2  # RL calf (canonical order)
    upper = robot.pin_model.upperPositionLimit[robot.pin_joint_q_index][calf]
    target[calf] = upper + 0.6
    d.ctrl[:] = target
    for _ in range(400):  # 2 s
        mujoco.mj_step(m, d)
    q = d.qpos[robot.mujoco_layout.qpos_joints][calf]
    stop_torque = sum(
        d.efc_force[j]
        for j in range(d.nefc)
        if d.efc_type[j] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT
    )
    assert d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
    assert stop_torque > 5.0  # the stop really carries the PD's push [N m]
    assert 0.0 < q - upper < 0.03


def _box_speed_under_push(robot, cone: str, mu: float, ratio: float, angle_deg: float) -> float:
    """A 3 kg box beside the robot, in the robot's own MuJoCo model (its options and
    contact model), on the plane at friction ``mu``, pushed horizontally for 1 s by
    ``ratio * mu * m g`` at ``angle_deg`` to the world x axis: its speed then [m/s]."""
    spec = robot.mujoco_spec(floor="plane", friction_cone=cone)
    box = spec.worldbody.add_body(name="box", pos=[3.0, 0.0, 0.05])
    box.add_freejoint()
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.05], mass=3.0, condim=3)
    m = spec.compile()
    m.geom_friction[:, 0] = mu  # MuJoCo takes the larger of the two geoms' frictions
    d = mujoco.MjData(m)
    d.qpos[:19] = robot.default_mujoco_qpos()  # the robot's free joint and 12 joints first
    b = m.body("box").id
    for _ in range(100):
        mujoco.mj_step(m, d)
    f = ratio * mu * 3.0 * 9.81
    a = np.radians(angle_deg)
    d.xfrc_applied[b, :3] = [f * np.cos(a), f * np.sin(a), 0.0]
    for _ in range(int(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    return float(np.linalg.norm(d.qvel[m.jnt_dofadr[m.body_jntadr[b]] :][:2]))


@pytest.mark.parametrize("angle", [0.0, 30.0, 45.0])
def test_default_friction_cone_is_coulomb_in_every_direction(angle):
    """Coulomb: a push below mu m g holds, above it slides at (F / m - mu g) t, whatever
    the direction. MuJoCo's pyramidal cone holds only mu / sqrt(2) diagonally."""
    robot = load_robot("go1")
    mu = 0.2
    assert _box_speed_under_push(robot, "elliptic", mu, 0.9, angle) < 0.01
    # Sliding: a = (1.1 - 1) mu g = 0.196 m/s^2 for 1 s.
    v = _box_speed_under_push(robot, "elliptic", mu, 1.1, angle)
    assert v == pytest.approx(0.1 * mu * 9.81, rel=0.1)
    pyramid = _box_speed_under_push(robot, "pyramidal", mu, 0.9, angle)
    if angle == 45.0:  # 0.9 mu > mu / sqrt(2): slides at (0.9 - 0.707) mu g
        assert pyramid == pytest.approx((0.9 - 2**-0.5) * mu * 9.81, rel=0.15)
    elif angle == 0.0:
        assert pyramid < 0.01


def test_friction_cone_name_is_checked():
    from hybrid_hac.errors import ConfigError
    from hybrid_hac.eval.scenario import Scenario
    from hybrid_hac.robot import DEFAULT_FRICTION_CONE, FRICTION_CONES
    from hybrid_hac.sim.config import EnvConfig

    # One default, spelled in robot.py, EnvConfig and Scenario: they must agree.
    assert EnvConfig().friction_cone == DEFAULT_FRICTION_CONE == "elliptic"
    assert Scenario(name="x").friction_cone == DEFAULT_FRICTION_CONE
    assert load_robot("go1").mujoco_model().opt.cone == FRICTION_CONES["elliptic"]
    with pytest.raises(ConfigError, match=r"friction_cone: expected one of"):
        load_robot("go1").mujoco_spec(friction_cone="round")
