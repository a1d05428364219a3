"""The degradation ladder: each rung's fault, action, timing and recovery, first on the
state machine alone (timings worked out by hand at 50 Hz), then with the shipped
controller driving a simulated Go1 through injected faults."""

from __future__ import annotations

import dataclasses
import itertools
import logging

import numpy as np
import pytest

from hybrid_hac.compliance import ControllerConfig, HybridController
from hybrid_hac.compliance.ladder import (
    DegradationLadder,
    LadderConfig,
    RateLimitedLog,
    Rung,
    gait_cycle,
)
from hybrid_hac.compliance.supervisor import Mode, Supervisor, SupervisorConfig
from hybrid_hac.errors import ConfigError
from hybrid_hac.estimation import ObserverConfig
from hybrid_hac.robot import load_robot, quat_to_rotmat_wxyz
from hybrid_hac.sim.driver import MujocoDriver

DT = 0.02


@pytest.fixture(scope="module")
def robot():
    return load_robot("go1")


def _drive(ladder, feed, t0=0.0, t1=10.0, joint_pos=None):
    """Step ``ladder`` at 50 Hz from t0 to t1 with ``feed(t) -> (feedable, substitute)``;
    returns ``{t: rung}`` (t rounded to 1 ms)."""
    out = {}
    for k in range(round((t1 - t0) / DT)):
        t = round(t0 + k * DT, 6)
        f, sub = feed(t)
        out[round(t, 3)] = ladder.step(t, f, sub, "test fault", joint_pos)
    return out


def test_a_long_fault_bridges_stops_sits_damps_and_stands_up_on_time(robot):
    """A trotting robot, bad data from 1.0 s to 3.0 s: BRIDGE 1.00-1.58 (0.6 s), STOP
    from 1.60 for 1.0 s, SIT from 2.60 for 1 s, DAMP at 3.60; the data good since 3.0, so
    STAND one step later (the 0.5 s dwell over) for 1.2 s and WALK again at 4.82."""
    ladder = DegradationLadder(robot)
    for q in _trot(np.arange(50)):
        ladder.walked(q)
    rungs = _drive(ladder, lambda t: (not 1.0 <= t < 3.0, False), t1=5.0)
    assert rungs[0.98] is Rung.WALK
    assert rungs[1.0] is Rung.BRIDGE and rungs[1.58] is Rung.BRIDGE
    assert rungs[1.6] is Rung.STOP and rungs[2.58] is Rung.STOP
    assert rungs[2.6] is Rung.SIT and rungs[3.58] is Rung.SIT
    assert rungs[3.6] is Rung.DAMP
    assert rungs[3.62] is Rung.STAND and rungs[4.8] is Rung.STAND
    assert rungs[4.82] is Rung.WALK
    assert [c.to_rung for c in ladder.changes] == [
        Rung.BRIDGE, Rung.STOP, Rung.SIT, Rung.DAMP, Rung.STAND, Rung.WALK
    ]  # fmt: skip


def _trot(k: np.ndarray, period: int = 25) -> np.ndarray:
    """(len(k), 12) a trot-like target sequence of integer ``period`` [steps]: each
    joint a sinusoid about the standing pose, the diagonal pairs in antiphase."""
    phase = np.array([0, 0, 0, np.pi, np.pi, np.pi, np.pi, np.pi, np.pi, 0, 0, 0])
    amp = np.tile([0.05, 0.3, 0.4], 4)
    stand = load_robot("go1").default_joint_pos
    return stand + amp * np.sin(2 * np.pi * np.asarray(k)[:, None] / period + phase)


def test_gait_cycle_finds_the_period_and_continues_it_in_phase():
    """50 steps of a 25-step trot: the cycle is the last 25 targets, and entry j is the
    target of step 50 + j (the sequence is exactly periodic); constant targets, an
    amplitude below the bound, noise and too short a window give no cycle."""
    q = _trot(np.arange(50))
    cyc = gait_cycle(q, 10, 40, min_correlation=0.5, min_amplitude=0.03)
    assert cyc is not None and cyc.shape == (25, 12)
    np.testing.assert_allclose(cyc, _trot(np.arange(50, 75)), atol=1e-12)
    # a 20-step gait among lags 10-40: its period (or a multiple) replays it in phase
    q20 = _trot(np.arange(50), period=20)
    cyc20 = gait_cycle(q20, 10, 40)
    assert len(cyc20) % 20 == 0
    np.testing.assert_allclose(cyc20[:20], _trot(np.arange(50, 70), period=20), atol=1e-12)
    # a gait clock's period is taken when it correlates as well as the best lag
    assert len(gait_cycle(q20, 10, 40, prefer_lag=20)) == 20
    q21 = _trot(np.arange(50), period=21)
    assert len(gait_cycle(q21, 10, 40, prefer_lag=20)) == 21  # not locked to the clock
    # the last two periods as they were (three do not fit in 50 steps: two)
    for periods in (2, 3):
        cyc2 = gait_cycle(q20, 10, 40, prefer_lag=20, periods=periods)
        np.testing.assert_array_equal(cyc2, q20[10:])
        np.testing.assert_allclose(cyc2, _trot(np.arange(50, 90), period=20), atol=1e-12)
    assert gait_cycle(np.tile(q[0], (50, 1)), 10, 40) is None
    small = q[0] + 0.01 * (q - q[0])  # 1 % of the trot: a robot standing still
    assert gait_cycle(small, 10, 40, min_amplitude=0.03) is None
    noise = np.random.default_rng(0).normal(0.0, 0.2, (50, 12))
    assert gait_cycle(noise, 10, 40, min_correlation=0.5) is None
    assert gait_cycle(q[:40], 10, 40) is None


def test_a_gait_bent_off_its_clock_still_replays_the_clocks_period():
    """A 20-step trot whose last 18 steps drift off the standing pose (0 to 1 rad on the
    hips and calves, a robot stepping against a push): no lag reaches the 0.5 bound (the
    best, the clock's 20, correlates at 0.37); with the gait clock and a floor of 0.2
    its last 20 targets are the cycle, without the clock or above the floor none is."""
    q = _trot(np.arange(50), period=20)
    q[32:] += np.tile([1.0, -0.5, 0.5], 4) * np.linspace(0.0, 1.0, 18)[:, None]
    assert gait_cycle(q, 10, 40, min_correlation=0.5, prefer_lag=20) is None
    cyc = gait_cycle(q, 10, 40, min_correlation=0.5, prefer_lag=20, prefer_correlation=0.2)
    np.testing.assert_array_equal(cyc, q[30:])
    assert gait_cycle(q, 10, 40, min_correlation=0.5, prefer_correlation=0.2) is None
    assert gait_cycle(q, 10, 40, 0.5, prefer_lag=20, prefer_correlation=0.4) is None
    noise = np.random.default_rng(0).normal(0.0, 0.2, (50, 12))
    assert gait_cycle(noise, 10, 40, 0.5, prefer_lag=20, prefer_correlation=0.2) is None


def test_a_closed_cycle_continues_a_drifting_gait_and_joins_itself_at_the_wrap():
    """A 20-step trot drifting by d = (0.1, -0.05, 0.05) rad per period on every leg (a
    gait widening under a push), 50 steps: ``close`` shifts entry j of the last period
    by d (1 - j / 20), so its first entry is the sequence's next target exactly
    (q_50 = q_30 + d) and the step at the wrap is the trot's own step from step 49 to
    50, where the plain cycle jumps back by d."""
    d = np.tile([0.1, -0.05, 0.05], 4)
    k = np.arange(70)
    q = _trot(k, period=20) + (k / 20.0)[:, None] * d
    plain = gait_cycle(q[:50], 10, 40, prefer_lag=20)
    closed = gait_cycle(q[:50], 10, 40, prefer_lag=20, close=True)
    assert len(plain) == len(closed) == 20
    np.testing.assert_allclose(closed[0], q[50], atol=1e-12)
    np.testing.assert_allclose(closed - plain, d * (1.0 - np.arange(20) / 20.0)[:, None])
    trot_step = _trot(np.array([50]), period=20)[0] - _trot(np.array([49]), period=20)[0]
    np.testing.assert_allclose(closed[0] - closed[-1], trot_step, atol=1e-12)
    np.testing.assert_allclose(plain[0] - plain[-1], trot_step - d + d / 20.0, atol=1e-12)
    # a periodic gait is left as it is
    q20 = _trot(np.arange(50), period=20)
    np.testing.assert_allclose(gait_cycle(q20, 10, 40, prefer_lag=20, close=True), q20[30:])


def test_the_bridge_replays_the_last_gait_cycle_then_the_stop_folds_it_into_sitting(robot):
    """A robot that walked a 25-step trot for 1 s: from the fault at t = 1.0 (step 50)
    the bridge gives the trot's own targets of steps 50..79 (in phase) at the walking
    gains; the STOP from 1.60 blends the continued trot into the sitting pose on a
    smoothstep over 1.0 s (halfway at 2.10); SIT starts at the sitting pose."""
    ladder = DegradationLadder(robot)
    for q in _trot(np.arange(50)):
        ladder.walked(q)
    expected = _trot(np.arange(50, 130))
    for k in range(50, 80):
        t = round(k * DT, 6)
        assert ladder.step(t, False, False, "test fault") is Rung.BRIDGE
        q, kp, kd = ladder.command(t)
        np.testing.assert_allclose(q, expected[k - 50], atol=1e-12)
        assert (kp == robot.kp).all() and (kd == robot.kd).all()
    assert "the gait cycle replayed" in ladder.changes[0].cause
    assert ladder.cycle.shape == (25, 12)
    assert ladder.step(1.6, False, False, "test fault") is Rung.STOP
    np.testing.assert_allclose(ladder.command(1.6)[0], expected[80 - 50], atol=1e-12)
    half = 0.5 * (expected[105 - 50] + ladder.sit_pose)
    np.testing.assert_allclose(ladder.command(2.1)[0], half, atol=1e-12)
    _drive(ladder, lambda t: (False, False), t0=1.62, t1=2.62)
    assert ladder.rung is Rung.SIT
    np.testing.assert_allclose(ladder.command(2.6)[0], ladder.sit_pose, atol=1e-12)


def test_without_a_gait_the_bridge_holds_and_hands_over_to_the_sit_down(robot):
    """A robot that was not stepping (targets held): no STOP; from t = 1.60 the
    sit-down moves the held targets to the sitting pose over sit_time = 1.0 s on a
    smoothstep (halfway at 2.10) at the sit-down's gains; DAMP at 2.60; with the data
    good again from 3.0, STAND at 3.50 (the 0.5 s dwell) and WALK at 4.70."""
    ladder = DegradationLadder(robot)
    start = robot.default_joint_pos + 0.2
    for _ in range(25):  # hold_window = 0.5 s of one posture
        ladder.walked(start)
    rungs = _drive(ladder, lambda t: (not 1.0 <= t < 3.0, False), t1=1.62)
    assert ladder.rung is Rung.SIT and ladder.cycle is None
    assert rungs[1.58] is Rung.BRIDGE and Rung.STOP not in rungs.values()
    assert "pose held" in ladder.changes[0].cause
    np.testing.assert_allclose(ladder.command(1.58)[0], start)
    q, kp, kd = ladder.command(1.6)
    np.testing.assert_allclose(q, start)
    cfg = ladder.config
    assert (kp == cfg.sit_kp).all() and (kd == cfg.sit_kd).all()
    np.testing.assert_allclose(ladder.command(2.1)[0], 0.5 * (start + ladder.sit_pose), atol=1e-12)
    rungs = _drive(ladder, lambda t: (not 1.0 <= t < 3.0, False), t0=1.62, t1=5.0)
    assert rungs[2.58] is Rung.SIT and rungs[2.6] is Rung.DAMP
    assert rungs[3.48] is Rung.DAMP and rungs[3.5] is Rung.STAND
    assert rungs[4.68] is Rung.STAND and rungs[4.7] is Rung.WALK


def test_the_held_pose_is_the_mean_of_the_last_targets_with_the_start_as_standing(robot):
    """hold_window = 0.5 s = 25 steps. 5 targets of stand + 0.2 walked after a start:
    the held pose is stand + 0.2 * 5 / 25 = stand + 0.04 (the policy's first actions are
    not a posture); 40 targets alternating stand + 0.1 and stand + 0.3: the last 25
    (13 of + 0.3, 12 of + 0.1) average to stand + (13 * 0.3 + 12 * 0.1) / 25 = + 0.204."""
    stand = robot.default_joint_pos
    ladder = DegradationLadder(robot)
    np.testing.assert_allclose(ladder.held_pose(), stand)
    for _ in range(5):
        ladder.walked(stand + 0.2)
    np.testing.assert_allclose(ladder.held_pose(), stand + 0.04)
    ladder.reset()
    for k in range(40):
        ladder.walked(stand + (0.3 if k % 2 else 0.1))
    np.testing.assert_allclose(ladder.held_pose(), stand + 0.204)
    last = DegradationLadder(robot, LadderConfig(hold_window=0.0))
    last.walked(stand + 0.1)
    last.walked(stand + 0.3)
    np.testing.assert_allclose(last.held_pose(), stand + 0.3)  # 0: the last targets


def test_a_fault_shorter_than_the_stop_walks_on_afresh(robot):
    """A trotting robot, 0.8 s of bad data: BRIDGE 1.00-1.58, STOP 1.60-1.78, WALK at
    1.80 with a fresh policy start (``fresh_start``); never SIT."""
    ladder = DegradationLadder(robot)
    for q in _trot(np.arange(50)):
        ladder.walked(q)
    starts = []
    for k in range(100):
        t = round(k * DT, 6)
        ladder.step(t, not 1.0 <= t < 1.8, False, "test fault")
        starts.append(ladder.fresh_start)
    rungs = [c.to_rung for c in ladder.changes]
    assert rungs == [Rung.BRIDGE, Rung.STOP, Rung.WALK]
    assert ladder.changes[-1].t == pytest.approx(1.8)
    assert [round(k * DT, 2) for k, s in enumerate(starts) if s] == [1.8]
    assert "of the stop" in ladder.changes[-1].cause


def test_the_sit_down_moves_the_targets_smoothly_to_the_sitting_pose(robot):
    """SIT: from the held pose (t = 1.60) to the sitting pose (t = 1.60 +
    sit_time) on a smoothstep (halfway at half time), at sit_kp / sit_kd; DAMP: no
    stiffness."""
    cfg = LadderConfig(stop_time=0.0)  # no stop: the sit-down from the walking targets
    ladder = DegradationLadder(robot, cfg)
    start = robot.default_joint_pos + 0.1
    for _ in range(25):  # a posture held for hold_window = 0.5 s
        ladder.walked(start)
    _drive(ladder, lambda t: (t < 1.0, False), t1=1.62)  # BRIDGE 1.00, SIT at 1.60
    assert ladder.rung is Rung.SIT
    q, kp, kd = ladder.command(1.6)
    np.testing.assert_allclose(q, start)
    np.testing.assert_allclose(ladder.command(1.6 + 0.5)[0], 0.5 * (start + ladder.sit_pose))
    np.testing.assert_allclose(ladder.command(1.6 + 1.0)[0], ladder.sit_pose)
    assert (kp == cfg.sit_kp).all() and (kd == cfg.sit_kd).all()
    # the sitting pose: hips as standing, thighs forward, calves folded short of the stop
    lower = robot.pin_model.lowerPositionLimit[robot.pin_joint_q_index]
    np.testing.assert_allclose(ladder.sit_pose[0::3], robot.default_joint_pos[0::3])
    np.testing.assert_allclose(ladder.sit_pose[1::3], robot.default_joint_pos[1::3] + 0.35)
    np.testing.assert_allclose(ladder.sit_pose[2::3], lower[2::3] + 0.2)
    _drive(ladder, lambda t: (False, False), t0=1.62, t1=2.7)
    assert ladder.rung is Rung.DAMP
    _, kp, kd = ladder.command(2.7)
    assert (kp == 0.0).all() and (kd == cfg.damp_kd).all()


def test_a_short_fault_is_bridged_and_the_policy_starts_afresh(robot):
    """60 ms of bad data on a robot that was not stepping: BRIDGE on the last walking
    targets at the walking gains, then WALK with a fresh policy start; never SIT."""
    ladder = DegradationLadder(robot)
    last = robot.default_joint_pos - 0.05
    ladder.walked(last)
    rungs = _drive(ladder, lambda t: (not 1.0 <= t < 1.06, False), t1=2.0)
    assert {r for r in rungs.values()} == {Rung.WALK, Rung.BRIDGE}
    assert rungs[1.04] is Rung.BRIDGE and rungs[1.06] is Rung.WALK
    np.testing.assert_array_equal(ladder.command(1.04)[0], last)
    assert "bridged" in ladder.changes[-1].cause


def test_a_second_fault_soon_after_a_bridge_replays_the_gait_in_phase(robot):
    """Faults in a burst: the replayed targets count as walked, so a fault 0.4 s after
    a 0.1 s bridge (too soon for a cycle of new targets alone) finds the trot again and
    continues it in phase (steps 75..); after a fold (STOP) the gait starts over and a
    fault soon after holds."""
    ladder = DegradationLadder(robot)
    trot = _trot(np.arange(200))
    for q in trot[:50]:
        ladder.walked(q)
    for k in range(50, 55):  # bridged: steps 50-54
        ladder.step(round(k * DT, 6), False, False, "first")
    ladder.step(1.1, True)
    assert ladder.fresh_start and ladder.rung is Rung.WALK
    for q in trot[55:75]:  # the policy walks on in phase
        ladder.walked(q)
    for k in range(75, 85):
        t = round(k * DT, 6)
        assert ladder.step(t, False, False, "second") is Rung.BRIDGE
        np.testing.assert_allclose(ladder.command(t)[0], trot[k], atol=1e-12)
    # a long fault: the fold, then data back during it -> the gait starts over
    for k in range(85, 120):
        ladder.step(round(k * DT, 6), False, False, "second")
    assert ladder.rung is Rung.STOP
    ladder.step(2.4, True)
    assert ladder.fresh_start and ladder.rung is Rung.WALK
    for q in trot[121:130]:
        ladder.walked(q)
    ladder.step(2.6, False, False, "third")
    assert ladder.rung is Rung.BRIDGE and ladder.cycle is None


def test_substitute_rates_while_the_gyro_is_bad(robot):
    ladder = DegradationLadder(robot)
    rungs = _drive(ladder, lambda t: (True, 1.0 <= t < 2.0), t1=3.0)
    assert rungs[0.98] is Rung.WALK and rungs[1.0] is Rung.SUBSTITUTE
    assert rungs[1.98] is Rung.SUBSTITUTE and rungs[2.0] is Rung.WALK


def test_a_relapse_while_standing_up_sits_down_from_where_the_targets_are(robot):
    ladder = DegradationLadder(robot)
    # bad 1.0-3.0, good 3.0-4.4 (SIT at 1.60, DAMP at 2.60, STAND at 3.50), bad again at 4.4
    _drive(ladder, lambda t: (not (1.0 <= t < 3.0 or t >= 4.4), False), t1=4.4)
    assert ladder.rung is Rung.STAND
    before = ladder.command(4.38)[0]
    ladder.step(4.4, False, False, "again")
    assert ladder.rung is Rung.SIT
    after = ladder.command(4.4)[0]
    assert np.abs(after - before).max() < 0.05  # continuous targets, no jump


def test_data_good_during_the_sit_down_do_not_cut_it_short(robot):
    ladder = DegradationLadder(robot)
    rungs = _drive(ladder, lambda t: (not 1.0 <= t < 2.0, False), t1=4.0)
    assert rungs[1.6] is Rung.SIT and rungs[2.58] is Rung.SIT and rungs[2.6] is Rung.DAMP
    assert rungs[2.62] is Rung.STAND  # good since 2.0 s: the dwell held at once


def test_ladder_settings_are_checked_naming_the_field():
    with pytest.raises(ConfigError, match=r"LadderConfig\.sit_time"):
        LadderConfig(sit_time=0.0)
    with pytest.raises(ConfigError, match=r"LadderConfig\.bridge_time"):
        LadderConfig(bridge_time=-1.0)
    with pytest.raises(ConfigError, match=r"LadderConfig\.max_changes"):
        LadderConfig(max_changes=0)
    with pytest.raises(ConfigError, match=r"LadderConfig\.stop_time"):
        LadderConfig(stop_time=-0.1)
    with pytest.raises(ConfigError, match=r"LadderConfig\.gait_period"):
        LadderConfig(gait_period=(0.5, 0.2))
    with pytest.raises(ConfigError, match=r"LadderConfig\.gait_period"):
        LadderConfig(gait_period=(0.2, 2.0))  # longer than the window
    with pytest.raises(ConfigError, match=r"LadderConfig\.gait_correlation"):
        LadderConfig(gait_correlation=1.5)
    with pytest.raises(ConfigError, match=r"LadderConfig\.replay_periods"):
        LadderConfig(replay_periods=0)
    with pytest.raises(ConfigError, match=r"LadderConfig\.close_cycle: expected true or false"):
        LadderConfig(close_cycle="False")  # a word, not a boolean
    with pytest.raises(ConfigError, match=r"DegradationLadder\.dt"):
        DegradationLadder(load_robot("go1"), dt=0.0)


def test_logs_are_rate_limited_with_counts(caplog):
    log = RateLimitedLog(logging.getLogger("hybrid_hac.test"), interval=1.0)
    with caplog.at_level(logging.WARNING, logger="hybrid_hac.test"):
        for k in range(50):  # 1 s of 50 Hz messages, then one more
            log.log(logging.WARNING, k * DT, "change %d", k)
        log.log(logging.WARNING, 1.0, "change %d", 50)
    lines = [r.getMessage() for r in caplog.records]
    assert lines == ["t=0.000 s: change 0", "t=1.000 s: change 50 (+49 not logged in the "
                     "previous 1 s)"]  # fmt: skip


def test_the_supervisors_mode_log_is_bounded():
    sup = Supervisor(SupervisorConfig(max_transitions=5, recovery_dwell=0.0))
    for k in range(40):  # a bad sample every other step: 40 changes
        sup.step(None, None, k % 2 == 1, True, None, k * DT)
    assert len(sup.transitions) == 5
    assert sup.transitions[-1].t == pytest.approx(39 * DT)


# ------------------------------------------------------------------ simulated Go1


def _controller(**changes):
    cfg = ControllerConfig(observer_substeps=4, inference="eager", **changes)
    return HybridController.from_pretrained("go1_low", "go1_high_b10", cfg, compliance="hybrid")


def _simulate(fault, t0, t1, seconds, vx=0.5, push=None, ctrl=None):
    """The shipped hybrid (or ``ctrl``) driving a Go1 at ``vx``, under a constant
    world-frame ``push`` (3,) [N] on the trunk when given; from t0 to t1 the samples get
    ``fault``: a field name (set to NaN) or ``"frozen"`` (the last good period again).
    Returns outputs, trunk heights [m], the trunk's vertical speed at the first trunk
    contact with the ground [m/s] (None without one), the driver."""
    ctrl = ctrl or _controller()
    drv = MujocoDriver(load_robot("go1"), substeps=4)
    trunk_geoms = set(np.flatnonzero(drv.model.geom_bodyid == drv.trunk))
    outs, z, touch = [], [], None
    frozen = None
    for k in range(round(seconds / ctrl.dt)):
        t = k * ctrl.dt
        if push is not None:
            drv.data.xfrc_applied[drv.trunk, 0:3] = push
        if t0 <= t < t1 and fault == "frozen" and frozen is not None:
            inter, s = frozen
            for _ in range(drv.substeps):
                vz = drv.data.qvel[drv.qvel_free + 2]
                drv.step()
                con = drv.data.contact
                if touch is None and any(
                    {con.geom1[i], con.geom2[i]} & trunk_geoms for i in range(drv.data.ncon)
                ):
                    touch = -vz
        else:
            *inter, s = drv.period()
            if t0 <= t < t1 and fault == "frozen":
                frozen = (inter, s)
            elif t0 <= t < t1:
                nan = np.full(np.shape(getattr(s, fault)), np.nan)
                s = dataclasses.replace(s, **{fault: nan})
                inter = [dataclasses.replace(x, **{fault: nan}) for x in inter]
        out = ctrl.step(s, np.array([vx, 0.0, 0.0]), inter)
        drv.apply(out)
        outs.append(out)
        z.append(drv.data.qpos[drv.qpos_free + 2])
    return outs, np.array(z), touch, drv


def _rungs_between(outs, t0, t1):
    return {o.rung for o in outs if t0 <= o.t < t1}


def test_walking_on_through_a_second_without_the_gyro():
    """Gyro NaN for 1 s at 0.5 m/s: the low level walks on body rates from the
    orientation (SUBSTITUTE, no compliance), the trunk stays up and advances, and
    compliance climbs back after the fault."""
    outs, z, _, drv = _simulate("gyro", 2.0, 3.0, 5.0)
    assert _rungs_between(outs, 2.0, 3.0) == {Rung.SUBSTITUTE}
    assert {o.mode for o in outs if 2.0 <= o.t < 3.0} <= {Mode.NO_COMPLIANCE}
    assert z.min() > 0.25
    assert _rungs_between(outs, 3.0, 5.0) == {Rung.WALK}
    assert outs[-1].mode is Mode.LEARNED
    assert drv.data.qpos[drv.qpos_free] > 1.5  # walked on: about 0.5 m/s for 5 s


def test_a_60_ms_joint_dropout_is_bridged_and_walking_resumes():
    outs, z, _, _ = _simulate("joint_pos", 2.0, 2.06, 4.0)
    assert _rungs_between(outs, 2.0, 2.06) == {Rung.BRIDGE}
    assert _rungs_between(outs, 2.06, 4.0) == {Rung.WALK}
    assert z.min() > 0.25 and outs[-1].mode is Mode.LEARNED


def test_a_frozen_stream_ends_in_a_controlled_sit_down_and_a_stand_up():
    """The stream frozen for 3 s while walking at 0.5 m/s: the gait replayed for 0.6 s,
    the stop's fold for 1.0 s, the sit-down (the trunk touches the ground at <= 0.5 m/s,
    or not at all), damping mode; when the stream returns, the stand-up after 0.5 s
    and walking again."""
    outs, z, touch, _ = _simulate("frozen", 2.0, 5.0, 9.0)
    changes = [(round(o.t, 2), o.rung) for a, o in itertools.pairwise(outs) if o.rung != a.rung]
    assert [r for _, r in changes] == [
        Rung.BRIDGE, Rung.STOP, Rung.SIT, Rung.DAMP, Rung.STAND, Rung.WALK
    ]  # fmt: skip
    t = dict((r, tt) for tt, r in changes)
    assert t[Rung.STOP] - t[Rung.BRIDGE] == pytest.approx(0.6, abs=0.021)
    assert t[Rung.SIT] - t[Rung.STOP] == pytest.approx(1.0, abs=0.021)
    assert t[Rung.DAMP] - t[Rung.SIT] == pytest.approx(1.0, abs=0.021)
    assert t[Rung.STAND] == pytest.approx(5.5, abs=0.021)  # 0.5 s after the stream is back
    assert t[Rung.WALK] - t[Rung.STAND] == pytest.approx(1.2, abs=0.021)
    assert touch is None or touch <= 0.5
    assert z[round(4.9 / 0.02)] < 0.12  # sat
    assert z[-1] > 0.25  # standing and walking again


def test_a_pushed_walking_robot_is_carried_through_a_frozen_stream():
    """Walking at 0.5 m/s under a constant 25 N push from the side (the law moving it
    sideways), the stream frozen for 0.6 s: the bridge replays the gait (a 2 s walk
    gives it its cycle), the policy restarts on the returning data, and compliance
    comes back without a step in the command (the residual handed over): the trunk
    stays up, and the robot keeps yielding to the push. (The ladder of commit 8ea6859,
    0.08 s of held targets then a stop in the standing pose, no transfer, the observer
    fed the repeated samples, let this robot fall.)"""
    ctrl = _controller()
    push = np.array([0.0, 25.0, 0.0])
    outs, z, _, drv = _simulate("frozen", 2.0, 2.6, 5.0, push=push, ctrl=ctrl)
    assert _rungs_between(outs, 2.02, 2.6) == {Rung.BRIDGE}  # 2.0: the last fresh period
    assert _rungs_between(outs, 2.6, 5.0) == {Rung.WALK}
    assert "the gait cycle replayed" in ctrl.ladder.changes[0].cause
    assert z.min() > 0.2
    after = [o for o in outs if o.t >= 2.6]
    changes = [(a, b) for a, b in itertools.pairwise(after) if a.mode != b.mode]
    assert {b.mode for _, b in changes} >= {Mode.NO_COMPLIANCE, Mode.ANALYTIC}
    for a, b in changes:  # no step in the command at a mode change
        assert np.abs(b.final_command - a.final_command).max() < 0.05
    # the observer skipped the repeated samples: it reads the push right after the return
    assert after[0].observer.force_world[1] == pytest.approx(25.0, abs=5.0)
    assert drv.data.qpos[drv.qpos_free + 1] > 1.0  # moved along the push


@pytest.mark.parametrize("t0", [1.95, 2.00])
@pytest.mark.parametrize("close", [True, False], ids=["closed", "plain"])
def test_a_drifting_gait_replayed_as_a_closed_cycle_carries_the_pushed_robot(t0, close):
    """The pushed walk above with the observer of the plant-mismatch recipe (interval
    friction, two-speed filter) and the replay alone (``model_bridge=False``), which
    bends this gait differently: at these fault
    starts the last 20-step cycle ends 0.5-0.6 rad from where it begins. Replayed
    closed (its drift removed) the robot is carried through; replayed as it was, the
    jump at each wrap tips it over (the trunk below 0.2 m)."""
    ladder = LadderConfig(close_cycle=close)
    observer = ObserverConfig(friction_velocity="interval", force_band=5.0)
    ctrl = _controller(ladder=ladder, observer=observer, model_bridge=False)
    push = np.array([0.0, 25.0, 0.0])
    _, z, _, _ = _simulate("frozen", t0, t0 + 0.6, t0 + 2.0, push=push, ctrl=ctrl)
    assert "the gait cycle replayed" in ctrl.ladder.changes[0].cause
    assert bool(z.min() > 0.2) == close


@pytest.mark.parametrize("t0", [1.90, 2.10, 2.25])
def test_the_observer_reads_the_push_as_soon_as_a_frozen_stream_returns(t0):
    """The case above with the fault started at other points of the gait: the stance
    legs after the return are not those before it, so the restarted observer starts
    its contact state over as unknown, and its velocity filter keeps the velocity from
    before the gap rather than trust a foot touching down. Its first estimate after
    the return, and every healthy one in the 0.2 s after it, read the 25 N push.
    (With the stance of before the gap, the first estimates read -210, -118 and
    -433 N at these fault starts, and the first healthy ones were off by up to 86 N.)"""
    push = np.array([0.0, 25.0, 0.0])
    outs, _, _, _ = _simulate("frozen", t0, t0 + 0.6, t0 + 0.9, push=push)
    after = [o for o in outs if t0 + 0.6 - 1e-9 <= o.t < t0 + 0.8]
    assert after[0].observer.force_world[1] == pytest.approx(25.0, abs=8.0)
    healthy = [o.observer.force_world[1] for o in after if o.observer.healthy]
    assert len(healthy) >= 5
    assert np.abs(np.array(healthy) - 25.0).max() < 12.0


@pytest.mark.parametrize("angle", [45.0, 90.0])
def test_a_robot_started_into_a_frozen_stream_under_a_push_sits_down_upright(angle):
    """A controller started on a standing Go1 under a 20 N horizontal push, the stream
    frozen after its first period: the ladder holds about the standing pose (not the
    policy's first targets), sits down and damps, the trunk upright. (Holding the first targets,
    the robot rolled over in the sit-down under 15 N from these directions.)"""
    a = np.radians(angle)
    push = 20.0 * np.array([np.cos(a), np.sin(a), 0.0])
    outs, z, touch, drv = _simulate("frozen", 0.02, 10.0, 3.0, vx=0.0, push=push)
    assert _rung_changes(outs) == [Rung.BRIDGE, Rung.SIT, Rung.DAMP]
    up = quat_to_rotmat_wxyz(drv.data.qpos[drv.qpos_free + 3 : drv.qpos_free + 7])[2, 2]
    assert up > 0.95 and z[-1] < 0.1
    assert touch is None or touch <= 0.5


def _rung_changes(outs):
    return [b.rung for a, b in itertools.pairwise(outs) if a.rung != b.rung]


def test_rates_from_the_orientation_track_the_gyro(robot):
    """On a walking robot the body rates from consecutive orientations (20 ms apart)
    agree with the gyro to within 0.3 rad/s RMS (the gyro is instantaneous, the
    difference a mean over the period)."""
    ctrl = _controller()
    drv = MujocoDriver(robot, substeps=4)
    err = []
    for k in range(150):
        *inter, s = drv.period()
        if k > 50:
            err.append(ctrl._rates_from_orientation(s, ctrl.t) - np.asarray(s.gyro))
        out = ctrl.step(s, np.array([0.5, 0.0, 0.0]), inter)
        drv.apply(out)
    rms = float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))
    assert rms < 0.3, rms


def test_the_model_bridge_walks_the_policy_on_the_prediction_through_lost_joints():
    """Joints NaN for 0.6 s on a Go1 walking at 1 m/s under a 25 N push from the side
    (``model_bridge=True``): the bridge's targets are the policy's, at zero command, on
    the robot's model carried on from the last good sample (the orientation from the
    IMU, which still reads); the trunk stays up and walking resumes with the data."""
    ctrl = _controller(model_bridge=True)
    drv = MujocoDriver(load_robot("go1"), substeps=4)
    push = np.array([0.0, 25.0, 0.0])
    errors, outs, z, vx = [], [], [], []
    for k in range(round(4.0 / ctrl.dt)):
        t = k * ctrl.dt
        drv.data.xfrc_applied[drv.trunk, 0:3] = push
        *inter, s = drv.period()
        truth = s.joint_pos
        if 2.0 <= t < 2.6:
            nan = np.full(12, np.nan)
            s = dataclasses.replace(s, joint_pos=nan, joint_vel=nan)
            inter = [dataclasses.replace(x, joint_pos=nan, joint_vel=nan) for x in inter]
        out = ctrl.step(s, np.array([1.0, 0.0, 0.0]), inter)
        drv.apply(out)
        if 2.0 <= t < 2.6:
            assert out.rung is Rung.BRIDGE and "the policy on the model's prediction" in out.reason
            errors.append(np.abs(ctrl.q_prev - truth).max())  # the joints the policy read
        outs.append(out)
        z.append(drv.data.qpos[drv.qpos_free + 2])
        vx.append(drv.data.qvel[drv.qvel_free])
    # The prediction holds the joints to 0.05-0.1 rad for about 0.2 s (a step of the
    # trot), then drifts by up to 0.4 rad as its feet touch down at other times.
    errors = np.array(errors)
    assert np.max(errors[:9]) < 0.1 and np.max(errors) < 0.45, np.round(errors, 3)
    # At zero command the robot, at 1 m/s when the joints were lost, stops (its
    # forward speed below 0.3 m/s at the end of the bridge) and stays up.
    assert vx[round(2.0 / ctrl.dt)] > 0.8 and vx[round(2.58 / ctrl.dt)] < 0.3
    assert min(z) > 0.22
    assert _rungs_between(outs, 2.6, 4.0) == {Rung.WALK}


@pytest.mark.parametrize("blind", [True, False])
def test_a_frozen_stream_is_bridged_blind_on_the_model_or_handed_to_the_replay(blind):
    """A 0.6 s frozen stream on a Go1 walking at 0.5 m/s: with ``blind_bridge`` (the
    default) the policy walks the bridge on the prediction alone; without it the
    ladder replays the gait cycle (the prediction keeps the joints-only faults)."""
    ctrl = _controller(blind_bridge=blind)
    outs, z, _, _ = _simulate("frozen", 2.0, 2.6, 3.5, ctrl=ctrl)
    bridge = [o for o in outs if o.rung is Rung.BRIDGE]
    assert len(bridge) >= 25 and z.min() > 0.22
    on_model = ["the policy on the model's prediction" in o.reason for o in bridge]
    assert all(on_model) if blind else not any(on_model)
    assert _rungs_between(outs, 2.62, 3.5) == {Rung.WALK}
