"""The compiled engine of ExternalForceObserver against the NumPy reference, sample by sample.

Both engines take the same samples (recorded once from MuJoCo) and must give the same
estimate on every path of ``update``: the standing robot under pushes, legs stepping
(contacts that change, the velocity filter's gate), both quadratures (200 Hz left
rule, 50 Hz trapezoid), dropped samples and a gap long enough to restart, contact
flags from foot sensors, a joint held at its limit (the split holds, then leaves the
joint's row out), a diverging estimate, and a reset in the middle.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation import ExternalForceObserver
from hybrid_hac.estimation.compiled_observer import HAVE_NUMBA
from hybrid_hac.robot import load_robot
from hybrid_hac.robot_params import RobotParams
from hybrid_hac.sim.sampling import step_and_sample

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")

FIELDS = (
    "force_world",
    "force_body",
    "torque_world",
    "torque_body",
    "foot_forces_world",
    "base_velocity_world",
    "residual",
)
TOL = 1e-8  # relative to 1 + the field's largest value: rounding (the kernels sum in
# another order than BLAS; a diverged estimate reaches 1e7 N)


@pytest.fixture(scope="module")
def robot():
    return load_robot("go1")


def _record(robot, seconds: float, stepping: bool, seed: int = 0):
    """Samples of the Go1 under PD (200 Hz), pushed by a varying trunk force; with
    ``stepping`` the diagonal leg pairs lift in turn (the calf target swings)."""
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    rng = np.random.default_rng(seed)
    trunk = robot.mujoco_layout.trunk_body
    out = []
    for k in range(round(seconds / m.opt.timestep)):
        t = k * m.opt.timestep
        target = robot.default_joint_pos.copy()
        if stepping and t > 0.5:
            phase = np.sin(2 * np.pi * 2.0 * t)
            lift = 0.5 * np.array([max(phase, 0), max(-phase, 0), max(-phase, 0), max(phase, 0)])
            target[2::3] -= lift  # calf joints of FR, FL, RR, RL
        d.ctrl[:] = target
        d.xfrc_applied[trunk, :3] = (20.0 * (t > 1.0), 10.0 * np.sin(3 * t), 0.0)
        s = step_and_sample(robot, m, d, timestamp=t)
        out.append(
            dataclasses.replace(
                s,
                joint_vel=s.joint_vel + rng.uniform(-0.05, 0.05, 12),
                accel=s.accel + rng.uniform(-0.2, 0.2, 3),
            )
        )
    return out


@pytest.fixture(scope="module")
def standing(robot):
    return _record(robot, 2.0, stepping=False)


@pytest.fixture(scope="module")
def stepping(robot):
    return _record(robot, 2.5, stepping=True, seed=1)


def _compare(robot, samples, dt=0.005, every=1, edit=None, **kw):
    """Feed both engines; assert equal estimates; return ``healthy`` per sample fed
    (a bool array, both engines agree on it)."""
    fast = ExternalForceObserver(robot, dt=dt, engine="compiled", **kw)
    ref = ExternalForceObserver(robot, dt=dt, engine="numpy", **kw)
    assert (fast.engine, ref.engine) == ("compiled", "numpy")
    healthy = []
    for k, s in enumerate(samples[::every]):
        if edit is not None:
            s = edit(k, s, (fast, ref))
            if s is None:
                continue
        a, b = fast.update(s), ref.update(s)
        assert a.healthy == b.healthy and a.problems == b.problems, (k, a.problems, b.problems)
        np.testing.assert_array_equal(a.contacts, b.contacts, err_msg=f"sample {k}")
        for f in FIELDS:
            x, y = getattr(a, f), getattr(b, f)
            err = float(np.abs(x - y).max()) / (1.0 + float(np.abs(y).max()))
            assert err <= TOL, (k, f, err)
        healthy.append(a.healthy)
    return np.array(healthy)


def test_standing_under_pushes(robot, standing):
    healthy = _compare(robot, standing)
    assert healthy.sum() > 0.9 * len(standing)


def test_stepping_legs_change_contacts(robot, stepping):
    ref = ExternalForceObserver(robot, dt=0.005, engine="numpy")
    n_changes = 0
    prev = None
    for s in stepping:
        c = ref.update(s).contacts
        n_changes += prev is not None and bool((c != prev).any())
        prev = c
    assert n_changes >= 8  # the recording does exercise the contact hysteresis
    _compare(robot, stepping)


def test_policy_rate_trapezoid(robot, stepping):
    obs = ExternalForceObserver(robot, dt=0.02)
    assert obs.quadrature == "trapezoid"
    _compare(robot, stepping, dt=0.02, every=4)


def test_dropped_samples_and_a_restart(robot, stepping):
    def edit(k, s, _):
        if k % 97 in (5, 6):  # two dropped samples: one longer interval
            return dataclasses.replace(s, joint_torque=np.full(12, np.nan))
        if 300 <= k < 330:  # 0.15 s without a good sample: past max_gap, a restart
            return dataclasses.replace(s, quat_wxyz=np.array([2.0, 0.0, 0.0, 0.0]))
        return s

    healthy = _compare(robot, stepping, edit=edit, strict=False)
    k = np.arange(len(healthy))
    dropped = np.isin(k % 97, (5, 6)) | ((k >= 300) & (k < 330))
    assert not healthy[dropped].any()  # a bad sample is never passed on as healthy
    assert healthy[(k >= 100) & (k < 300) & ~dropped].all()  # a short gap is bridged
    assert not healthy[330:340].any()  # the restart settles first
    assert healthy[(k >= 450) & ~dropped].all()  # then healthy again


def test_contact_flags(robot, stepping):
    def edit(k, s, _):
        # Flags of a simple stance detector: the feet with the foot lower than 2 cm
        # above the lowest one; here simply alternate every 0.25 s (what the flags say
        # is the user's truth, right or wrong).
        flags = np.array([True, False, False, True]) if (k // 50) % 2 else np.ones(4, bool)
        return dataclasses.replace(s, contacts=flags)

    _compare(robot, stepping, edit=edit)


def test_joint_held_at_its_limit(robot, standing):
    high = robot.pin_model.upperPositionLimit[robot.pin_joint_q_index]

    def edit(k, s, _):
        if 100 <= k < 110 or 200 <= k < 320:  # a short touch (held), then 0.6 s (rows out)
            jp = s.joint_pos.copy()
            jp[4] = high[4] + 0.005  # FL thigh past its stop
            return dataclasses.replace(s, joint_pos=jp)
        return s

    _compare(robot, standing, edit=edit)


def test_divergence_and_reset(robot, standing):
    def edit(k, s, observers):
        if k == 150:
            return dataclasses.replace(s, joint_torque=np.full(12, 1e7))  # diverges
        if k == 250:
            for o in observers:
                o.reset()
        return s

    healthy = _compare(robot, standing, edit=edit, strict=False)
    assert healthy[140:150].all()
    assert not healthy[150:160].all()  # the diverged sample is not passed on as healthy
    assert not healthy[250]  # the reset starts over (settling)
    assert healthy[-20:].all()


@pytest.mark.parametrize("trunk_wrench", ["force", "wrench"])
def test_both_trunk_models(robot, stepping, trunk_wrench):
    """A force at the centre of mass (15 unknowns) and a force and torque (18)."""
    healthy = _compare(robot, stepping, trunk_wrench=trunk_wrench)
    assert healthy[-200:].all()
    obs = ExternalForceObserver(robot, dt=0.005, trunk_wrench=trunk_wrench)
    est = [obs.update(s) for s in stepping][-1]
    if trunk_wrench == "force":
        assert not est.torque_world.any()
    else:
        assert np.abs(est.torque_world).max() > 0.0


@pytest.mark.parametrize("every", [1, 4], ids=["200Hz", "50Hz"])
def test_two_speed_output_filter(robot, stepping, every):
    """The two-speed output filter (``force_band``) and the interval friction of a
    damped, rubbing model, at the nominal period and with 20 ms samples."""
    damped = load_robot("go1", RobotParams(joint_damping=(1.5,) * 12, joint_friction=(0.4,) * 12))
    kw = dict(force_band=5.0, force_slow_tau=0.15, friction_velocity="interval")
    healthy = _compare(damped, stepping, dt=0.005 * every, every=every, **kw)
    assert healthy[-100:].all()


def test_a_velocity_prior_set_after_a_gap(robot, stepping):
    """``set_velocity`` at the end of a 0.15 s gap (a restart): both engines take it as
    the velocity filter's estimate alike, and the first estimate after the gap starts
    from it (the legs then pull it in at the filter's rate)."""
    prior = np.array([0.6, -0.3, 0.0])

    def edit(k, s, observers):
        if 300 <= k < 330:
            return dataclasses.replace(s, joint_vel=np.full(12, np.nan))
        if k == 330:
            for o in observers:
                o.set_velocity(prior)
        return s

    _compare(robot, stepping, edit=edit, strict=False)
    obs = ExternalForceObserver(robot, dt=0.005, strict=False)
    plain = ExternalForceObserver(robot, dt=0.005, strict=False)
    for k, s in enumerate(stepping[:331]):
        s = edit(k, s, (obs,))
        a, b = obs.update(s), plain.update(s)
    assert np.abs(a.base_velocity_world[:2] - prior[:2]).max() < 0.15
    # without it: the velocity of before the gap, about 0.35 m/s from the prior
    assert np.abs(b.base_velocity_world[:2] - prior[:2]).max() > 0.3
    obs.set_velocity([np.nan, 0.0, 0.0])  # ignored
    with pytest.raises(InputError, match=r"velocity_world: expected shape \(3,\)"):
        obs.set_velocity(np.zeros(2))


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_consume_leaves_the_estimate_update_would_give(robot, stepping, engine):
    """``consume`` (the samples between two control steps) then ``update`` returns,
    bit for bit, what ``update`` of every sample returns, through bad samples (their
    unhealthy estimate repeats the last good one's values), a gap that restarts, a
    diverged estimate and a reset."""

    def edit(k, s):
        if k % 97 in (5, 6, 7):  # a bad sample right after a consumed one
            return dataclasses.replace(s, joint_torque=np.full(12, np.nan))
        if 300 <= k < 330:  # past max_gap: a restart with a consumed estimate pending
            return dataclasses.replace(s, quat_wxyz=np.array([2.0, 0.0, 0.0, 0.0]))
        if k == 401:  # diverges on a consumed sample
            return dataclasses.replace(s, joint_torque=np.full(12, 1e7))
        return s

    every = ExternalForceObserver(robot, dt=0.005, engine=engine, strict=False)
    some = ExternalForceObserver(robot, dt=0.005, engine=engine, strict=False)
    compared = 0
    for k, s in enumerate(stepping):
        s = edit(k, s)
        if k == 450:
            every.reset()
            some.reset()
        a = every.update(s)
        if k % 4 != 3 and k % 97 not in (5, 6, 7):
            assert some.consume(s) is None
            continue
        b = some.update(s)
        assert (a.healthy, a.problems) == (b.healthy, b.problems), k
        np.testing.assert_array_equal(a.contacts, b.contacts)
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f"{k} {f}")
        compared += 1
    assert compared > len(stepping) // 4


def test_engine_choice_errors_name_the_reason(robot):
    with pytest.raises(ConfigError, match="engine"):
        ExternalForceObserver(robot, dt=0.005, engine="fortran")
    with pytest.raises(ConfigError, match="split='residual'"):
        ExternalForceObserver(robot, dt=0.005, split="residual", engine="compiled")
    assert ExternalForceObserver(robot, dt=0.005, split="residual").engine == "numpy"
    assert ExternalForceObserver(robot, dt=0.005).engine == "compiled"


def test_without_numba_the_reference_runs(robot, monkeypatch):
    from hybrid_hac.estimation import compiled_observer

    monkeypatch.setattr(compiled_observer, "HAVE_NUMBA", False)
    assert ExternalForceObserver(robot, dt=0.005).engine == "numpy"
    with pytest.raises(ConfigError, match="numba is not installed"):
        ExternalForceObserver(robot, dt=0.005, engine="compiled")


def test_the_state_is_one_arena_of_views_in_the_kernels_order(robot):
    """Every state array is a view of the one arena the kernels receive, at the offset
    its K_* constant names, and writing through the attribute is what a kernel reads."""
    from hybrid_hac.estimation import compiled_observer as co

    obs = ExternalForceObserver(robot, dt=0.005)
    core = obs._core
    for k, (name, _shape) in enumerate(co.ARENA):
        const = "K_RESIDUAL" if name == "r" else f"K_{name.upper()}"
        assert getattr(co, const) == k, const
        view = getattr(core, name)
        assert np.shares_memory(view, core.arena), name
        assert view.ctypes.data == core.arena.ctypes.data + 8 * int(core.L[k]), name
    nq, nv = robot.pin_model.nq, robot.pin_model.nv
    assert core.arena.size == sum(int(np.prod(s)) for s in co.arena_shapes(nq, nv, obs.qp.n))
    assert core.p[co.P_N] == obs.qp.n
    np.testing.assert_array_equal(core.R_prev, np.eye(3))
    assert np.isinf(core.leg_std).all() and (core.I[co.I_Q] == obs._idx_q).all()
