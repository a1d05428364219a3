"""The PA-LOCO-style baseline: network shapes, the three stages' losses, the budget,
resume, and its controllers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybrid_hac.config import replace
from hybrid_hac.errors import CheckpointError, ConfigError
from hybrid_hac.eval import load_scenario, run_scenario
from hybrid_hac.policy.checkpoint import load_checkpoint
from hybrid_hac.policy.paloco import PaLocoConfig, PaLocoNetworks, load_paloco
from hybrid_hac.rl.paloco_train import PaLocoTrainConfig, _Run, stage_samples, train_paloco
from hybrid_hac.sim.config import EnvConfig


@pytest.fixture
def _cfg(tiny_paloco):
    """4 robots x 8 steps = 32 samples per iteration; the default budget 320 gives the
    teacher 4 iterations, the student 2, the residual 4."""
    return tiny_paloco


def _shapes(seq) -> list[tuple[int, ...]]:
    return [tuple(m.weight.shape) for m in seq if hasattr(m, "weight")]


def test_default_networks_have_the_sources_sizes():
    env = PaLocoTrainConfig().env
    layout = env.critic_layout()
    # the critic's input is the HAC low level's: the same 10 force entries
    assert layout == EnvConfig().critic_layout()
    net = PaLocoNetworks(PaLocoConfig(critic_signature=layout.signature()))
    assert _shapes(net.terrain_encoder) == [(256, 77), (128, 256), (16, 128)]
    # extrinsics: trunk velocity (3) and the drawn parameters (11)
    assert _shapes(net.extrinsic_encoder) == [(64, 14), (32, 64), (3, 32)]
    assert _shapes(net.force_encoder) == [(64, 30), (32, 64), (3, 32)]
    assert _shapes(net.actor) == [(512, 93), (256, 512), (128, 256), (12, 128)]
    assert _shapes(net.critic) == [(512, layout.size), (256, 512), (128, 256), (1, 128)]
    assert _shapes(net.student_encoder) == [(1024, 3550), (512, 1024), (256, 512), (22, 256)]
    assert _shapes(net.residual) == [(256, 93), (128, 256), (64, 128), (12, 64)]
    n_student = sum(p.numel() for p in net.student_encoder.parameters())
    assert n_student == 3550 * 1024 + 1024 + 1024 * 512 + 512 + 512 * 256 + 256 + 256 * 22 + 22
    # the force encoder reads the 10 force entries (the newest, from a longer one)
    fh = layout.slice("force_history")
    assert net.force_index.tolist() == list(range(fh.start, fh.stop))
    longer = EnvConfig(history_length=50).critic_layout()
    fh = longer.slice("force_history")
    idx = PaLocoNetworks(PaLocoConfig(critic_signature=longer.signature())).force_index
    assert fh.stop - fh.start == 150 and idx.tolist() == list(range(fh.stop - 30, fh.stop))
    # the residual starts near zero: stage three begins at the student's behaviour
    x = torch.randn(64, 71)
    assert net.residual_mean(x, torch.randn(64, 22)).abs().max() < 0.05


def test_the_budget_splits_two_one_two_and_sums(_cfg):
    s = stage_samples(60_000_000)
    assert s == {"teacher": 24_000_000, "student": 12_000_000, "residual": 24_000_000}
    odd = stage_samples(1001)
    assert sum(odd.values()) == 1001
    assert _cfg("student", 1000).total_samples == 200


def test_three_stages_train_resume_and_count_their_samples(tmp_path, _cfg):
    t = train_paloco(_cfg("teacher"), tmp_path / "t", progress=False)
    with pytest.raises(ConfigError, match="--init-from"):
        train_paloco(_cfg("student"), tmp_path / "x", progress=False)
    with pytest.raises(CheckpointError, match="begins from a student-stage checkpoint"):
        train_paloco(_cfg("residual"), tmp_path / "x", init_from=t, progress=False)
    with pytest.raises(ConfigError, match="takes no --init-from"):
        train_paloco(_cfg("teacher"), tmp_path / "x", init_from=t, progress=False)
    with pytest.raises(ConfigError, match="teacher-stage checkpoint, --stage asks for student"):
        train_paloco(
            _cfg("student"), tmp_path / "x", resume=t, progress=False, expect_stage="student"
        )
    s = train_paloco(_cfg("student"), tmp_path / "s", init_from=t, progress=False)
    r = train_paloco(_cfg("residual"), tmp_path / "r", init_from=s, progress=False)
    ckpt = load_checkpoint(r)
    used = ckpt["samples"] + sum(stage["samples"] for stage in ckpt["lineage"])
    assert [stage["stage"] for stage in ckpt["lineage"]] == ["teacher", "student"]
    assert used == 5 * 32 * 2  # the budget, to the sample (whole iterations here)
    m = ckpt["metrics"]
    assert np.isfinite([m["loss/surrogate"], m["loss/value"], m["loss/kl"]]).all()
    # the residual stage left the student bitwise as the student stage left it
    before, after = load_checkpoint(s)["model"], ckpt["model"]
    for k in before:
        if k.startswith(("student_", "obs_normalizer", "actor.", "terrain_encoder")):
            assert torch.equal(before[k], after[k]), k
    # resume: 2 + 2 teacher iterations equal 4 straight ones
    half = train_paloco(_cfg("teacher", 5 * 32), tmp_path / "h", progress=False)
    cont = train_paloco(_cfg("teacher"), tmp_path / "h2", resume=half, progress=False)
    a, b = load_checkpoint(t), load_checkpoint(cont)
    assert a["iteration"] == b["iteration"] == 4
    for k, v in a["model"].items():
        torch.testing.assert_close(b["model"][k], v, rtol=0, atol=0, msg=k)


@pytest.fixture(scope="module")
def student_run(tmp_path_factory, tiny_paloco):
    tmp = tmp_path_factory.mktemp("paloco")
    teacher = train_paloco(tiny_paloco("teacher"), tmp / "t", progress=False)
    run = _Run(tiny_paloco("student"))
    run.begin_from(load_checkpoint(teacher), str(teacher))
    return run


def test_distillation_starts_from_the_teacher_actor_and_fits_its_latent(student_run):
    run = student_run
    net = run.net
    for a, b in zip(net.actor.parameters(), net.student_actor.parameters(), strict=True):
        assert torch.equal(a, b)
    torch.manual_seed(0)
    hist = torch.randn(64, 50, 71)
    critic = torch.randn(64, net.config.critic_layout.size)
    frozen = {k: v.clone() for k, v in net.state_dict().items()}
    # the loss is MSE(a) + MSE(l), by hand
    with torch.no_grad():
        l_t = net.teacher_latent(critic)
        a_t = net.teacher_mean(hist[:, -1], l_t)
        l_s = net.student_latent(hist)
        a_s = net.student_mean(hist[:, -1], l_s)
    _, first = run.distill_step(hist, critic)
    assert first["action"] == pytest.approx(float(((a_s - a_t) ** 2).mean()), rel=1e-5)
    assert first["latent"] == pytest.approx(float(((l_s - l_t) ** 2).mean()), rel=1e-5)
    run.cfg = replace(run.cfg, distill_lr=1e-3)  # a fixed batch: fit it quickly
    for _ in range(200):
        _, last = run.distill_step(hist, critic)
    assert last["latent"] < first["latent"] / 10
    # the teacher, the critic and the normalizers did not move
    after = net.state_dict()
    for k, v in frozen.items():
        if not k.startswith(("student_encoder", "student_actor")):
            assert torch.equal(after[k], v), k


def test_the_students_rate_decays_over_its_stage(student_run):
    run = student_run
    S = run.cfg.total_samples
    for k in (0, 1, 2):
        run.samples = k * S // 2
        assert run.distill_learning_rate() == pytest.approx(
            run.cfg.distill_lr * 0.995 ** (600 * (k * S // 2) / S)
        )
    run.samples = 0


def test_the_residual_stage_sends_the_student_action_plus_its_scaled_residual(tmp_path, _cfg):
    t = train_paloco(_cfg("teacher"), tmp_path / "t", progress=False)
    s = train_paloco(_cfg("student"), tmp_path / "s", init_from=t, progress=False)
    run = _Run(_cfg("residual"))
    run.begin_from(load_checkpoint(s), str(s))
    sent = []
    step = run.env.step
    run.env.step = lambda a: (sent.append(np.array(a)), step(a))[1]
    hist0 = torch.from_numpy(run.obs["history"].astype(np.float32))
    run.iterate()
    with torch.no_grad():
        latent = run.net.student_latent(hist0)
        base = run.net.student_mean(hist0[:, -1], latent)
    a_r = run.storage.actions[0]
    np.testing.assert_allclose(sent[0], (base + 0.4 * a_r).numpy(), rtol=1e-5, atol=1e-6)


def test_the_controllers_run_a_scenario_from_a_checkpoint(tmp_path, _cfg):
    t = train_paloco(_cfg("teacher"), tmp_path / "t", progress=False)
    s = train_paloco(_cfg("student"), tmp_path / "s", init_from=t, progress=False)
    net, meta = load_paloco(s)
    assert meta["paloco_stage"] == "student" and not net.training
    with pytest.raises(CheckpointError, match="residual stage trained"):
        load_paloco(t, stage="residual")
    with pytest.raises(CheckpointError, match="student stage trained"):
        run_scenario(
            load_scenario("table2-constant"), ["pa-loco"], tmp_path / "no", baselines={"pa-loco": t}
        )
    sc = replace(load_scenario("table2-constant"), episode_length=0.2, num_threads=1)
    report = run_scenario(
        sc,
        ["pa-loco", "pa-loco-teacher"],
        tmp_path / "out",
        num_envs=2,
        plots=False,
        baselines={"pa-loco": s},
    )
    assert set(report["controllers"]) == {"pa-loco", "pa-loco-teacher"}
    series = np.load(report["files"]["series_pa-loco"])
    assert np.isnan(series["est_force_learned_body"]).all()


def test_an_untrained_run_gets_untrained_paloco_networks_of_the_training_sizes():
    from hybrid_hac.eval import make_controller
    from hybrid_hac.rl.train import LowLevelConfig, build_actor_critic

    hac = build_actor_critic(LowLevelConfig(), (71, 192, 10, 12))
    c = make_controller("pa-loco", load_scenario("table2-constant"), policy=hac)
    assert c.history_length == 50 and c.force_history_length == 10 and c.use_residual
