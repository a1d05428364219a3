"""ContactWrenchQP: Jacobians vs MuJoCo, recovery of constructed forces, KKT conditions."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pinocchio as pin
import proxsuite
import pytest

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation import ContactKinematics, ContactWrenchQP, trunk_com_jacobian
from hybrid_hac.robot import LEG_NAMES, load_robot, quat_to_rotmat_wxyz


@pytest.fixture(scope="module")
def robot():
    return load_robot("go1")


def _stance_state(robot, rng, tilt=0.1):
    """A standing-like Pinocchio q (19,), its rotation R_world_body, and contact Jacobians."""
    q = pin.neutral(robot.pin_model)
    q[2] = 0.3
    quat = np.array([1.0, *rng.uniform(-tilt, tilt, 3)])
    quat /= np.linalg.norm(quat)
    q[3:7] = [*quat[1:], quat[0]]
    q[robot.pin_joint_q_index] = robot.default_joint_pos + rng.uniform(-0.2, 0.2, 12)
    kin = ContactKinematics(robot)
    J = kin.compute(q).copy()
    return q, quat_to_rotmat_wxyz(quat), J


def _kkt(qp_obj, m, x, z):
    """Stationarity, primal feasibility and complementarity residuals."""
    stat = m.H @ x + m.g + m.C.T @ z
    Cx = m.C @ x
    primal = np.maximum(Cx - m.u, 0) + np.maximum(m.l - Cx, 0)
    # ProxQP: z > 0 only where C x = u, z < 0 only where C x = l.
    comp = np.where(z > 0, z * (m.u - Cx), 0) + np.where(z < 0, z * (m.l - Cx), 0)
    comp[np.abs(z) < 1e-12] = 0.0
    return np.abs(stat).max(), primal.max(), np.abs(comp).max()


def test_contact_jacobian_matches_mujoco_point_jacobian(robot):
    """J of the sphere's bottom point = MuJoCo's mj_jac at that point of the calf body."""
    m = robot.mujoco_model(floor="none")
    d = mujoco.MjData(m)
    layout = robot.mujoco_layout
    kin = ContactKinematics(robot)
    rng = np.random.default_rng(0)
    calves = [m.body(f"{leg}_calf").id for leg in LEG_NAMES]
    for _ in range(10):
        qpos = robot.default_mujoco_qpos()
        quat = rng.normal(size=4)
        qpos[3:7] = quat / np.linalg.norm(quat)
        qpos[layout.qpos_joints] += rng.uniform(-0.3, 0.3, 12)
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        q, _ = robot.mujoco_to_pin_state(qpos, np.zeros(18))
        J = kin.compute(q)
        R = quat_to_rotmat_wxyz(qpos[3:7])
        T = np.zeros((18, 18))  # qvel_mujoco = T v_pinocchio
        T[0:3, 0:3] = R
        T[3:6, 3:6] = np.eye(3)
        T[layout.qvel_joints, robot.pin_joint_v_index] = 1.0
        pos = d.sensordata[layout.sensors["foot_pos"]].reshape(4, 3)
        for i in range(4):
            point = pos[i] - [0, 0, robot.foot_radius]
            jacp = np.zeros((3, 18))
            mujoco.mj_jac(m, d, jacp, None, point, calves[i])
            np.testing.assert_allclose(J[i], jacp @ T, atol=1e-9)
        np.testing.assert_allclose(kin.contact_positions()[:, :2], pos[:, :2], atol=1e-9)
        # Trunk COM Jacobian vs MuJoCo's body-COM Jacobian.
        jacp = np.zeros((3, 18))
        mujoco.mj_jacBodyCom(m, d, jacp, None, layout.trunk_body)
        com = np.asarray(robot.pin_model.inertias[1].lever)
        np.testing.assert_allclose(trunk_com_jacobian(R, com), jacp @ T, atol=1e-9)


def _foot_forces(rng, mu_pyr, contacts):
    f = np.zeros((4, 3))
    for i in range(4):
        if contacts[i]:
            fz = rng.uniform(20, 50)
            f[i] = [*(rng.uniform(-0.6, 0.6, 2) * mu_pyr * fz), fz]
    return f


@pytest.mark.parametrize("contacts", [(1, 1, 1, 1), (1, 0, 0, 1), (0, 1, 1, 1)])
def test_recovers_constructed_foot_and_trunk_forces(robot, contacts):
    """r = sum J_i^T f_i + J_trunk^T f_ext with known values: both come back.

    Tolerance 1e-2 N: the Tikhonov term (lambda = 1e-8) on a Hessian whose smallest
    eigenvalues are ~(leg length)^2 biases the forces by < 1e-3 N.
    """
    rng = np.random.default_rng(sum(contacts))
    qp = ContactWrenchQP(robot, mu=0.6)
    contacts = np.array(contacts, dtype=bool)
    for trial in range(5):
        _q, R, J = _stance_state(robot, rng)
        f = _foot_forces(rng, qp.mu_pyramid, contacts)
        f_ext = rng.uniform(-30, 30, 3) if trial else np.zeros(3)
        J_t = trunk_com_jacobian(R, qp.com_body)
        r = np.einsum("kij,ki->j", J, f) + J_t.T @ f_ext
        sol = qp.solve(r, J, R, contacts)
        assert sol.solved
        np.testing.assert_allclose(sol.foot_forces_world, f, atol=1e-2)
        np.testing.assert_allclose(sol.trunk_force_world, f_ext, atol=1e-2)
        assert np.abs(sol.fit_residual).max() < 1e-3  # lambda biases x slightly
        assert np.abs(sol.foot_forces_world[~contacts]).max(initial=0.0) < 1e-8


def test_trunk_only_and_feet_only_are_not_confused(robot):
    rng = np.random.default_rng(7)
    qp = ContactWrenchQP(robot)
    _q, R, J = _stance_state(robot, rng)
    J_t = trunk_com_jacobian(R, qp.com_body)
    contacts = np.ones(4, dtype=bool)
    # A pure trunk push (the feet carry nothing, e.g. a robot hanging... in theory).
    sol = qp.solve(J_t.T @ np.array([10.0, -5.0, 3.0]), J, R, contacts)
    np.testing.assert_allclose(sol.trunk_force_world, [10.0, -5.0, 3.0], atol=1e-2)
    assert np.abs(sol.foot_forces_world).max() < 1e-2
    # Feet only, with tangential forces: no trunk force.
    f = _foot_forces(rng, qp.mu_pyramid, contacts)
    sol = qp.solve(np.einsum("kij,ki->j", J, f), J, R, contacts)
    assert np.abs(sol.trunk_force_world).max() < 1e-2
    np.testing.assert_allclose(sol.foot_forces_world, f, atol=1e-2)


def test_kkt_conditions_with_active_cone(robot):
    """A residual that asks for forces outside the cone: KKT holds, cone is respected."""
    rng = np.random.default_rng(3)
    qp = ContactWrenchQP(robot, mu=0.5)
    _q, R, J = _stance_state(robot, rng)
    contacts = np.array([1, 1, 0, 1], dtype=bool)
    f = np.array([[30.0, 0, 20], [-5, 25, 30], [0, 0, 10], [0, 0, -15]])  # 3 outside
    r = np.einsum("kij,ki->j", J, f) + rng.normal(scale=0.5, size=18)
    m = qp.build(r, J, R, contacts)
    sol = qp.solve(r, J, R, contacts)
    assert sol.solved
    stat, primal, comp = _kkt(qp, m, sol.x, sol.z)
    assert stat < 1e-7 and primal < 1e-8 and comp < 1e-7
    ff = sol.foot_forces_world
    assert np.all(ff[:, 2] >= -1e-9)
    assert np.all(np.abs(ff[:, :2]) <= qp.mu_pyramid * ff[:, 2:3] + 1e-8)
    assert np.abs(ff[2]).max() < 1e-9  # the swing foot
    assert np.abs(sol.z).max() > 1e-3  # some constraints are active
    # The matrices are what ProxQP saw, and H is the least-squares Hessian.
    A = np.concatenate([J.reshape(12, 18).T, trunk_com_jacobian(R, qp.com_body).T], axis=1)
    np.testing.assert_allclose(m.H, A.T @ A + qp.regularization * np.eye(15), atol=1e-12)
    np.testing.assert_allclose(m.g, -A.T @ r, atol=1e-12)
    assert m.A.shape == (0, 15) and m.C.shape == (20, 15)


def test_wrench_mode_recovers_torque(robot):
    rng = np.random.default_rng(5)
    qp = ContactWrenchQP(robot, trunk_wrench="wrench")
    _q, R, J = _stance_state(robot, rng)
    contacts = np.ones(4, dtype=bool)
    f = _foot_forces(rng, qp.mu_pyramid, contacts)
    f_ext, t_ext = np.array([5.0, 10.0, -3.0]), np.array([1.0, -2.0, 0.5])
    r = np.einsum("kij,ki->j", J, f) + trunk_com_jacobian(R, qp.com_body).T @ f_ext
    r[3:6] += R.T @ t_ext
    sol = qp.solve(r, J, R, contacts)
    np.testing.assert_allclose(sol.trunk_force_world, f_ext, atol=1e-2)
    np.testing.assert_allclose(sol.trunk_torque_world, t_ext, atol=1e-2)


def test_warm_start_is_set_before_init_and_first_solve_survives(robot):
    """The ProxSuite 0.8.0 trap: the first solve of a warm-started QP must not crash.

    Run in a child process: a segmentation fault there fails this test instead of
    killing the test process.
    """
    code = textwrap.dedent(
        """
        import numpy as np, pinocchio as pin, proxsuite
        from hybrid_hac.robot import load_robot
        from hybrid_hac.estimation import ContactKinematics, ContactWrenchQP
        robot = load_robot("go1")
        qp = ContactWrenchQP(robot)
        assert qp.qp.settings.initial_guess == (
            proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT)
        q = pin.neutral(robot.pin_model)
        q[robot.pin_joint_q_index] = robot.default_joint_pos
        J = ContactKinematics(robot).compute(q)
        f = np.tile([0.0, 0.0, 32.0], (4, 1))
        r = np.einsum("kij,ki->j", J, f)
        for _ in range(3):
            sol = qp.solve(r, J, np.eye(3), np.ones(4, bool))
        print(sol.solved, np.abs(sol.foot_forces_world - f).max())
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    solved, err = out.stdout.split()
    assert solved == "True" and float(err) < 1e-3
    qp = ContactWrenchQP(robot)
    assert (
        qp.qp.settings.initial_guess
        == proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    )


def test_warm_start_reduces_iterations(robot):
    rng = np.random.default_rng(11)
    qp = ContactWrenchQP(robot)
    _q, R, J = _stance_state(robot, rng)
    contacts = np.ones(4, dtype=bool)
    f = _foot_forces(rng, qp.mu_pyramid, contacts)
    r = np.einsum("kij,ki->j", J, f)
    first = qp.solve(r, J, R, contacts)
    again = qp.solve(r + 1e-4, J, R, contacts)
    assert again.iterations <= first.iterations
    np.testing.assert_allclose(again.foot_forces_world, f, atol=1e-2)


def test_bad_input_and_config(robot):
    qp = ContactWrenchQP(robot)
    J = np.zeros((4, 3, 18))
    with pytest.raises(InputError, match="residual: expected shape"):
        qp.solve(np.zeros(17), J, np.eye(3), np.ones(4, bool))
    with pytest.raises(InputError, match="residual: holds NaN"):
        qp.solve(np.full(18, np.nan), J, np.eye(3), np.ones(4, bool))
    with pytest.raises(ConfigError, match="mu"):
        ContactWrenchQP(robot, mu=0.0)
    with pytest.raises(ConfigError, match="trunk_wrench"):
        ContactWrenchQP(robot, trunk_wrench="torque")


def test_sliding_foot_is_not_clipped_and_fast_path_matches_proxqp(robot):
    """A foot at |f_t| = 0.9 f_z (sliding on mu = 1 ground): the default outer pyramid
    of mu = 1 keeps it, so the trunk force is exact; the inner pyramid of mu = 0.6
    clips it and pushes the difference into the trunk force (the old bias)."""
    rng = np.random.default_rng(5)
    contacts = np.ones(4, bool)
    _, R, J = _stance_state(robot, rng)
    f = np.array([[-8.0, 0.0, 56.0], [-8.0, 0.0, 57.0], [-6.3, 0.0, 7.0], [-6.5, 0.0, 7.2]])
    f_ext = np.array([30.0, 0.0, 0.0])
    J_t = trunk_com_jacobian(R, np.asarray(robot.pin_model.inertias[1].lever))
    r = np.einsum("kij,ki->j", J, f) + J_t.T @ f_ext
    fast = ContactWrenchQP(robot).solve(r, J, R, contacts)
    slow = ContactWrenchQP(robot, fast_path=False).solve(r, J, R, contacts)
    np.testing.assert_allclose(fast.trunk_force_world, f_ext, atol=1e-3)  # lambda = 1e-8
    np.testing.assert_allclose(fast.x, slow.x, atol=1e-5)
    assert fast.iterations == 0 and slow.iterations > 0
    tight = ContactWrenchQP(robot, mu=0.6, pyramid="inner").solve(r, J, R, contacts)
    assert np.abs(tight.trunk_force_world - f_ext).max() > 3.0
    # An infeasible unconstrained optimum falls back to ProxQP: same answer both ways.
    r2 = r + rng.normal(size=18) * 20.0
    a = ContactWrenchQP(robot, mu=0.3).solve(r2, J, R, contacts)
    b = ContactWrenchQP(robot, mu=0.3, fast_path=False).solve(r2, J, R, contacts)
    np.testing.assert_allclose(a.x, b.x, atol=1e-5)


def test_least_squares_is_linear_satisfies_normal_equations_and_keeps_negative_forces(robot):
    """solve_least_squares: the regularized normal equations hold at its solution, it is
    a linear map of the residual (so it commutes with a low-pass), and a foot force
    outside the cone (noise on an unloaded foot) is not clipped into a bias."""
    rng = np.random.default_rng(3)
    qp = ContactWrenchQP(robot)
    _q, R, J = _stance_state(robot, rng)
    all_feet = np.ones(4, bool)
    J_t = trunk_com_jacobian(R, qp.com_body)
    f = _foot_forces(rng, qp.mu_pyramid, all_feet)
    f[2] = [3.0, -2.0, -1.5]  # a "foot force" with f_z < 0 and outside the pyramid
    f_ext = np.array([12.0, -7.0, 4.0])
    r1 = np.einsum("kij,ki->j", J, f) + J_t.T @ f_ext
    r2 = rng.normal(0.0, 5.0, 18)
    x1 = qp.solve_least_squares(r1, J, R, all_feet).copy()
    m = qp.build(r1, J, R, all_feet)
    assert np.abs(m.H @ x1 + m.g).max() < 1e-9  # stationarity, no constraint
    np.testing.assert_allclose(x1[0:12].reshape(4, 3), f, atol=1e-2)
    np.testing.assert_allclose(x1[12:15], f_ext, atol=1e-2)
    x2 = qp.solve_least_squares(r2, J, R, all_feet).copy()
    x12 = qp.solve_least_squares(0.3 * r1 + 0.7 * r2, J, R, all_feet)
    np.testing.assert_allclose(x12, 0.3 * x1 + 0.7 * x2, atol=1e-9)
    # A foot marked in the air is held at exactly zero.
    x = qp.solve_least_squares(r1, J, R, np.array([True, True, False, True]))
    assert np.all(x[6:9] == 0.0)
