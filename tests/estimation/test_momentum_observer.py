"""MomentumObserver: closed-form 1-DoF response, Pinocchio identities, Go1 free flight."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation import MomentumObserver, joint_friction_torque, trunk_com_jacobian
from hybrid_hac.robot import load_robot
from hybrid_hac.robot_params import RobotParams

# One revolute joint about y; a 1 kg point-like mass 0.25 m below the axis.
PENDULUM_URDF = """
<robot name="pendulum">
  <link name="base"/>
  <link name="arm">
    <inertial>
      <origin xyz="0 0 -0.25"/>
      <mass value="1.0"/>
      <inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>
    </inertial>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="base"/>
    <child link="arm"/>
    <axis xyz="0 1 0"/>
    <limit effort="100" velocity="100" lower="-10" upper="10"/>
  </joint>
</robot>
"""
M_PEND = 1.0 * 0.25**2 + 1e-3  # [kg m^2]
MGL = 1.0 * 9.81 * 0.25  # [N m]


class _Pendulum:
    """Duck-typed robot for MomentumObserver: a fixed-base 1-DoF model, one motor."""

    def __init__(self):
        self.pin_model = pin.buildModelFromXML(PENDULUM_URDF)
        self.pin_joint_v_index = np.array([0])
        self.pin_joint_q_index = np.array([0])
        self.joint_friction = np.zeros(1)
        self.joint_damping = np.zeros(1)


def _PendulumObserver(gain, dt):
    return MomentumObserver(_Pendulum(), gain=gain, dt=dt)


def _simulate_pendulum(q0, tau_ext, t_on, T, dt_sample, substeps=50):
    """RK4 of the free pendulum (no motor torque) with a step tau_ext at t_on."""
    model = pin.buildModelFromXML(PENDULUM_URDF)
    data = model.createData()
    h = dt_sample / substeps

    def acc(q, v, t):
        ext = tau_ext if t >= t_on else 0.0
        return pin.aba(model, data, np.array([q]), np.array([v]), np.array([ext]))[0]

    q, v, t = q0, 0.0, 0.0
    out = [(t, q, v)]
    for _ in range(round(T / dt_sample)):
        for _ in range(substeps):
            k1q, k1v = v, acc(q, v, t)
            k2q, k2v = v + 0.5 * h * k1v, acc(q + 0.5 * h * k1q, v + 0.5 * h * k1v, t + 0.5 * h)
            k3q, k3v = v + 0.5 * h * k2v, acc(q + 0.5 * h * k2q, v + 0.5 * h * k2v, t + 0.5 * h)
            k4q, k4v = v + h * k3v, acc(q + h * k3q, v + h * k3v, t + h)
            q += h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            t += h
        out.append((t, q, v))
    return np.array(out)


def test_pendulum_model_matches_hand_numbers():
    model = pin.buildModelFromXML(PENDULUM_URDF)
    data = model.createData()
    q = np.array([0.3])
    assert pin.crba(model, data, q)[0, 0] == pytest.approx(M_PEND, rel=1e-12)
    assert pin.computeGeneralizedGravity(model, data, q)[0] == pytest.approx(MGL * np.sin(0.3))


@pytest.mark.parametrize("rate_hz", [200.0, 50.0])
def test_pendulum_held_still_exact_discrete_response(rate_hz):
    """Held at rest by tau = g(q) - tau_ext: r_k = tau_ext (1 - exp(-K k dt)) exactly."""
    dt, K, tau_ext = 1.0 / rate_hz, 10.0, 0.7
    obs = _PendulumObserver(K, dt)
    q, v = np.array([0.4]), np.zeros(1)
    tau = np.array([MGL * np.sin(0.4) - tau_ext])
    r = [obs.update(q, v, tau)[0]]
    for _ in range(int(1.0 / dt)):
        r.append(obs.update(q, v, tau)[0])
    k = np.arange(len(r))
    # The exact discretization: the continuous first-order response on the sample grid.
    np.testing.assert_allclose(r, tau_ext * (1 - np.exp(-K * k * dt)), atol=1e-12)


def test_same_response_at_200_and_50_hz():
    """Rate independence: the same gain gives the same r(t) at both rates."""
    K, tau_ext = 40.0, 0.7
    q, v = np.array([0.4]), np.zeros(1)
    tau = np.array([MGL * np.sin(0.4) - tau_ext])
    out = {}
    for dt in (0.005, 0.02):
        obs = _PendulumObserver(K, dt)
        out[dt] = np.array([obs.update(q, v, tau)[0] for _ in range(int(0.4 / dt) + 1)])
    np.testing.assert_allclose(out[0.005][::4], out[0.02], atol=1e-12)
    # A gain far above 1/dt is allowed: one sample gives almost the full value.
    obs = _PendulumObserver(1000.0, 0.02)
    obs.update(q, v, tau)
    assert obs.update(q, v, tau)[0] == pytest.approx(tau_ext * (1 - np.exp(-20.0)))


@pytest.mark.parametrize("rate_hz", [200.0, 50.0])
def test_pendulum_swinging_follows_exponential(rate_hz):
    """Swinging freely; tau_ext = 0.5 N m from t = 0.2 s: r = tau_ext (1 - e^{-K (t - 0.2)})."""
    dt, K, tau_ext, t_on = 1.0 / rate_hz, 20.0 if rate_hz > 100 else 10.0, 0.5, 0.2
    traj = _simulate_pendulum(q0=0.1, tau_ext=tau_ext, t_on=t_on, T=1.2, dt_sample=dt)
    obs = _PendulumObserver(K, dt)
    r = np.array([obs.update(np.array([q]), np.array([v]), np.zeros(1))[0] for _, q, v in traj])
    t = traj[:, 0]
    # Sample-grid response of the discrete filter to the step at t_on.
    k_on = np.searchsorted(t, t_on - 1e-9)
    n = np.clip(np.arange(len(t)) - k_on + 1, 0, None)
    expect = tau_ext * (1 - np.exp(-K * (t - t_on)).clip(max=1.0))
    discrete = tau_ext * (1 - np.exp(-K * dt * n))
    # Error bound (loose: the trapezoidal rule does much better): a rectangle rule on
    # beta = -m g l sin q (|d beta/dt| <= m g l |qdot|max) plus the sampling of the step.
    beta_dot = MGL * np.abs(traj[:, 2]).max()
    tol = 0.75 * dt * beta_dot + np.abs(discrete - expect).max() + 1e-3
    assert np.max(np.abs(r - expect)) < tol
    assert tol < 0.3 * tau_ext  # the bound is tight enough to mean something
    # Settled: within the quadrature error of tau_ext.
    late = t > t_on + 5.0 / K
    assert np.max(np.abs(r[late] - tau_ext)) < 0.75 * dt * beta_dot + 2e-3


def test_mass_matrix_derivative_is_c_plus_ct_go1():
    """dM/dt = C + C^T (central finite differences along v) on random Go1 states."""
    robot = load_robot("go1")
    model = robot.pin_model
    data = model.createData()
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(10):
        q = pin.randomConfiguration(model, -np.ones(19), np.ones(19))
        q[3:7] = rng.normal(size=4)
        q[3:7] /= np.linalg.norm(q[3:7])
        v = rng.normal(size=18)
        Mp = pin.crba(model, data, pin.integrate(model, q, h * v)).copy()
        Mm = pin.crba(model, data, pin.integrate(model, q, -h * v)).copy()
        Mp, Mm = np.triu(Mp) + np.triu(Mp, 1).T, np.triu(Mm) + np.triu(Mm, 1).T
        dM = (Mp - Mm) / (2 * h)
        C = pin.computeCoriolisMatrix(model, data, q, v)
        np.testing.assert_allclose(dM, C + C.T, atol=1e-6 * max(1.0, np.abs(dM).max()))


def test_coriolis_free_identity_go1():
    """C^T v - g = dM/dt v - nle (what lets the observer skip the Coriolis matrix)."""
    robot = load_robot("go1")
    model = robot.pin_model
    data = model.createData()
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(5):
        q = pin.randomConfiguration(model, -np.ones(19), np.ones(19))
        v = rng.normal(size=18)
        dM = (
            pin.crba(model, data, pin.integrate(model, q, h * v)).copy()
            - pin.crba(model, data, pin.integrate(model, q, -h * v)).copy()
        ) / (2 * h)
        lhs = pin.computeCoriolisMatrix(model, data, q, v).T @ v
        lhs -= pin.computeGeneralizedGravity(model, data, q)
        rhs = dM @ v - pin.nonLinearEffects(model, data, q, v)
        np.testing.assert_allclose(lhs, rhs, atol=1e-5 * max(1.0, np.abs(lhs).max()))


def _go1_at_rest():
    """The Go1, its Pinocchio model and data, q at the default pose, v = 0."""
    robot = load_robot("go1")
    model = robot.pin_model
    q = pin.neutral(model)
    q[robot.pin_joint_q_index] = robot.default_joint_pos
    return robot, model, model.createData(), q, np.zeros(18)


def test_go1_free_flight_recovers_generalized_force():
    """Go1 in free flight, PD-held legs, constant tau_ext: r -> tau_ext.

    tau_ext = a force at the trunk COM (little moment: the trunk must not spin up,
    which would blow up the rectangle-rule error) plus torques on two joints.
    """
    robot, model, data, q, v = _go1_at_rest()
    v[0:6] = [0.3, -0.1, 0.2, 0.05, -0.05, 0.04]
    com = np.asarray(model.inertias[1].lever)
    J_com = trunk_com_jacobian(np.eye(3), com)
    tau_ext = J_com.T @ np.array([3.0, -2.0, 5.0])  # a fixed generalized force
    tau_ext[robot.pin_joint_v_index[[1, 8]]] = [0.5, -0.3]
    dt, K, sub = 0.005, 50.0, 20
    # Smooth dynamics between samples: the trapezoid (second order) is the rule.
    obs = MomentumObserver(robot, gain=K, dt=dt, quadrature="trapezoid")
    iq, iv = robot.pin_joint_q_index, robot.pin_joint_v_index
    h = dt / sub
    tau_motor = np.zeros(12)
    rs = [obs.update(q, v, tau_motor)]
    for _ in range(int(0.4 / dt)):
        # PD at the sample rate, held over the interval (what the observer assumes).
        tau_motor = robot.kp * (robot.default_joint_pos - q[iq]) - robot.kd * v[iv]
        tau_pin = np.zeros(18)
        tau_pin[iv] = tau_motor
        for _ in range(sub):  # semi-implicit Euler with Pinocchio's ABA
            a = pin.aba(model, data, q, v, tau_pin + tau_ext)
            v = v + h * a
            q = pin.integrate(model, q, h * v)
        rs.append(obs.update(q, v, tau_motor))
    rs = np.array(rs)
    # After 20 time constants r equals tau_ext up to the trapezoidal rule's error
    # (second order in dt; the PD torque is held over each interval while the rule
    # averages its two ends): well below 0.05 N (N m).
    np.testing.assert_allclose(rs[-1], tau_ext, atol=0.05)
    # Half way up after ln 2 / K (within a sample or two).
    k_half = np.argmax(np.abs(rs[:, 2]) > 0.5 * abs(tau_ext[2]))
    assert abs(k_half * dt - np.log(2) / K) < 2.5 * dt


def test_friction_model_numbers():
    tau = joint_friction_torque(
        np.array([0.0, 0.05, -1.0]), np.full(3, 0.2), np.full(3, 0.01), 0.05
    )
    np.testing.assert_allclose(tau, [0.0, 0.2 * np.tanh(1.0) + 0.0005, -0.2 * np.tanh(20.0) - 0.01])


@pytest.mark.parametrize("velocity", ["sample", "interval"])
def test_friction_model_is_subtracted(velocity):
    """With friction_model, a joint moving at 2 rad/s reads tau - friction(2 rad/s) as
    the drive: the samples' dq (``"sample"``), or the interval's from the positions,
    0.02 rad in 0.01 s, whatever the samples' dq (``"interval"``)."""
    robot = load_robot("go1")
    q0 = pin.neutral(robot.pin_model)
    q1 = q0.copy()
    v = np.zeros(18)
    if velocity == "sample":
        v[robot.pin_joint_v_index[0]] = 2.0  # FR hip at 2 rad/s, the positions held
    else:
        q1[robot.pin_joint_q_index[0]] += 0.02  # FR hip, 2 rad/s over the interval
        v[robot.pin_joint_v_index[0]] = 5.0  # the samples' own velocity is not the friction's
    a = MomentumObserver(robot, gain=10.0, dt=0.01, friction_model=False)
    b = MomentumObserver(robot, gain=10.0, dt=0.01, friction_model=True, friction_velocity=velocity)
    tau = np.zeros(12)
    for obs in (a, b):
        obs.update(q0, v, tau)
    ra, rb = a.update(q1, v, tau), b.update(q1, v, tau)
    fric = 0.2 * np.tanh(2.0 / 0.05) + 0.01 * 2.0
    # One step: r = (1 - exp(-K dt)) tau_ext_k; friction enters with 1 - exp(-0.1).
    i = robot.pin_joint_v_index[0]
    assert rb[i] - ra[i] == pytest.approx((1 - np.exp(-0.1)) * fric, rel=1e-9)


def test_left_rule_is_exact_with_damping_at_the_step_end():
    """Semi-implicit Euler with the joints' viscous damping applied at the step's END
    velocity (MuJoCo's implicit step): the left rule with the friction model at the
    interval's mean velocity (``friction_velocity="interval"``) recovers tau_ext to
    rounding; at the sample's velocity it would be off by b (dq_k - dq_{k-1})."""
    damping = np.linspace(1.0, 2.0, 12)
    robot = load_robot("go1", RobotParams(joint_damping=tuple(damping), joint_friction=(0.0,) * 12))
    model, data = robot.pin_model, robot.pin_model.createData()
    q = pin.neutral(model)
    q[robot.pin_joint_q_index] = robot.default_joint_pos
    v = np.zeros(18)
    v[6:] = np.linspace(-3.0, 3.0, 12)
    iv = robot.pin_joint_v_index
    B = np.zeros((18, 18))
    B[iv, iv] = damping
    rng = np.random.default_rng(1)
    dt = 0.005
    obs = MomentumObserver(
        robot, gain=50.0, dt=dt, friction_model=True, friction_velocity="interval"
    )
    tau_motor = rng.normal(0.0, 3.0, 12)
    obs.update(q, v, tau_motor)
    errs = []
    for _ in range(40):
        tau_ext = rng.normal(0.0, 5.0, 18)
        tau_pin = np.zeros(18)
        tau_pin[iv] = tau_motor
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(model, data, q, v)
        # M (v1 - v) / dt + nle = S^T tau - B v1 + tau_ext
        v1 = np.linalg.solve(M / dt + B, M @ v / dt - nle + tau_pin + tau_ext)
        step = np.linalg.norm(v1[iv] - v[iv])
        q, v = pin.integrate(model, q, dt * v1), v1
        tau_motor = rng.normal(0.0, 3.0, 12)
        obs.update(q, v, tau_motor)
        errs.append(obs.external_force_mean - tau_ext)
    assert step > 0.1  # the velocity changes: the sample's dq would not do
    assert np.abs(errs).max() < 1e-6


def test_config_and_input_errors():
    robot = load_robot("go1")
    with pytest.raises(ConfigError, match="gain"):
        MomentumObserver(robot, gain=0.0, dt=0.02)
    with pytest.raises(ConfigError, match="dt"):
        MomentumObserver(robot, gain=10.0, dt=0.0)
    obs = MomentumObserver(robot, gain=10.0, dt=0.005)
    q = pin.neutral(robot.pin_model)
    with pytest.raises(InputError, match=r"tau: expected shape \(12,\)"):
        obs.update(q, np.zeros(18), np.zeros(11))
    with pytest.raises(InputError, match="v: holds NaN"):
        obs.update(q, np.full(18, np.nan), np.zeros(12))
    assert not obs.initialized  # bad input did not touch the state
    r0 = obs.update(q, np.zeros(18), np.zeros(12))
    np.testing.assert_array_equal(r0, np.zeros(18))
    assert obs.initialized
    obs.reset()
    assert not obs.initialized


def test_left_rule_is_exact_for_semi_implicit_euler():
    """One semi-implicit Euler step per sample with torques held over the step (what
    MuJoCo does): the default left rule recovers tau_ext to rounding, at once."""
    robot, model, data, q, v = _go1_at_rest()
    v[0:6] = [0.3, -0.1, 0.2, 0.5, -0.4, 0.3]  # a tumbling trunk: large Coriolis terms
    v[6:] = np.linspace(-3.0, 3.0, 12)
    rng = np.random.default_rng(0)
    dt = 0.005
    obs = MomentumObserver(robot, gain=50.0, dt=dt)
    trap = MomentumObserver(robot, gain=50.0, dt=dt, quadrature="trapezoid")
    iv = robot.pin_joint_v_index
    # A sample's torque is the one that drives the step after it.
    tau_motor = rng.normal(0.0, 3.0, 12)
    obs.update(q, v, tau_motor)
    trap.update(q, v, tau_motor)
    errs, errs_trap = [], []
    for _ in range(40):
        tau_ext = rng.normal(0.0, 5.0, 18)  # a new generalized force every step
        tau_pin = np.zeros(18)
        tau_pin[iv] = tau_motor
        a = pin.aba(model, data, q, v, tau_pin + tau_ext)
        v = v + dt * a
        q = pin.integrate(model, q, dt * v)
        tau_motor = rng.normal(0.0, 3.0, 12)
        obs.update(q, v, tau_motor)
        trap.update(q, v, tau_motor)
        errs.append(obs.external_force_mean - tau_ext)
        errs_trap.append(trap.external_force_mean - tau_ext)
    assert np.abs(errs).max() < 1e-6
    # The trapezoid averages the held torque with the next one: not exact here.
    assert np.abs(errs_trap).max() > 0.1
