"""HybridController: fault injection, fallback and recovery, shapes; export parity."""

from __future__ import annotations

import dataclasses
import logging

import mujoco
import numpy as np
import pytest
import torch

from hybrid_hac.compliance.admittance import AdmittanceLaw
from hybrid_hac.compliance.controller import ControllerConfig, HybridController
from hybrid_hac.compliance.ladder import Rung
from hybrid_hac.compliance.residual_policy import HighLevelActorCritic, HighLevelConfig
from hybrid_hac.compliance.supervisor import Mode, SupervisorConfig
from hybrid_hac.errors import CheckpointError, ConfigError, InputError
from hybrid_hac.policy.checkpoint import resolve_checkpoint
from hybrid_hac.policy.layouts import high_level_layout
from hybrid_hac.rl.train import LowLevelConfig, build_actor_critic
from hybrid_hac.robot import load_robot
from hybrid_hac.sim.sampling import sample_from_mujoco

DT = 0.02


@pytest.fixture(scope="module")
def robot():
    return load_robot("go1")


@pytest.fixture(scope="module")
def stream(robot):
    """4 s of samples at 50 Hz from the standing Go1 in MuJoCo (PD at the default pose)."""
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    for _ in range(200):
        mujoco.mj_step(m, d)
    out = []
    rng = np.random.default_rng(0)
    for k in range(200):
        d.ctrl[:] = robot.default_joint_pos + rng.normal(scale=0.01, size=12)
        for _ in range(4):
            mujoco.mj_step(m, d)
        out.append(sample_from_mujoco(robot, d, timestamp=k * DT))
    return out


def _controller(robot, with_high=True, **changes):
    torch.manual_seed(0)
    low = build_actor_critic(LowLevelConfig(), (71, 192, 10, 12))
    # The random force head reads zero, as the observer does for the standing robot.
    with torch.no_grad():
        last = [mod for mod in low.force_head.modules() if isinstance(mod, torch.nn.Linear)][-1]
        last.weight.zero_()
        last.bias.zero_()
    high = None
    if with_high:
        lay = high_level_layout(low.latent_size)
        high = HighLevelActorCritic(HighLevelConfig(obs_dim=lay.size, critic_obs_dim=10))
    cfg = ControllerConfig(supervisor=SupervisorConfig(max_identical_samples=None), **changes)
    return HybridController(robot, low, high, cfg)


def _run(ctrl, samples, command=(0.5, 0.0, 0.0)):
    return [ctrl.step(s, np.asarray(command)) for s in samples]


def test_nominal_stream_reaches_learned_and_outputs_targets(robot, stream):
    ctrl = _controller(robot)
    outs = _run(ctrl, stream[:60])
    assert outs[0].mode is Mode.NO_COMPLIANCE  # warm-up
    assert outs[-1].mode is Mode.LEARNED
    o = outs[-1]
    assert o.joint_targets.shape == (12,) and np.all(np.isfinite(o.joint_targets))
    np.testing.assert_allclose(o.final_command, o.command + o.residual)
    np.testing.assert_allclose(o.joint_targets, robot.default_joint_pos + 0.25 * o.action)
    # The model-based observer reads about zero on the standing robot.
    assert np.linalg.norm(o.observer.force_world[:2]) < 5.0


# What each bad field leaves: the policy's inputs (joints, orientation) -> the bridge
# (the last gait cycle replayed, or the held pose), the policies not fed (SAFE); the
# gyro -> walking on rates from the orientation; the accelerometer or the torques (the
# observer's alone) -> walking; either way without compliance.
_LADDER = {
    "joint_pos": (Mode.SAFE, Rung.BRIDGE),
    "joint_vel": (Mode.SAFE, Rung.BRIDGE),
    "quat_wxyz": (Mode.SAFE, Rung.BRIDGE),
    "gyro": (Mode.NO_COMPLIANCE, Rung.SUBSTITUTE),
    "accel": (Mode.NO_COMPLIANCE, Rung.WALK),
    "joint_torque": (Mode.NO_COMPLIANCE, Rung.WALK),
}


@pytest.mark.parametrize("model_bridge", [True, False], ids=["model", "replay"])
@pytest.mark.parametrize("field", list(_LADDER))
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_or_inf_in_each_field_leaves_learned_at_once_and_recovers(
    robot, stream, field, bad, model_bridge
):
    ctrl = _controller(robot, model_bridge=model_bridge)
    outs = _run(ctrl, stream[:60])
    assert ctrl.supervisor.mode is Mode.LEARNED
    s = stream[60]
    arr = np.array(getattr(s, field), dtype=float)
    arr[0] = bad
    out = ctrl.step(dataclasses.replace(s, **{field: arr}), np.array([0.5, 0, 0]))
    assert (out.mode, out.rung) == _LADDER[field]
    assert np.all(np.isfinite(out.joint_targets)) and out.kd[0] == robot.kd
    if out.rung is Rung.BRIDGE and model_bridge:  # the policy on the prediction
        assert out.reason.endswith("the policy on the model's prediction")
        assert "the policy on the robot's model" in ctrl.ladder.changes[-1].cause
    elif out.rung is Rung.BRIDGE:  # the gait one cycle ago (in phase), or the held pose
        cycle = ctrl.ladder.cycle
        if cycle is None:  # the mean targets of the last hold_window = 0.5 s (25 steps)
            expected = np.mean([o.joint_targets for o in outs[-25:]], axis=0)
            np.testing.assert_allclose(out.joint_targets, expected, rtol=0, atol=1e-12)
        else:
            np.testing.assert_array_equal(out.joint_targets, outs[-len(cycle)].joint_targets)
    # Recovery after the fault clears, only after the recovery dwell (0.5 s = 25 steps).
    modes = [o.mode for o in _run(ctrl, stream[61:100])]
    first = modes.index(Mode.LEARNED)
    # 0.5 s of clean samples (the first clean sample counts; after a bridge the learned
    # estimate, from the previous step's latent, exists one step later)
    assert 24 <= first <= 26
    assert all(m is not Mode.LEARNED for m in modes[:first])


def test_frozen_stream_leaves_learned_within_one_step_bridges_stops_then_sits(robot, stream):
    """A stream whose timestamp stops on a robot that stands (no gait to replay): the
    held pose bridges it for 0.6 s (30 steps at 50 Hz), then the sit-down (1.0 s, 50
    steps), then damping; the ladder's log names the cause."""
    ctrl = _controller(robot)
    _run(ctrl, stream[:60])
    frozen = stream[59]
    outs = [ctrl.step(frozen, np.array([0.5, 0, 0])) for _ in range(85)]
    assert all(o.mode is Mode.SAFE for o in outs)
    assert [o.rung for o in outs[:81]] == [Rung.BRIDGE] * 30 + [Rung.SIT] * 50 + [Rung.DAMP]
    # while the ladder drives, no residual is applied; sitting down clears the transfer
    assert all(not o.residual.any() for o in outs)
    assert not ctrl.transfer.offset.any() and ctrl.transfer._mode is None
    causes = [c.cause for c in ctrl.ladder.changes]
    assert "timestamp did not advance" in causes[0] and "pose held" in causes[0]
    assert "for 0.6 s" in causes[1] and causes[2] == "sat down"


def test_after_a_bridge_the_policy_restarts_on_the_last_targets_and_its_clock_runs_on(
    robot, stream
):
    """NaN joints for 5 steps (the bridge), then good data: the policy's history is
    refilled from the first good sample, whose previous action is the one of the
    bridge's last targets, ``(q* - q_default) / action_scale``, and its gait clock ran
    on through the bridge (66 steps after 60 + 5 + 1), so its phase matches the
    replayed gait's; after a sit-down and stand-up the clock starts over."""
    ctrl = _controller(robot)
    _run(ctrl, stream[:60])
    bridged = []
    for s in stream[60:65]:
        bad = dataclasses.replace(s, joint_pos=np.full(12, np.nan))
        bridged.append(ctrl.step(bad, np.array([0.5, 0, 0])))
    assert {o.rung for o in bridged} == {Rung.BRIDGE}
    out = ctrl.step(stream[65], np.array([0.5, 0, 0]))
    assert out.rung is Rung.WALK and ctrl.ladder.fresh_start
    assert ctrl.clock_steps == 66 and ctrl.steps == 1
    lay = ctrl.layout
    expected = (bridged[-1].joint_targets - robot.default_joint_pos) / ctrl.deploy.action_scale
    np.testing.assert_allclose(ctrl.history[0, lay.slice("last_action")], expected, rtol=1e-6)
    phase = 2 * np.pi * ctrl.deploy.clock_frequency * 65 * ctrl.dt
    clock = ctrl.history[-1, lay.slice("clock")]
    np.testing.assert_allclose(sorted(clock), sorted([np.sin(phase), np.cos(phase)]), atol=1e-5)
    # a long fault: sit-down, damping, stand-up -> the clock starts over
    frozen = stream[65]
    for _ in range(130):  # 0.6 s bridge + 1 s sit + dwell
        ctrl.step(frozen, np.array([0.5, 0, 0]))
    outs = _run(ctrl, stream[66:200])
    stood = [k for k, o in enumerate(outs) if o.rung is Rung.WALK]
    assert stood, [o.rung for o in outs][-5:]
    assert ctrl.clock_steps == len(outs) - stood[0]


def test_learned_estimate_drifting_20N_away_falls_back_to_analytic(robot, stream):
    ctrl = _controller(robot)
    _run(ctrl, stream[:60])
    original = ctrl._infer_low
    drift = {"f": 0.0}

    def drifting(history):
        action, f_body, v_body, latent = original(history)
        return action, f_body + np.array([drift["f"], 0.0, 0.0]), v_body, latent

    ctrl._infer_low = drifting
    modes = []
    for k, s in enumerate(stream[60:100]):
        drift["f"] = 1.0 * k  # 1 N per step: 20 N after 20 steps
        modes.append(ctrl.step(s, np.array([0.5, 0, 0])).mode)
    # The learned estimate used at step k comes from step k-1 (l_{t-1}); the dwell
    # (0.1 s) after crossing 10 N or the 20 N immediate rule, whichever first.
    first = modes.index(Mode.ANALYTIC)
    assert first <= 21
    assert all(m is Mode.LEARNED for m in modes[:10])
    assert ctrl.supervisor.transitions[-1].cause.startswith("estimators disagree")


def test_policy_output_nan_leaves_learned_in_the_same_step(robot, stream):
    ctrl = _controller(robot)
    _run(ctrl, stream[:60])
    ctrl._infer_high = lambda obs: np.full(3, np.nan)
    out = ctrl.step(stream[60], np.array([0.5, 0, 0]))
    assert out.mode is Mode.ANALYTIC
    assert np.all(np.isfinite(out.residual)) and np.all(np.isfinite(out.joint_targets))


def test_analytic_mode_applies_the_law_to_the_observer_force(robot, stream):
    ctrl = _controller(robot, with_high=False)  # no learned policy: ANALYTIC is the best
    outs = _run(ctrl, stream[:60])
    o = outs[-1]
    assert o.mode is Mode.ANALYTIC
    np.testing.assert_allclose(o.residual, ctrl.law.correction(o.observer.force_body))
    ctrl.set_impedance(alpha=10.0, beta=30.0)
    assert ctrl.law.slope == pytest.approx(1 / 30)


def test_an_unknown_inference_mode_is_named(robot):
    ctrl = _controller(robot, with_high=False)
    with pytest.raises(ConfigError, match=r"inference: expected one of .*'onnx'.*got 'tensorrt'"):
        HybridController(robot, ctrl.low, None, ControllerConfig(inference="tensorrt"))


@pytest.mark.parametrize("name", ["model_bridge", "blind_bridge"])
def test_a_bridge_setting_that_is_not_a_boolean_is_named(robot, name):
    ctrl = _controller(robot, with_high=False)
    with pytest.raises(ConfigError, match=f"{name}: expected true or false, got 'yes'"):
        HybridController(robot, ctrl.low, None, ControllerConfig(**{name: "yes"}))


def test_jit_and_eager_inference_agree(robot, stream):
    ctrl = _controller(robot)
    eager = HybridController(
        robot,
        ctrl.low,
        ctrl.high,
        ControllerConfig(inference="eager", supervisor=ctrl.config.supervisor),
    )
    outs_j = _run(ctrl, stream[:40])
    outs_e = _run(eager, stream[:40])
    for a, b in zip(outs_j, outs_e):
        np.testing.assert_allclose(a.joint_targets, b.joint_targets, atol=1e-5)
        np.testing.assert_allclose(a.residual, b.residual, atol=1e-6)
        assert a.mode is b.mode


def test_wrong_shapes_raise_at_start_up(robot, stream):
    ctrl = _controller(robot)
    with pytest.raises(InputError, match=r"joint_pos: expected shape \(12,\)"):
        ctrl.step(dataclasses.replace(stream[0], joint_pos=np.zeros(11)), np.zeros(3))
    with pytest.raises(InputError, match=r"command: expected shape \(3,\)"):
        ctrl.step(stream[0], np.zeros(2))


def test_non_finite_command_is_zeroed_not_raised(robot, stream):
    ctrl = _controller(robot)
    out = ctrl.step(stream[0], np.array([np.nan, 0, 0]))
    np.testing.assert_allclose(out.command, 0.0)
    assert "command not finite" in out.reason


def test_a_high_level_policy_that_does_not_fit_the_low_level_is_refused(robot):
    torch.manual_seed(0)
    low = build_actor_critic(LowLevelConfig(), (71, 192, 10, 12))
    lay = high_level_layout(low.latent_size)
    wrong = HighLevelActorCritic(HighLevelConfig(obs_dim=lay.size + 2, critic_obs_dim=10))
    with pytest.raises(CheckpointError, match=f"expects {lay.size + 2} inputs.*has {lay.size}"):
        HybridController(robot, low, wrong, ControllerConfig(inference="eager"))


def test_from_pretrained_names_missing_checkpoint():
    with pytest.raises(CheckpointError, match=r"low-level checkpoint .nope. not found"):
        HybridController.from_pretrained("nope")


def test_onnx_export_matches_torch(robot, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    from hybrid_hac.policy.export import LowLevelExport, export_high_level, export_low_level

    torch.manual_seed(1)
    low = build_actor_critic(LowLevelConfig(), (71, 192, 10, 12))
    # Non-trivial normalizer statistics, so normalization inside the graph is tested too.
    low.train()
    low.update_normalizers(torch.randn(512, 10, 71) * 3 + 1, torch.randn(512, 192))
    paths = export_low_level(low, robot, tmp_path)
    sess = ort.InferenceSession(str(paths["onnx"]))
    x = np.random.default_rng(0).normal(size=(1000, 10, 71)).astype(np.float32)
    got = sess.run(None, {"history": x})
    with torch.no_grad():
        ref = LowLevelExport(low)(torch.from_numpy(x))
    names = ["actions", "force_body", "velocity_body", "latent"]
    for name, g, r in zip(names, got, ref):
        # force_body is the force head's output (same float32 precision as the latent)
        # times force_scale = 20 N: its tolerance is 1e-5 in the head's units.
        tol = 1e-5 * (low.config.force_scale if name == "force_body" else 1.0)
        np.testing.assert_allclose(g, r.numpy(), atol=tol, rtol=0, err_msg=name)
    ts = torch.jit.load(str(paths["torchscript"]))
    with torch.no_grad():
        np.testing.assert_allclose(
            ts(torch.from_numpy(x[:5]))[0].numpy(), ref[0][:5].numpy(), atol=1e-6
        )
    lay = high_level_layout(low.latent_size)
    high = HighLevelActorCritic(HighLevelConfig(obs_dim=lay.size, critic_obs_dim=10))
    hp = export_high_level(high, robot, lay, tmp_path)
    xs = np.random.default_rng(1).normal(size=(1000, lay.size)).astype(np.float32)
    got = ort.InferenceSession(str(hp["onnx"])).run(None, {"obs": xs})[0]
    with torch.no_grad():
        np.testing.assert_allclose(got, high(torch.from_numpy(xs)).numpy(), atol=1e-5, rtol=0)
    import json

    meta = json.loads(paths["json"].read_text())
    assert meta["observation_signature"].startswith("policy:ang_vel=3,gravity=3")
    assert meta["joint_names"][0] == "FR_hip_joint"


def test_observer_substeps_feed_the_observer_at_the_sensor_rate(robot):
    """observer_substeps = 4: the observer runs at 200 Hz on the intermediate samples
    and recovers a 20 N push on the standing Go1; a sample that never came is a gap
    the observer bridges (a jittery stream is a fault, not an error)."""
    from hybrid_hac.sim.sampling import step_and_sample

    torch.manual_seed(0)
    low = build_actor_critic(LowLevelConfig(), (71, 192, 10, 12))
    cfg = ControllerConfig(
        observer_substeps=4, supervisor=SupervisorConfig(max_identical_samples=None)
    )
    ctrl = HybridController(robot, low, None, cfg)
    assert ctrl.observer.dt == pytest.approx(0.005)
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    trunk = robot.mujoco_layout.trunk_body
    for k in range(150):
        d.xfrc_applied[trunk, :3] = [20.0, 0.0, 0.0] if k >= 75 else 0.0
        batch = [step_and_sample(robot, m, d, timestamp=d.time) for _ in range(4)]
        out = ctrl.step(batch[-1], np.zeros(3), batch[:-1])
    np.testing.assert_allclose(out.observer.force_world, [20.0, 0.0, 0.0], atol=1.5)
    # The driver drops one sample of each period from now on (3 instead of 4): no
    # error, the gap is noted, and the estimate still holds the push.
    for _ in range(25):
        batch = [step_and_sample(robot, m, d, timestamp=d.time) for _ in range(4)]
        out = ctrl.step(batch[-1], np.zeros(3), batch[1:-1])
    assert "intermediate: 2 samples, expected 3" in out.reason
    assert out.observer.healthy
    np.testing.assert_allclose(out.observer.force_world, [20.0, 0.0, 0.0], atol=2.5)
    # A surplus old sample is dropped the same way; the state is unchanged by the
    # check (the monitor still sees each sample once: the stream stays fresh).
    batch = [step_and_sample(robot, m, d, timestamp=d.time) for _ in range(5)]
    out = ctrl.step(batch[-1], np.zeros(3), batch[:-1])
    assert "intermediate: 4 samples, expected 3" in out.reason and out.mode is Mode.ANALYTIC


def test_apply_residual_false_reports_the_correction_but_walks_the_command(robot, stream):
    """ANALYTIC mode on the standing robot with alpha = 0 (every small observer force
    gives a correction): with apply_residual=False the residual is reported and the
    low level still gets the user's command."""
    torch.manual_seed(0)
    low = build_actor_critic(LowLevelConfig(), (71, 192, 10, 12))
    outs = {}
    for apply in (True, False):
        cfg = ControllerConfig(
            law=AdmittanceLaw(alpha=0.0, beta=1.0, form="continuous", max_correction=1.5),
            apply_residual=apply,
            supervisor=SupervisorConfig(max_identical_samples=None),
        )
        ctrl = HybridController(robot, low, None, cfg)
        outs[apply] = _run(ctrl, stream[:60])[-1]
    for o in outs.values():
        assert o.mode is Mode.ANALYTIC
        assert np.abs(o.residual[:2]).max() > 1e-3
    np.testing.assert_allclose(outs[True].final_command, outs[True].command + outs[True].residual)
    np.testing.assert_allclose(outs[False].final_command, outs[False].command)


def test_limit_residual_keeps_the_command_in_the_trained_ranges():
    """Worked by hand: vy command 0.6 + residual 1.5 leaves 0.4 inside +-1 m/s; a
    residual that stays inside is unchanged; the default limits ("trained") are the
    ranges the low level was trained on: the checkpoint's, and for a policy given
    without one the paper's (CommandConfig's defaults)."""
    from hybrid_hac.compliance.controller import limit_residual
    from hybrid_hac.sim.config import CommandConfig

    lim = ((-2.0, 2.0), (-1.0, 1.0), (-2.0, 2.0))
    out = limit_residual(np.array([0.5, 0.6, 0.0]), np.array([1.0, 1.5, -0.3]), lim)
    np.testing.assert_allclose(out, [1.0, 0.4, -0.3])
    out = limit_residual(np.array([1.8, -0.2, 1.9]), np.array([0.5, -1.0, 0.5]), lim)
    np.testing.assert_allclose(out, [0.2, -0.8, 0.1])
    np.testing.assert_allclose(limit_residual(np.zeros(3), np.ones(3), None), np.ones(3))
    c = CommandConfig()
    assert ControllerConfig().command_limits == "trained"
    shipped = HybridController.from_pretrained(
        "go1_low", config=ControllerConfig(inference="eager")
    )
    assert shipped.command_limits == (c.vx_range, c.vy_range, c.wz_range)
    direct = HybridController(
        shipped.robot, shipped.low, config=ControllerConfig(inference="eager")
    )
    assert direct.command_limits == (c.vx_range, c.vy_range, c.wz_range)
    assert c.ranges == ((-2.0, 2.0), (-1.0, 1.0), (-2.0, 2.0))
    # A user command already outside a range is the user's: a zero residual stays
    # zero (not -0.5, which would clamp vx = 2.5 to 2.0); a residual may bring it back
    # (-1.0 -> 1.5 m/s) but not push it further out (+0.3 -> 0).
    np.testing.assert_allclose(limit_residual(np.array([2.5, 0, 0]), np.zeros(3), lim), 0.0)
    out = limit_residual(np.array([2.5, 0, 0]), np.array([-1.0, 0, 0]), lim)
    np.testing.assert_allclose(out, [-1.0, 0, 0])
    out = limit_residual(np.array([2.5, 0, 0]), np.array([0.3, 0, 0]), lim)
    np.testing.assert_allclose(out, [0.0, 0, 0])


def test_a_recorded_only_correction_is_not_cut(robot, stream):
    """apply_residual=False reports the law's own output: alpha 0, beta 0.001 makes the
    correction of the observer's few newtons far larger than the trained ranges."""
    torch.manual_seed(0)
    low = build_actor_critic(LowLevelConfig(), (71, 192, 10, 12))
    cfg = ControllerConfig(
        law=AdmittanceLaw(alpha=0.0, beta=0.001, form="continuous"),
        apply_residual=False,
        supervisor=SupervisorConfig(max_identical_samples=None),
    )
    ctrl = HybridController(robot, low, None, cfg)
    o = _run(ctrl, stream[:60])[-1]
    assert o.mode is Mode.ANALYTIC
    np.testing.assert_allclose(o.residual, ctrl.law.correction(o.observer.force_body))
    assert np.abs(o.residual[:2]).max() > 2.0  # beyond every trained range: not cut


def test_align_with_high_level_takes_the_trained_law():
    """A dedicated policy's (alpha, beta, form, threshold) replace the config's; a
    conditioned policy keeps the config's (alpha, beta) (its inputs) but not its form.
    Hand-worked: at 15 N along x the b30 continuous law gives (15 - 10) / 30 m/s."""
    from hybrid_hac.compliance.controller import align_with_high_level

    cfg = ControllerConfig(law=AdmittanceLaw(10.0, 10.0, "paper", max_correction=1.5))
    trained = AdmittanceLaw(10.0, 30.0, "continuous", "xy")  # a reward's law: unbounded
    meta = {"impedance_conditioned": False, "law": trained}
    got = align_with_high_level(cfg, meta).law
    assert (got.alpha, got.beta, got.form, got.threshold_on) == (10.0, 30.0, "continuous", "xy")
    # The fallback's bound is its own safety bound, not the reward's (unbounded) one.
    assert got.max_correction == cfg.law.max_correction == 1.5
    np.testing.assert_allclose(got.correction(np.array([15.0, 0, 0])), [5 / 30, 0, 0])
    cond = align_with_high_level(
        ControllerConfig(law=AdmittanceLaw(5.0, 40.0, threshold_on="xyz")),
        {**meta, "impedance_conditioned": True},
    ).law
    assert (cond.alpha, cond.beta, cond.form, cond.threshold_on) == (5.0, 40.0, "continuous", "xy")
    aligned = align_with_high_level(cfg, meta)
    assert align_with_high_level(aligned, meta) is aligned  # nothing to replace
    assert align_with_high_level(cfg, {"impedance_conditioned": False}) is cfg  # no law


def test_align_warns_only_for_settings_the_user_chose(caplog):
    from hybrid_hac.compliance.controller import align_with_high_level

    meta = {"impedance_conditioned": False, "law": AdmittanceLaw(10.0, 30.0, "continuous")}
    asked = ControllerConfig(law=ControllerConfig().law.replace(beta=25.0))
    with caplog.at_level("INFO", logger="hybrid_hac.compliance.controller"):
        align_with_high_level(asked, meta)
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    informed = [r.getMessage() for r in caplog.records if r.levelname == "INFO"]
    # beta was asked for (25, not the default): a warning; form was the default: info.
    assert len(warned) == 1 and "ControllerConfig.law.beta: 25.0 replaced by 30.0" in warned[0]
    assert any("ControllerConfig.law.form: 'paper' replaced by 'continuous'" in m for m in informed)


def test_from_pretrained_fallback_is_the_shipped_policy_s_law(robot, caplog):
    ctrl = HybridController.from_pretrained("go1_low", "go1_high_b30")
    assert (ctrl.law.alpha, ctrl.law.beta, ctrl.law.form) == (10.0, 30.0, "continuous")
    assert ctrl.law.threshold_on == "xy" and ctrl.law.max_correction == 1.5
    assert ctrl.config.law == ctrl.law
    # The shipped pair matches (the low level's weights digest); another low level
    # under the same high level is named in a warning.
    from hybrid_hac.compliance.residual_policy import (
        load_high_level_policy,
        warn_if_trained_on_another_low_level,
    )
    from hybrid_hac.rl.train import load_low_level_policy

    _, meta = load_high_level_policy(resolve_checkpoint("go1_high_b30"))
    assert not warn_if_trained_on_another_low_level(meta, ctrl.low)
    other, _, _ = load_low_level_policy(resolve_checkpoint("go1_low_ablation_full"))
    assert warn_if_trained_on_another_low_level(meta, other)
    assert "trained on another low level" in caplog.text


def test_programming_errors_raise_before_any_state_changes(robot, stream):
    ctrl = _controller(robot)
    _run(ctrl, stream[:30])
    before = (ctrl.monitor._last, ctrl.observer._missed, ctrl.steps, ctrl.t)
    with pytest.raises(InputError, match="observer_substeps = 1"):
        ctrl.step(stream[30], np.zeros(3), [stream[29]])
    with pytest.raises(InputError, match=r"gyro: expected shape \(3,\)"):
        ctrl.step(dataclasses.replace(stream[30], gyro=np.zeros(2)), np.zeros(3))
    assert (ctrl.monitor._last, ctrl.observer._missed, ctrl.steps, ctrl.t) == before
    out = ctrl.step(stream[30], np.zeros(3))  # the same sample is still fresh
    assert "not fresh" not in out.reason and out.mode is ctrl.supervisor.mode


def test_a_sample_without_timestamp_is_fresh_and_list_fields_are_arrays(robot, stream):
    """The default ProprioSample has no clock (timestamp None): the monitor judges by
    contents, so the controller reaches LEARNED; list fields become float arrays."""
    ctrl = _controller(robot)
    outs = [
        ctrl.step(
            dataclasses.replace(s, timestamp=None, joint_pos=list(s.joint_pos)),
            np.array([0.5, 0, 0]),
        )
        for s in stream[:60]
    ]
    assert outs[-1].mode is Mode.LEARNED and outs[-1].observer.healthy
    s = dataclasses.replace(stream[0], gyro=(0.0, 0.1, 0.2))
    assert isinstance(s.gyro, np.ndarray) and s.gyro.dtype == np.float64
    assert "timestamp: expected a finite time" in " ".join(
        dataclasses.replace(stream[0], timestamp=float("nan")).problems()
    )


def test_paper_deploy_facts_are_the_environment_defaults_and_the_shipped_checkpoint():
    """PAPER_DEPLOY (what a policy given without its checkpoint runs with) is what
    EnvConfig's defaults give, and the shipped go1_low's deploy facts are the same."""
    from hybrid_hac.config import to_dict
    from hybrid_hac.policy.checkpoint import PAPER_DEPLOY, deploy_info, load_low_level
    from hybrid_hac.sim.config import EnvConfig

    from_defaults = deploy_info({"config": {"env": to_dict(EnvConfig()), "ablation": "full"}})
    assert from_defaults == PAPER_DEPLOY
    _, shipped, _ = load_low_level(resolve_checkpoint("go1_low"))
    assert shipped == PAPER_DEPLOY


def test_deploy_info_names_what_a_checkpoint_lacks():
    from hybrid_hac.policy.checkpoint import deploy_info

    with pytest.raises(CheckpointError, match="physics_dt"):
        deploy_info({"config": {"env": {"robot": "go1"}}}, "x.pt")


def test_a_sample_with_zero_torques_says_why_the_observer_sees_the_weight():
    """A hand-built standing sample with zero torques: the observer reads the weight as
    an upward external force, and the reason says the torques carry none of it."""
    from hybrid_hac.compliance.controller import ZERO_TORQUE_NOTE
    from hybrid_hac.estimation import ProprioSample

    ctrl = HybridController.from_pretrained("go1_low", config=ControllerConfig(inference="eager"))
    r = ctrl.robot
    s = ProprioSample(
        joint_pos=r.default_joint_pos,
        joint_vel=np.zeros(12),
        joint_torque=np.zeros(12),
        gyro=np.zeros(3),
        accel=np.array([0.0, 0.0, 9.81]),
        quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
    )
    for k in range(30):
        out = ctrl.step(dataclasses.replace(s, timestamp=0.02 * k), np.zeros(3))
    assert ZERO_TORQUE_NOTE in out.reason
    assert out.observer.force_world[2] > 50.0  # the weight, read as a push upwards
    measured = dataclasses.replace(s, joint_torque=np.full(12, 1.0), timestamp=1.0)
    assert ZERO_TORQUE_NOTE not in ctrl.step(measured, np.zeros(3)).reason


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("joint_vel", 400.0, "joint_vel[3]"),
        ("joint_torque", 300.0, "joint_torque[3]"),
        ("gyro", 80.0, "gyro"),
        ("accel", 900.0, "accel"),
    ],
)
def test_physically_impossible_values_leave_learned_within_one_step(
    robot, stream, field, value, expected
):
    """A finite but impossible reading (joint speed or torque far beyond the motor's
    limits, a trunk rate or acceleration no robot reaches) is a fault, as NaN is: out
    of LEARNED (to SAFE) in the same step, the reason naming the field; the step before
    it was LEARNED."""
    from hybrid_hac.compliance.supervisor import Mode

    ctrl = _controller(robot)
    outs = _run(ctrl, stream[:60])
    assert outs[-1].mode is Mode.LEARNED
    arr = getattr(stream[60], field).copy()
    arr[3 if arr.shape == (12,) else 0] = value
    out = ctrl.step(dataclasses.replace(stream[60], **{field: arr}), np.array([0.5, 0.0, 0.0]))
    assert out.mode is _LADDER[field][0] and out.rung is _LADDER[field][1]
    assert expected in out.reason and "beyond" in out.reason


def test_a_non_numeric_sample_field_is_an_input_error_naming_it():
    from hybrid_hac.estimation import ProprioSample

    with pytest.raises(InputError, match=r"ProprioSample\.gyro: expected numbers"):
        ProprioSample(
            joint_pos=np.zeros(12),
            joint_vel=np.zeros(12),
            joint_torque=np.zeros(12),
            gyro=["a", "b", "c"],
            accel=np.zeros(3),
            quat_wxyz=np.array([1.0, 0, 0, 0]),
        )
    missing = ProprioSample(
        joint_pos=np.zeros(12),
        joint_vel=np.zeros(12),
        joint_torque=np.zeros(12),
        gyro=None,
        accel=np.zeros(3),
        quat_wxyz=np.array([1.0, 0, 0, 0]),
    )
    assert missing.problems() == ["gyro: holds NaN or inf"]


@pytest.mark.parametrize(
    ("compliance", "high", "best"),
    [("none", None, "no_compliance"), ("analytic", "go1_high_b10", "analytic"),
     ("auto", None, "analytic"), ("hybrid", "go1_high_b10", "learned")],
)  # fmt: skip
def test_from_pretrained_compliance_sets_the_best_mode(compliance, high, best):
    """The low level alone never corrects the command; the analytic choice never uses a
    learned residual even with a high level loaded; over 3 s of the simulated Go1
    walking at 0.5 m/s under the controller no mode above the chosen one appears, and
    the chosen one is reached."""
    from hybrid_hac.sim.driver import MujocoDriver

    cfg = ControllerConfig(inference="eager", observer_substeps=4)
    ctrl = HybridController.from_pretrained("go1_low", high, cfg, compliance=compliance)
    outs = MujocoDriver(ctrl.robot, substeps=4).run(ctrl, [0.5, 0.0, 0.0], duration=3.0)
    modes = {o.mode.value for o in outs}
    if best == "no_compliance":
        assert all(not np.any(o.residual) for o in outs)
    rank = {"no_compliance": 1, "analytic": 2, "learned": 3}
    assert best in modes and all(rank.get(m, 0) <= rank[best] for m in modes), modes


def test_from_pretrained_hybrid_without_a_high_level_is_an_input_error():
    with pytest.raises(InputError, match="needs a high-level checkpoint"):
        HybridController.from_pretrained("go1_low", compliance="hybrid")


def test_the_fused_estimate_is_reported_and_changes_no_decision(robot, stream):
    with_fusion = _controller(robot)
    cfg = dataclasses.replace(with_fusion.config, fusion=None)
    without = HybridController(robot, with_fusion.low, with_fusion.high, cfg)
    a = _run(with_fusion, stream[:40])
    b = _run(without, stream[:40])
    for x, y in zip(a, b, strict=True):
        assert x.mode is y.mode
        np.testing.assert_array_equal(x.joint_targets, y.joint_targets)
        assert y.fused is None
    last = a[-1]
    assert last.fused.healthy and last.fused.source == "fused"
    # both inputs read about zero on the standing robot; the fusion lies between them
    lo = np.minimum(last.learned.force_body, last.observer.force_body) - 1e-6
    hi = np.maximum(last.learned.force_body, last.observer.force_body) + 1e-6
    assert np.all(np.isfinite(last.fused.force_world))
    assert np.all(np.abs(last.fused.force_body) <= np.maximum(np.abs(lo), np.abs(hi)) + 1.0)


def test_a_proprio_force_estimator_replaces_the_head_s_force_only(robot, tmp_path):
    """``learned_force``: the learned estimate's force is the proprioceptive estimator's
    on this step's samples (an estimator of its own, fed the same samples, gives the
    same force), unhealthy while its history fills; the velocity stays the head's; an
    estimator made for another control period is refused, naming both."""
    from hybrid_hac.estimation.proprio_force import (
        FEATURE_DIM,
        ForceNet,
        ForceNetConfig,
        ProprioForceEstimator,
    )
    from hybrid_hac.sim.sampling import step_and_sample

    torch.manual_seed(1)
    net = ForceNet(ForceNetConfig(history=3, hidden=(8,), memory_s=0.06))  # with a memory
    rng = np.random.default_rng(0)
    net.set_normalization(rng.normal(size=(20, 3, FEATURE_DIM)), rng.normal(size=(20, FEATURE_DIM)))
    net.save(tmp_path / "fn.pt")
    ctrl = _controller(robot, learned_force=str(tmp_path / "fn.pt"), observer_substeps=4)
    head = _controller(robot, observer_substeps=4)
    ref = ProprioForceEstimator.from_pretrained(tmp_path / "fn.pt")
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    for k in range(8):
        batch = [step_and_sample(robot, m, d, timestamp=d.time) for _ in range(4)]
        out = ctrl.step(batch[-1], np.zeros(3), batch[:-1])
        out_head = head.step(batch[-1], np.zeros(3), batch[:-1])
        expected = ref.update(batch)
        if k == 0:
            assert out.learned is None  # no head estimate before the first step
            continue
        np.testing.assert_allclose(out.learned.force_body, expected.force_body, atol=1e-9)
        np.testing.assert_allclose(
            out.learned.base_velocity_world, out_head.learned.base_velocity_world, atol=1e-9
        )
        if k < 2:
            assert not out.learned.healthy and "warming up" in out.learned.problems[0]
        else:
            assert out.learned.healthy == out_head.learned.healthy
    bad = ForceNet(ForceNetConfig(history=3, hidden=(8,), policy_dt=0.01))
    bad.save(tmp_path / "fast.pt")
    with pytest.raises(ConfigError, match=r"0\.01 s policy period"):
        _controller(robot, learned_force=str(tmp_path / "fast.pt"))


def test_from_pretrained_warns_when_the_estimator_never_saw_this_low_level(tmp_path, caplog):
    """go1_force_net was trained on go1_low's and go1_low_v2's walks: no warning for
    those; a low level by another name gets one that names both."""
    import shutil

    cfg = ControllerConfig(learned_force="go1_force_net")
    with caplog.at_level(logging.WARNING, logger="hybrid_hac.compliance.controller"):
        HybridController.from_pretrained("go1_low_v2", config=cfg, compliance="none")
    assert "trained on the walks" not in caplog.text
    other = tmp_path / "my_low.pt"
    shutil.copy(resolve_checkpoint("go1_low", what="low-level"), other)
    with caplog.at_level(logging.WARNING, logger="hybrid_hac.compliance.controller"):
        HybridController.from_pretrained(other, config=cfg, compliance="none")
    assert "trained on the walks of go1_low, go1_low_v2" in caplog.text
    assert "'my_low'" in caplog.text


def test_the_fusion_weighs_a_proprio_estimate_by_its_measured_error(robot, tmp_path):
    """With learned_force, the fusion's learned-side errors are the estimator's own
    held-out RMSE per axis (its file's record); a user's setting is kept; a file
    without a record leaves the default."""
    from hybrid_hac.estimation.fusion import FusionConfig
    from hybrid_hac.estimation.proprio_force import ForceNet, ForceNetConfig

    net = ForceNet(ForceNetConfig(history=3, hidden=(8,)))
    scores = {"go1_low_v2": {"settled": {"rmse_x": 1.5, "rmse_y": 2.0, "rmse_z": 4.0}}}
    net.save(tmp_path / "rec.pt", {"scores": scores})
    net.save(tmp_path / "bare.pt")
    ctrl = _controller(robot, learned_force=str(tmp_path / "rec.pt"))
    assert ctrl.fusion.config.sigma_learned == (1.5, 2.0, 4.0)
    mine = FusionConfig(sigma_learned=(3.0, 3.0, 3.0))
    ctrl = _controller(robot, learned_force=str(tmp_path / "rec.pt"), fusion=mine)
    assert ctrl.fusion.config.sigma_learned == (3.0, 3.0, 3.0)
    ctrl = _controller(robot, learned_force=str(tmp_path / "bare.pt"))
    assert ctrl.fusion.config.sigma_learned == FusionConfig().sigma_learned
