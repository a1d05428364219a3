"""ExternalForceObserver against MuJoCo ground truth, and its handling of bad input."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation import (
    Estimator,
    ExternalForceObserver,
    ForceEstimate,
)
from hybrid_hac.estimation.compiled_observer import output_filter
from hybrid_hac.robot import load_robot
from hybrid_hac.sim.sampling import env_proprio_samples, sample_from_mujoco, step_and_sample


@pytest.fixture(scope="module")
def robot():
    return load_robot("go1")


def _run(robot, profile, T, every=1, bad_at=(), torque=None, **kw):
    """Standing Go1 under PD at the default pose, force profile(t) (world, trunk COM)
    and, if given, a torque ``torque(t)`` on the trunk (world [N m]).

    Returns times, estimates and the applied forces at the estimate times.
    """
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    layout = robot.mujoco_layout
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    obs = ExternalForceObserver(robot, dt=m.opt.timestep * every, **kw)
    ts, ests, applied = [], [], []
    for k in range(round(T / m.opt.timestep)):
        f = profile(d.time)
        d.xfrc_applied[layout.trunk_body, :3] = f
        if torque is not None:
            d.xfrc_applied[layout.trunk_body, 3:] = torque(d.time)
        if k % every == 0:
            t = d.time
            # this state's sample with the torque and accelerometer of the step that
            # follows, as LocomotionEnv.proprio() gives them (the step is taken here)
            s = step_and_sample(robot, m, d)
            if len(ests) in bad_at:
                s = dataclasses.replace(s, joint_vel=np.full(12, np.nan))
            ts.append(t)
            ests.append(obs.update(s))
            applied.append(f)
        else:
            mujoco.mj_step(m, d)
    return np.array(ts), ests, np.array(applied), d


def _steps(t):
    if t < 1.0:
        return np.zeros(3)
    if t < 2.0:
        return np.array([20.0, 0.0, 0.0])
    return np.array([0.0, -15.0, 5.0])


@pytest.mark.parametrize("trunk_wrench", ["wrench", "force"])
@pytest.mark.parametrize("every", [1, 4], ids=["200Hz", "50Hz"])
def test_converges_to_applied_force(robot, every, trunk_wrench):
    """Same settings at both rates (the observer is rate independent)."""
    ts, ests, applied, _ = _run(robot, _steps, 3.0, every=every, gain=40.0,
                                trunk_wrench=trunk_wrench)  # fmt: skip
    fw = np.array([e.force_world for e in ests])
    # 0.6-1.0 s: the robot still settles onto its feet and the joints creep at
    # 0.01-0.03 rad/s, where MuJoCo's dry joint friction (a soft constraint: viscous
    # up to 0.03 rad/s, then 0.2 N m) and the observer's smooth model differ by up to
    # 0.15 N m per joint: about 1 N in z. The steps come after it has settled. The
    # force-only split also fits the trunk's three torque rows to the force, which
    # halves that vertical error (0.5 against 1.0 N); the wrench split reads the force
    # from the force rows alone and leaves the torque rows to the torque.
    z_tol = (1.5, 1.0, 1.0) if trunk_wrench == "force" else (2.0, 1.2, 1.2)
    windows = ((0.6, 1.0), (1.5, 2.0), (2.5, 3.0))
    for (t0, t1), tol, tz in zip(windows, (1.5, 1.0, 1.0), z_tol, strict=True):
        sel = (ts > t0) & (ts <= t1)
        err = np.abs(fw[sel] - applied[sel]).mean(axis=0)
        assert np.all(err < [tol, tol, tz]), (t0, err)
        assert all(ests[i].healthy for i in np.flatnonzero(sel))
    # force_body is force_world in the trunk frame; the trunk is nearly level.
    last = ests[-1]
    assert np.linalg.norm(last.force_body) == pytest.approx(np.linalg.norm(last.force_world))
    assert last.source == "observer" and last.residual.shape == (18,)


def test_a_pure_torque_reads_as_torque_and_no_force(robot):
    """A torque on the standing trunk (no force): the observer on the true model
    (the default trunk wrench) reads it as torque, within 0.3 N m, and under 0.5 N of
    force. A force-only split has to explain the torque with forces: it reads newtons
    that are not there."""
    tq = np.array([2.0, -1.5, 3.0])

    def torque(t):
        return tq if t >= 1.0 else np.zeros(3)

    zero = lambda t: np.zeros(3)
    ts, ests, _, _ = _run(robot, zero, 2.5, torque=torque)
    sel = ts > 1.5
    fw = np.array([e.force_world for e in ests])[sel]
    tw = np.array([e.torque_world for e in ests])[sel]
    assert np.abs(fw).mean(axis=0).max() < 0.5, fw.mean(axis=0)
    np.testing.assert_allclose(tw.mean(axis=0), tq, atol=0.3)
    last = ests[-1]  # torque_body is torque_world in the trunk frame
    assert np.linalg.norm(last.torque_body) == pytest.approx(np.linalg.norm(last.torque_world))
    ts, ests, _, _ = _run(robot, zero, 2.5, torque=torque, trunk_wrench="force")
    fw = np.array([e.force_world for e in ests])[ts > 1.5]
    assert np.linalg.norm(fw.mean(axis=0)) > 2.0
    assert not ests[-1].torque_world.any()


def test_zero_force_feet_carry_the_weight(robot):
    _ts, ests, _, d = _run(robot, lambda t: np.zeros(3), 1.5)
    last = ests[-1]
    # 1.5 s: the joints have stopped creeping (up to 1.6 N vertical at 1.0 s, the
    # settling joints' dry friction: see test_converges_to_applied_force)
    assert np.abs(last.force_world).max() < 1.0
    assert last.contacts.all()
    weight = robot.total_mass * 9.81
    assert last.foot_forces_world[:, 2].sum() == pytest.approx(weight, abs=2.0)
    touch = d.sensordata[robot.mujoco_layout.sensors["foot_touch"]]
    np.testing.assert_allclose(last.foot_forces_world[:, 2], touch, atol=2.0)
    # The KF velocity (not ground truth) is what the observer used: near zero.
    assert np.abs(last.base_velocity_world).max() < 0.02
    # Unhealthy while settling after the reset, healthy afterwards.
    assert not ests[0].healthy and "settling" in ests[0].problems[0]
    assert ests[-1].healthy


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_stance_confidence_ramps_with_the_foot_load(robot, engine):
    """The velocity filter weighs a stance foot by (f_z - f_off) / (F - f_off), capped
    at 1: standing, each foot carries about a quarter of the weight."""
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    weight = robot.total_mass * 9.81
    for full, expect in ((None, None), (20.0, 1.0)):
        obs = ExternalForceObserver(robot, dt=m.opt.timestep, confidence_force=full, engine=engine)
        d.qpos[:] = robot.default_mujoco_qpos()
        d.qvel[:] = 0.0
        for _ in range(300):
            est = obs.update(step_and_sample(robot, m, d))
        assert obs.confidence_force == pytest.approx(weight if full is None else full)
        conf = np.array(obs._confidence if engine == "numpy" else obs._core.confidence)
        fz = est.foot_forces_world[:, 2]
        if expect is None:  # ~31 N of ~125 N: about 0.23 each, following the load
            np.testing.assert_allclose(conf, (fz - 2.0) / (weight - 2.0), atol=0.03)
            assert 0.15 < conf.min() and conf.max() < 0.35
        else:  # every foot above 20 N: full weight
            np.testing.assert_allclose(conf, expect)
    with pytest.raises(ConfigError, match="confidence_force"):
        ExternalForceObserver(robot, dt=0.005, confidence_force=1.0)


def test_given_contact_flags_are_used(robot):
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    obs = ExternalForceObserver(robot, dt=m.opt.timestep)
    for _ in range(200):
        mujoco.mj_step(m, d)
        s = dataclasses.replace(sample_from_mujoco(robot, d), contacts=np.array([1, 1, 1, 0]))
        est = obs.update(s)
    assert est.contacts.tolist() == [True, True, True, False]
    assert np.abs(est.foot_forces_world[3]).max() < 1e-6
    # The RL foot's load now shows up as a trunk force (about its 28 N, mostly up).
    assert est.force_world[2] > 15.0


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("joint_vel", np.full(12, np.nan), "joint_vel: holds NaN"),
        ("gyro", np.array([0.0, np.inf, 0.0]), "gyro: holds NaN or inf"),
        ("quat_wxyz", np.array([1.0, 0.1, 0.0, 0.0]), "quat_wxyz: expected unit norm"),
        ("joint_torque", np.zeros(11), r"joint_torque: expected shape \(12,\)"),
        ("contacts", np.ones(3), r"contacts: expected shape \(4,\)"),
    ],
)
def test_strict_raises_naming_the_field(robot, field, value, match):
    obs = ExternalForceObserver(robot, dt=0.005)
    good = _standing_sample(robot)
    obs.update(good)
    with pytest.raises(InputError, match=match):
        obs.update(dataclasses.replace(good, **{field: value}))


def _standing_sample(robot):
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    mujoco.mj_forward(m, d)
    return sample_from_mujoco(robot, d)


def test_non_strict_recovers_after_bad_samples(robot):
    """A NaN sample: healthy=False, state untouched; the next good one is good again."""
    profile = lambda t: np.array([0.0, 20.0, 0.0]) if t >= 0.5 else np.zeros(3)
    bad = (200, 260, 261)
    ts, ests, applied, _ = _run(robot, profile, 1.6, bad_at=bad, strict=False)
    _, ref, _, _ = _run(robot, profile, 1.6)
    for i in bad:
        assert not ests[i].healthy and "joint_vel" in " ".join(ests[i].problems)
        np.testing.assert_array_equal(ests[i].force_world, ests[i - 1].force_world)
    for i in (201, 262):
        assert ests[i].healthy and np.all(np.isfinite(ests[i].force_world))
        assert np.abs(ests[i].force_world - ref[i].force_world).max() < 0.5
    late = ts > 1.2
    late[list(bad)] = False
    fw = np.array([e.force_world for e in ests])[late]
    assert np.abs(fw - applied[late]).mean(axis=0).max() < 1.0
    assert all(e.healthy for e, keep in zip(ests, late) if keep), {
        p for e in ests for p in e.problems
    }


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_a_repeated_timestamp_is_a_missed_sample_and_an_earlier_one_restarts(robot, engine):
    """A frozen stream repeats its last sample: each repeat is unhealthy ("did not
    advance") and counts as missed, so the next new sample gives exactly what an
    observer told of the same gap with ``skip`` gives (the repeated torques are not
    integrated); a timestamp more than ``max_gap`` before the last good one (a clock
    started over) restarts the observer (unhealthy while it settles)."""
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    d.xfrc_applied[robot.mujoco_layout.trunk_body, :3] = [10.0, 0.0, 0.0]
    samples = [step_and_sample(robot, m, d, timestamp=k * 0.005) for k in range(300)]
    fed = ExternalForceObserver(robot, dt=0.005, engine=engine, strict=False)
    told = ExternalForceObserver(robot, dt=0.005, engine=engine, strict=False)
    for s in samples[:200]:
        fed.update(s)
        told.update(s)
    for k in range(8):  # the last period (samples 196-199) re-sent twice
        e = fed.update(samples[196 + k % 4])
        assert not e.healthy and "did not advance" in " ".join(e.problems)
    told.skip(8)
    for s in samples[208:300]:
        a, b = fed.update(s), told.update(s)
        np.testing.assert_array_equal(a.force_world, b.force_world)
    assert a.healthy and abs(a.force_world[0] - 10.0) < 2.0
    back = fed.update(dataclasses.replace(samples[250], timestamp=0.0))  # 1.5 s earlier
    assert not back.healthy  # restarted: settling again
    later = [fed.update(dataclasses.replace(s, timestamp=0.005 * (k + 1)))
             for k, s in enumerate(samples[251:300])]  # fmt: skip
    assert not any("did not advance" in " ".join(e.problems) for e in later)
    strict = ExternalForceObserver(robot, dt=0.005, engine=engine)
    strict.update(samples[0])
    with pytest.raises(InputError, match="timestamp did not advance"):
        strict.update(samples[0])


def test_reset_and_protocol(robot):
    obs = ExternalForceObserver(robot, dt=0.005)
    est_protocol: Estimator = obs  # structural: update() and reset()
    assert callable(est_protocol.update) and callable(est_protocol.reset)
    est = obs.update(_standing_sample(robot))
    assert isinstance(est, ForceEstimate) and not est.healthy
    obs.reset()
    assert not obs.observer.initialized


def test_import_without_torch():
    code = "import sys, hybrid_hac.estimation as e; print('torch' in sys.modules, len(e.__all__))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    has_torch, n = out.stdout.split()
    assert has_torch == "False" and int(n) >= 10


def test_samples_from_env_proprio_match_sample_from_mujoco():
    """Sample k of LocomotionEnv.proprio() equals step_and_sample on that state."""
    from hybrid_hac.sim import (
        DisturbanceConfig,
        DomainRandConfig,
        EnvConfig,
        LocomotionEnv,
        NoiseConfig,
        TerrainConfig,
    )
    from hybrid_hac.sim.sampling import env_proprio_samples, samples_from_env_proprio

    cfg = EnvConfig(
        num_envs=2,
        num_threads=1,
        terrain=TerrainConfig(types=("flat",), proportions=(1.0,)),
        domain_rand=DomainRandConfig(enabled=False),
        noise=NoiseConfig(enabled=False),
        disturbances=DisturbanceConfig(mode="none"),
    )
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(3):
        env.step(rng.uniform(-0.3, 0.3, (2, 12)))
    before = env.state.copy()
    env.delay[:] = 0
    action = rng.uniform(-0.3, 0.3, (2, 12))
    env.step(action)
    p = env.proprio()
    robot = env.robot
    sl = env.sl
    for i in range(2):
        m = env.models[i]
        d = mujoco.MjData(m)
        d.qpos[:] = before[i, sl.qpos]
        d.qvel[:] = before[i, sl.qvel]
        d.ctrl[:] = robot.default_joint_pos + 0.25 * action[i]
        raw = sample_from_mujoco(robot, (mujoco.mj_forward(m, d), d)[1])
        ref = step_and_sample(robot, m, d, timestamp=float(p["time"][i, 0]))
        got = samples_from_env_proprio(p, i, 0)
        for name in ("joint_pos", "joint_vel", "gyro", "quat_wxyz"):
            np.testing.assert_allclose(getattr(got, name), getattr(ref, name), atol=1e-9)
            np.testing.assert_allclose(getattr(raw, name), getattr(ref, name), atol=1e-9)
        # torque and accelerometer: what the step realized (sim/sensors.py)
        np.testing.assert_allclose(got.joint_torque, ref.joint_torque, atol=1e-6)
        np.testing.assert_allclose(got.accel, ref.accel, atol=1e-6)
        assert np.abs(ref.joint_torque - raw.joint_torque).max() > 1e-3  # they differ
        assert got.timestamp == ref.timestamp and got.contacts is None
        assert got.check() is got
    with_c = samples_from_env_proprio(p, 1, -1, with_contacts=True)
    assert with_c.contacts.dtype == bool and with_c.contacts.shape == (4,)
    dec = p["time"].shape[1]
    assert len(env_proprio_samples(p, 0)) == dec
    (last,) = env_proprio_samples(p, 0, rate="policy")
    np.testing.assert_array_equal(last.joint_pos, p["joint_pos"][0, -1])
    with pytest.raises(InputError, match="index"):
        samples_from_env_proprio(p, 5, 0)
    with pytest.raises(InputError, match="missing keys"):
        samples_from_env_proprio({"time": p["time"]}, 0, 0)
    env.close()


def test_attitude_filter_follows_rotation_and_averages_noise():
    from hybrid_hac.estimation import AttitudeFilter

    rng = np.random.default_rng(0)
    dt, omega = 0.005, np.array([0.0, 0.4, 0.0])  # pitching at 0.4 rad/s
    filt = AttitudeFilter(tau=0.5)
    errs, raw = [], []
    for k in range(400):
        ang = 0.4 * k * dt
        true = np.array([np.cos(ang / 2), 0.0, np.sin(ang / 2), 0.0])
        noise = np.array([1.0, *rng.uniform(-0.025, 0.025, 2), 0.0])
        meas = np.array(
            [
                true[0] * noise[0] - true[2] * noise[2],
                true[0] * noise[1] + true[2] * noise[3],
                true[0] * noise[2] + true[2] * noise[0],
                true[0] * noise[3] - true[2] * noise[1],
            ]
        )
        meas /= np.linalg.norm(meas)
        est = np.array(filt.step(meas.tolist(), omega.tolist(), dt))
        if k > 100:
            errs.append(2 * np.arccos(min(1.0, abs(est @ true))))
            raw.append(2 * np.arccos(min(1.0, abs(meas @ true))))
    assert np.sqrt(np.mean(np.square(errs))) < 0.25 * np.sqrt(np.mean(np.square(raw)))


def test_leg_pressed_against_its_joint_limit_is_not_read_as_trunk_force(robot):
    """A stance leg straightened against its knee stop: the stop's torque is not in the
    torque sensor, so a naive split reads tens of newtons of trunk force. The observer
    drops that joint's row and still gets ~0 (the robot stands, no force applied)."""
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    target = robot.default_joint_pos.copy()
    rl_calf = 3 * 3 + 2  # canonical order FR, FL, RR, RL; hip, thigh, calf
    upper = robot.pin_model.upperPositionLimit[robot.pin_joint_q_index][rl_calf]
    target[rl_calf] = upper + 0.5  # the PD pushes the calf into its stop
    d.ctrl[:] = target
    obs = ExternalForceObserver(robot, dt=m.opt.timestep)
    naive = []
    for _ in range(round(1.5 / m.opt.timestep)):
        mujoco.mj_forward(m, d)
        s = sample_from_mujoco(robot, d)
        est = obs.update(s)
        # The same residual split with every row trusted (what the observer did before).
        sol = obs.qp.solve(est.residual, obs.kinematics.jacobians, obs._R, np.ones(4, bool))
        naive.append(sol.trunk_force_world)
        mujoco.mj_step(m, d)
    q_calf = s.joint_pos[rl_calf]
    limit_torque = -sum(
        d.efc_force[j]
        for j in range(d.nefc)
        if d.efc_type[j] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT
    )
    assert q_calf > upper - 0.02, "the setup must press the calf against its stop"
    assert abs(limit_torque) > 2.0, "the stop must carry a real torque [N m]"
    assert np.linalg.norm(naive[-1]) > 10.0  # the failure mode this guards against
    assert est.healthy
    np.testing.assert_allclose(est.force_world, 0.0, atol=2.0)
    fz = est.foot_forces_world[:, 2]
    assert fz.sum() == pytest.approx(robot.total_mass * 9.81, rel=0.05)
    assert fz[3] > 5.0, "the straight leg still carries load"


def test_auto_quadrature_follows_the_sample_period(robot):
    """Left rule at the PD loop's period (forces held over a sample), trapezoid for
    slower samples; an explicit choice wins."""
    fast = ExternalForceObserver(robot, dt=0.005)
    slow = ExternalForceObserver(robot, dt=0.02)
    assert (fast.quadrature, fast.observer.quadrature, fast.kf.quadrature) == ("left",) * 3
    assert (slow.quadrature, slow.observer.quadrature, slow.kf.quadrature) == ("trapezoid",) * 3
    assert ExternalForceObserver(robot, dt=0.02, quadrature="left").observer.quadrature == "left"


def test_walking_robot_load_does_not_leak_into_the_trunk_force():
    """Trotting Go1s with no push: the split with each interval's START geometry has a
    far smaller drag-like bias than the split with the geometry of the sample that
    ends the interval (the observer before 2026-12-14), on the same samples.

    The simulator applies a step's contact forces at the configuration it starts from;
    a trotting leg turns ~0.05 rad per 5 ms step, so the end's Jacobians leak the
    stance load into the trunk force along the walking direction (-2.2 N at 1 m/s with
    a policy of 0.1.0, ``benchmarks/bench_observer_walking.py``).
    """
    import torch

    from hybrid_hac.eval import build_script, scenario_env_config, scenario_from_dict
    from hybrid_hac.policy.checkpoint import resolve_checkpoint
    from hybrid_hac.rl import load_low_level_policy
    from hybrid_hac.sim import LocomotionEnv

    sc = scenario_from_dict(
        {
            "name": "observer-walking-no-push",
            "num_envs": 2,
            "episode_length": 3.0,
            "seed": 0,
            "noise": False,
            "randomization": False,
            "terrain": {"types": ["flat"]},
            "commands": [{"start": 0.0, "command": [1.0, 0.0, 0.0]}],
            "controllers": ["hac-low"],
        }
    )
    cfg = dataclasses.replace(scenario_env_config(sc), initial_yaw=0.0, num_threads=1)
    env = LocomotionEnv(cfg, seed=0)
    env.set_disturbance_script(build_script(sc, 2))
    policy, _, _ = load_low_level_policy(resolve_checkpoint("go1_low"))
    start = [ExternalForceObserver(env.robot, dt=cfg.physics_dt) for _ in range(2)]
    # The reference engine, patched: the interval split with the ending sample's own
    # geometry (the default engine above is the compiled one where numba is present).
    end = [ExternalForceObserver(env.robot, dt=cfg.physics_dt, engine="numpy") for _ in range(2)]
    for o in end:
        o._interval_geometry = lambda J, R: (J, R)
    est = {"start": [], "end": []}
    obs = env.reset()
    with torch.inference_mode():
        for k in range(round(3.0 / env.dt)):
            h = torch.from_numpy(np.ascontiguousarray(obs["history"], dtype=np.float32))
            obs, _, _, info = env.step(policy.act_inference(h).numpy().astype(np.float64))
            assert not info["failures"].any()
            p = env.proprio()
            for i in range(2):
                for s in env_proprio_samples(p, i):
                    a, b = start[i].update(s), end[i].update(s)
                if k * env.dt >= 1.0:  # walking, observers settled
                    est["start"].append(a.force_world)
                    est["end"].append(b.force_world)
    env.close()
    bias_start = np.mean(est["start"], axis=0)  # world x = walking direction
    bias_end = np.mean(est["end"], axis=0)
    assert bias_end[0] < -1.0, bias_end  # the leak this test guards against
    assert abs(bias_start[0]) < 0.5 * abs(bias_end[0]), (bias_start, bias_end)
    assert abs(bias_start[1]) < 1.0, bias_start


def test_observer_settings_are_one_config_with_overrides(robot):
    """ObserverConfig holds every setting and its default; keyword overrides set its
    fields; a misspelled setting is an error naming the known ones."""
    from hybrid_hac.errors import ConfigError
    from hybrid_hac.estimation import ObserverConfig

    obs = ExternalForceObserver(robot, dt=0.005)
    assert obs.config == ObserverConfig()
    tuned = ExternalForceObserver(robot, 0.005, ObserverConfig(gain=20.0), mu=0.5)
    assert tuned.config.gain == 20.0 and tuned.config.mu == 0.5
    assert tuned.gain == pytest.approx(20.0)
    with pytest.raises(ConfigError, match="unknown settings \\['gian'\\]"):
        ExternalForceObserver(robot, 0.005, gian=20.0)


def test_output_filter_two_speeds_by_hand():
    """The output filter's step, against the formula worked by hand: the error's
    part beyond the band follows the fast coefficient, the rest the slow one; the
    torque and, with no band, the force follow the fast one."""
    a_f, a_s = 0.2, 0.05
    # a 25 N step from rest, band 5 N: 0.05 * 25 + (0.2 - 0.05) * (1 - 5 / 25) * 25 = 4.25
    fw, x = np.zeros(6), np.array([25.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    output_filter(fw, x, 6, a_f, a_s, 5.0)
    np.testing.assert_allclose(fw, [4.25, 0.0, 0.0, 0.2, 0.0, 0.0], atol=1e-12)
    # inside the band (|e| = 5 * 0.6 = 3 N along (3, 4, 0) / 5): the slow rate alone
    fw, x = np.array([10.0, 0.0, 0.0]), np.array([11.8, 2.4, 0.0])
    output_filter(fw, x, 3, a_f, a_s, 5.0)
    np.testing.assert_allclose(fw, [10.09, 0.12, 0.0], atol=1e-12)
    # no band: one first-order low-pass of all six
    fw = np.zeros(6)
    output_filter(fw, np.full(6, 10.0), 6, a_f, a_s, 0.0)
    np.testing.assert_allclose(fw, np.full(6, 2.0), atol=1e-12)


def test_output_filter_step_comes_within_the_band_at_the_fast_rate():
    """A 25 N step, 200 Hz, time constants 0.02 / 0.15 s, band 5 N: beyond the band
    the error decays at least as fast as exp(-t / 0.02 s) (t90 of the excess under
    50 ms); inside it as exp(-t / 0.15 s) (a 1 N wobble passes a third of itself
    at 4 Hz)."""
    h = 0.005
    a_f, a_s = 1 - np.exp(-h / 0.02), 1 - np.exp(-h / 0.15)
    fw, x = np.zeros(3), np.array([25.0, 0.0, 0.0])
    t_in = None
    for k in range(1, 200):
        output_filter(fw, x, 3, a_f, a_s, 5.0)
        if t_in is None and 25.0 - fw[0] <= 5.0 + 0.1 * 20.0:
            t_in = k * h
    assert t_in is not None and t_in <= 0.05
    assert 25.0 - fw[0] < 0.02  # 1 s later: 5 N exp(-0.95 / 0.15) = 0.009 N and the start's
    # a 1 N, 4 Hz wobble inside the band: the gain of a first-order low-pass at
    # 0.15 s, |1 / (1 + j w tau)| = 0.256
    fw = np.zeros(3)
    out = []
    for k in range(2000):
        output_filter(fw, np.array([np.sin(2 * np.pi * 4 * k * h), 0, 0]), 3, a_f, a_s, 5.0)
        out.append(fw[0])
    amp = np.abs(np.array(out[1000:])).max()
    assert amp == pytest.approx(1 / np.hypot(1, 2 * np.pi * 4 * 0.15), rel=0.05)


@pytest.mark.parametrize(
    "setting",
    [
        dict(force_band=-1.0),
        dict(force_band="5"),
        dict(force_slow_tau=-0.1),
        dict(force_filter_tau=True),
        dict(friction_velocity="end"),
    ],
    ids=[
        "force_band",
        "force_band_text",
        "force_slow_tau",
        "force_filter_tau",
        "friction_velocity",
    ],
)
def test_output_filter_and_friction_settings_are_checked(robot, setting):
    (name,) = setting
    with pytest.raises(ConfigError, match=name):
        ExternalForceObserver(robot, dt=0.005, **setting)
