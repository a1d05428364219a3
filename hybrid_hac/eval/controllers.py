"""Controllers under evaluation, by name, behind one small protocol.

A controller drives all N robots of a :class:`~hybrid_hac.sim.LocomotionEnv`:

* ``reset(env)`` after ``env.reset()``;
* ``act(obs, env) -> (actions [N, 12], record)`` once per policy step, before
  ``env.step(actions)``. It may set the residual a' with ``env.set_command_offset``.

``record`` maps names to per-robot arrays of that step (all optional):
``force_learned_body`` [N, 3] [N], ``velocity_learned_body`` [N, 3] [m/s],
``force_observer_body`` [N, 3] [N], ``velocity_observer_body`` [N, 3] [m/s],
``force_fused_body`` [N, 3] [N] (the hybrid's fused estimate)
(``nan`` where there is no estimate), ``residual`` [N, 3] (a' computed, fed back or
not), ``mode`` [N] int (index into the controller's ``modes``). Estimates made at
step t describe the previous policy step, the one whose truth is in ``obs``
(``obs["force_body"]``, ``obs["base_lin_vel_body"]``).

Registered names (:data:`CONTROLLERS`): ``hac-low`` (the low-level policy alone),
``hac-analytic`` (low level + :class:`~hybrid_hac.compliance.AdmittanceLaw` on the
model-based observer's force), ``hac`` (low level + learned high level; needs a
trained high-level checkpoint) and ``hac-hybrid`` (the supervised
``HybridController``); the published baselines ``dcc`` (a DCC-style policy: recovery
stages in training, :mod:`hybrid_hac.sim.stages`) and, where trained, ``pa-loco``, each
run from its own checkpoint (:data:`BASELINE_CHECKPOINTS`; ``baselines=`` or the CLI's
``--baseline NAME=PATH`` give another).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from hybrid_hac.compliance.admittance import residual_command
from hybrid_hac.errors import CheckpointError, ConfigError
from hybrid_hac.eval.scenario import (
    CONTROLLER_NAMES,
    ControllerVariant,
    Scenario,
    scenario_env_config,
)
from hybrid_hac.policy.checkpoint import ASSETS_DIR, resolve_checkpoint

__all__ = [
    "BASELINE_CHECKPOINTS",
    "CONTROLLERS",
    "DEFAULT_HIGH",
    "DEFAULT_LOW",
    "Controller",
    "DccController",
    "PaLocoController",
    "HacAnalyticController",
    "HacHybridController",
    "HacLowController",
    "ObserverBank",
    "build_controllers",
    "make_controller",
    "resolve_checkpoint",
]

log = logging.getLogger(__name__)

DEFAULT_LOW = "go1_low"
"""Shipped low-level checkpoint name (``hybrid_hac/assets/go1_low.pt``)."""
DEFAULT_HIGH = "go1_high_b10"
"""Shipped high-level checkpoint name (``hybrid_hac/assets/go1_high_b10.pt``: alpha 10,
beta 10; ``go1_high_b30`` and ``go1_high_conditioned`` are the others)."""
BASELINE_CHECKPOINTS: dict[str, str] = {
    "dcc": "go1_dcc",
    "pa-loco": "go1_paloco",
    "hac-low-scratch": "go1_low_scratch",
}
"""Baseline -> its shipped checkpoint name (``pa-loco-teacher`` reads ``pa-loco``'s).
``dcc`` is trained by ``hybrid-hac train low --config dcc``, ``pa-loco`` by the three
stages of ``hybrid-hac train paloco``, ``hac-low-scratch`` (the HAC low level on the
baselines' budget, run as ``hac-low``) by ``hybrid-hac train low --config
hac_low_scratch``."""
_TRAIN_HINT = {
    "dcc": "hybrid-hac train low --config dcc",
    "pa-loco": "hybrid-hac train paloco --stage teacher|student|residual",
    "hac-low-scratch": "hybrid-hac train low --config hac_low_scratch",
}


class Controller(Protocol):
    """What the runner needs from a controller (see the module docstring).

    Attributes:
        name: registry name, used as the column title of the report.
        modes: names of the ``record["mode"]`` codes (empty: no modes).
    """

    name: str
    modes: tuple[str, ...]

    def reset(self, env) -> None:
        """Start of the run (after ``env.reset()``)."""

    def act(self, obs: dict, env) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Actions ``[N, 12]`` for ``obs`` and the step's record."""


def _low_step(policy, history: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One forward pass: ``(actions [N, 12], f_hat_body [N, 3] [N], v_hat_body [N, 3])``."""
    with torch.inference_mode():
        h = torch.from_numpy(np.ascontiguousarray(history, dtype=np.float32))
        out = policy.estimator_forward(h)
        actions = policy.action_mean(h[:, -1], out.latent)
        f = out.force_scaled * policy.config.force_scale
        v = out.velocity_body
    return (
        actions.numpy().astype(np.float64),
        f.numpy().astype(np.float64),
        v.numpy().astype(np.float64),
    )


def _check_policy(policy, env) -> None:
    hist, obs_dim = policy.history_shape
    if (hist, obs_dim) != (env.history_length, env.obs_dim):
        raise CheckpointError(
            f"low-level policy expects a history of {hist} x {obs_dim} observations; "
            f"the environment gives {env.history_length} x {env.obs_dim}"
        )


class _LowPolicyHistory:
    """``history_length``: H of the controller's low-level policy, so that the runner
    builds the environment with the history that policy reads."""

    policy: Any

    @property
    def history_length(self) -> int:
        return int(self.policy.history_shape[0])


class HacLowController(_LowPolicyHistory):
    """The low-level policy alone (HAC-Low): command as scheduled, no residual.

    Args:
        policy: a ``HacActorCritic`` (eval mode is set here).
        name: registry name.
    """

    modes: tuple[str, ...] = ()

    def __init__(self, policy, name: str = "hac-low"):
        self.policy = policy.eval()
        self.name = name

    def reset(self, env) -> None:
        _check_policy(self.policy, env)
        env.set_command_offset(0.0)

    def act(self, obs: dict, env) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        actions, f, v = _low_step(self.policy, obs["history"])
        return actions, {
            "force_learned_body": f,
            "velocity_learned_body": v,
            "residual": np.zeros((env.num_envs, 3)),
        }


def _sample(proprio: dict, i: int, k: int, use_contacts: bool):
    """Robot ``i``'s physics sample ``k`` of ``env.proprio()`` as a ProprioSample."""
    from hybrid_hac.sim.sampling import samples_from_env_proprio

    return samples_from_env_proprio(proprio, i, k, with_contacts=use_contacts)


class ObserverBank:
    """One :class:`~hybrid_hac.estimation.ExternalForceObserver` per robot, fed every
    physics sample of ``env.proprio()`` (200 Hz).

    Args:
        config: the observers' settings (an ``ObserverConfig``; default its defaults,
            run non-strict: a bad sample makes an estimate unhealthy).
        use_contact_flags: give the observers the simulator's foot-contact flags (a
            robot with foot sensors) instead of their own contact detection.
    """

    def __init__(self, config=None, use_contact_flags: bool = False):
        from hybrid_hac.estimation import ObserverConfig

        self.config = config if config is not None else ObserverConfig(strict=False)
        self.use_contact_flags = bool(use_contact_flags)
        self.observers: list = []

    def reset(self, env) -> None:
        from hybrid_hac.estimation import ExternalForceObserver

        self.observers = [
            ExternalForceObserver(env.robot, env.cfg.physics_dt, self.config)
            for _ in range(env.num_envs)
        ]

    def observe(self, env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feed the last policy step's samples: ``(force_body [N, 3] [N], v_body [N, 3]
        [m/s], healthy [N])``, ``nan`` where a robot has no estimate."""
        n = env.num_envs
        f_body = np.full((n, 3), np.nan)
        v_body = np.full((n, 3), np.nan)
        healthy = np.zeros(n, bool)
        proprio = env.proprio()
        if not proprio:
            return f_body, v_body, healthy
        dec = proprio["time"].shape[1]
        for i, ob in enumerate(self.observers):
            if env.episode_step[i] == 0:  # reset in the last step: those samples are old
                ob.reset()
                continue
            est = None
            for k in range(dec):
                est = ob.update(_sample(proprio, i, k, self.use_contact_flags))
            if est is None:
                continue
            healthy[i] = est.healthy
            f_body[i] = est.force_body
            q = proprio["quat_wxyz"][i, -1]
            v_body[i] = _rotmat_wxyz(q).T @ est.base_velocity_world
        return f_body, v_body, healthy


def _feed_back(env, proposal: np.ndarray, apply: bool) -> tuple[np.ndarray, np.ndarray]:
    """The residual-command step (:func:`~hybrid_hac.compliance.residual_command`, as
    :class:`~hybrid_hac.compliance.HybridController` and stage-two training take it)
    for all robots: ``(residual [N, 3], history [N, H, D])``, the residual as applied
    inside the trained command ranges (as proposed, and not applied, when ``apply``
    is False) and the low level's history with ``c + a'`` in its newest observation."""
    residual, _ = residual_command(env.commands, proposal, env.cfg.commands.ranges, apply)
    env.set_command_offset(residual if apply else 0.0)
    return residual, np.array(env.history, dtype=np.float32)


class HacAnalyticController(_LowPolicyHistory):
    """Low level + the admittance law on the model-based observer's force.

    One :class:`~hybrid_hac.estimation.ExternalForceObserver` per robot is fed every
    physics sample of ``env.proprio()`` (200 Hz); its trunk-frame force goes through
    the :class:`~hybrid_hac.compliance.AdmittanceLaw`, and the correction, cut to the
    command ranges the low level was trained on, is applied in the same step (the
    low level's newest observation carries ``c + a'``, as in :class:`HacController`;
    ``feed_back=True``), or the law's own output is only recorded (as
    :class:`HacController` records the learned policy's proposal). While the observer
    is unhealthy (settling after a reset, QP failure) the correction is zero (mode
    ``no_compliance``).

    Args:
        policy: the low-level ``HacActorCritic``.
        law: the admittance law.
        feed_back: apply the correction (True) or only record it.
        observer: the observer's settings (an ``ObserverConfig``; default: its
            defaults, non-strict).
        use_contact_flags: give the observer the simulator's foot-contact flags (a
            robot with foot sensors) instead of its own contact detection.
        name: registry name.
    """

    modes: tuple[str, ...] = ("analytic", "no_compliance")

    def __init__(
        self,
        policy,
        law,
        feed_back: bool = True,
        observer=None,
        use_contact_flags: bool = False,
        name: str = "hac-analytic",
    ):
        self.policy = policy.eval()
        self.law = law
        self.feed_back = bool(feed_back)
        self.observers = ObserverBank(observer, use_contact_flags)
        self.name = name

    def reset(self, env) -> None:
        _check_policy(self.policy, env)
        self.observers.reset(env)
        env.set_command_offset(0.0)

    def act(self, obs: dict, env) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        f_obs, v_obs, healthy = self.observers.observe(env)
        proposal = np.zeros((env.num_envs, 3))
        if healthy.any():
            proposal[healthy] = np.asarray(self.law.correction(f_obs[healthy]), float)
        # Fed back: applied inside the command ranges the low level was trained on and
        # recorded as applied; otherwise only recorded, the law's own output (a cut
        # would mix the heading into the correction).
        residual, history = _feed_back(env, proposal, self.feed_back)
        actions, f, v = _low_step(self.policy, history)
        return actions, {
            "force_learned_body": f,
            "velocity_learned_body": v,
            "force_observer_body": f_obs,
            "velocity_observer_body": v_obs,
            "residual": residual,
            "mode": np.where(healthy, 0, 1),
        }


class HacController(_LowPolicyHistory):
    """Low level + the learned high level (HAC), batched over the robots.

    Each step the residual policy reads o'_t (from the environment's observation, the
    scheduled command, the low level's previous latent, the previous residual and
    action, and (alpha, beta) when conditioned) and proposes a'_t; with
    ``feed_back`` the low level's newest observation carries c*_t = c_t + a'_t (as
    in stage-two training) and the environment keeps adding a'_t, otherwise a'_t is
    only recorded (the paper's compliance experiment). A policy trained with
    ``force_input="observer"`` is fed the model-based observer's trunk-frame force (an
    :class:`ObserverBank`, every physics sample; zero while a robot's observer is not
    healthy) through the policy's ``ForceInputFilter``; the raw estimate is recorded.

    Args:
        policy: the low-level ``HacActorCritic``.
        high: the ``HighLevelActorCritic``.
        conditioned: the high level observes (alpha, beta).
        alpha, beta: the impedance given to a conditioned policy.
        feed_back: apply a'_t (True) or only record it.
        name: registry name.
    """

    modes: tuple[str, ...] = ()

    def __init__(
        self,
        policy,
        high,
        conditioned: bool,
        alpha: float,
        beta: float,
        feed_back: bool = True,
        name: str = "hac",
    ):
        self.policy = policy.eval()
        self.high = high.eval()
        self.conditioned = conditioned
        self.alpha, self.beta = float(alpha), float(beta)
        self.feed_back = bool(feed_back)
        self.name = name
        force_input = getattr(self.high.config, "force_input", "latent")
        self.observers = ObserverBank() if force_input == "observer" else None
        self.force_filter_tau = float(getattr(self.high.config, "force_filter_tau", 0.0))

    def reset(self, env) -> None:
        _check_policy(self.policy, env)
        n = env.num_envs
        if self.observers is not None:
            from hybrid_hac.compliance.residual_policy import ForceInputFilter

            self.observers.reset(env)
            self.force_filter = ForceInputFilter(n, self.force_filter_tau, env.dt)
        env.set_command_offset(0.0)
        self.residual = np.zeros((n, 3))
        with torch.inference_mode():
            h = torch.from_numpy(np.ascontiguousarray(env.history, dtype=np.float32))
            self.latent = self.policy.latent(h).numpy().copy()

    def act(self, obs: dict, env) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        from hybrid_hac.policy.layouts import high_level_observation

        n = env.num_envs
        fresh = env.episode_step == 0  # a new episode started with this observation
        self.residual[fresh] = 0.0
        history = np.array(obs["history"], dtype=np.float32)
        record: dict[str, np.ndarray] = {}
        f_in = None
        if self.observers is not None:
            f_obs, v_obs, healthy = self.observers.observe(env)
            self.force_filter.reset(np.flatnonzero(fresh))
            f_in = self.force_filter.update(np.where(healthy[:, None], np.nan_to_num(f_obs), 0.0))
            record = {"force_observer_body": f_obs, "velocity_observer_body": v_obs}
        with torch.inference_mode():
            if fresh.any():
                self.latent[fresh] = self.policy.latent(torch.from_numpy(history[fresh])).numpy()
            imp = np.tile([self.alpha, self.beta], (n, 1)) if self.conditioned else None
            o_hl = high_level_observation(
                obs["policy"], env.commands, self.latent, self.residual, env.actions, imp, f_in
            )
            proposal = self.high(torch.from_numpy(o_hl)).numpy().astype(np.float64)
        # o'_t carries the policy's own a'_{t-1}, as in training (self.residual below).
        residual, history = _feed_back(env, proposal, self.feed_back)
        with torch.inference_mode():
            h = torch.from_numpy(history)
            out = self.policy.estimator_forward(h)
            actions = self.policy.action_mean(h[:, -1], out.latent).numpy().astype(np.float64)
            self.latent = out.latent.numpy().copy()
            f = (out.force_scaled * self.policy.config.force_scale).numpy().astype(np.float64)
            v = out.velocity_body.numpy().astype(np.float64)
        self.residual = proposal
        return actions, {
            "force_learned_body": f,
            "velocity_learned_body": v,
            "residual": residual,
            **record,
        }


def _rotmat_wxyz(q: np.ndarray) -> np.ndarray:
    from hybrid_hac.robot import quat_to_rotmat_wxyz

    return quat_to_rotmat_wxyz(np.asarray(q, float))


class HacHybridController:
    """The supervised ``HybridController`` (one per robot) driving the environment.

    Each robot's controller gets the last physics sample of the previous policy step
    (5 ms before the observation instant; at the first step a sample built from the
    reset state with zero torque) and the scheduled command; its joint targets are
    turned back into env actions ``(q* - q_default) / action_scale``. It builds its
    own (noise-free) observation history. Limitation: the environment's PD gains are
    fixed, so the SAFE mode's softer gains are not applied in simulation (the hold
    targets are).

    Args:
        factory: ``() -> HybridController`` (a fresh one per robot).
        name: registry name.
    """

    modes: tuple[str, ...] = ("learned", "analytic", "no_compliance", "safe")

    def __init__(self, factory: Callable[[], Any], name: str = "hac-hybrid"):
        self.factory = factory
        self.name = name
        self.controllers: list = []

    def reset(self, env) -> None:
        self.controllers = [self.factory() for _ in range(env.num_envs)]
        env.set_command_offset(0.0)

    def _first_sample(self, env, i: int):
        from hybrid_hac.estimation.types import ProprioSample

        sl, lay = env.sl, env.layout
        qpos = env.state[i, sl.qpos]
        qvel = env.state[i, sl.qvel]
        quat = qpos[3:7] / np.linalg.norm(qpos[3:7])
        R = _rotmat_wxyz(quat)
        return ProprioSample(
            joint_pos=qpos[lay.qpos_joints].copy(),
            joint_vel=qvel[lay.qvel_joints].copy(),
            joint_torque=np.zeros(len(lay.qvel_joints)),
            gyro=qvel[3:6].copy(),
            accel=R.T @ np.array([0.0, 0.0, 9.81]),
            quat_wxyz=quat,
            timestamp=None,  # repeated as its own intermediates: no time of its own
        )

    def act(self, obs: dict, env) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        n = env.num_envs
        proprio = env.proprio()
        actions = np.zeros((n, 12))
        f_l = np.full((n, 3), np.nan)
        v_l = np.full((n, 3), np.nan)
        f_o = np.full((n, 3), np.nan)
        v_o = np.full((n, 3), np.nan)
        f_f = np.full((n, 3), np.nan)
        residual = np.zeros((n, 3))
        mode = np.full(n, -1)
        q0 = env.robot.default_joint_pos
        scale = env.cfg.action_scale
        for i, c in enumerate(self.controllers):
            extra = c.config.observer_substeps - 1
            if env.episode_step[i] == 0 or not proprio:
                c.reset()
                sample = self._first_sample(env, i)
                intermediate = [sample] * extra
            else:
                dec = proprio["time"].shape[1]
                sample = _sample(proprio, i, dec - 1, False)
                # the physics samples before it (the observer runs at 200 Hz)
                intermediate = [
                    _sample(proprio, i, k, False) for k in range(dec - 1 - extra, dec - 1)
                ]
            out = c.step(sample, env.commands[i], intermediate)
            actions[i] = (np.asarray(out.joint_targets) - q0) / scale
            residual[i] = out.residual
            mode[i] = self.modes.index(str(out.mode)) if str(out.mode) in self.modes else -1
            if out.learned is not None:
                f_l[i] = out.learned.force_body
                R = _rotmat_wxyz(sample.quat_wxyz)
                v_l[i] = R.T @ out.learned.base_velocity_world
            f_o[i] = out.observer.force_body
            R = _rotmat_wxyz(sample.quat_wxyz)
            v_o[i] = R.T @ out.observer.base_velocity_world
            if out.fused is not None and out.fused.healthy:
                f_f[i] = out.fused.force_body
        return actions, {
            "force_learned_body": f_l,
            "velocity_learned_body": v_l,
            "force_observer_body": f_o,
            "velocity_observer_body": v_o,
            "force_fused_body": f_f,
            "residual": residual,
            "mode": mode,
        }


# --------------------------------------------------------------------- registry
def _load_low(scenario: Scenario, low: str | Path | None, policy):
    if policy is not None:
        return policy
    from hybrid_hac.policy.checkpoint import load_low_level

    path = resolve_checkpoint(low or scenario.low_checkpoint, DEFAULT_LOW, "low-level")
    pol, _, _ = load_low_level(path)
    return pol


def _make_low(scenario, low, high, policy, baselines):
    return HacLowController(_load_low(scenario, low, policy))


def _baseline_path(name: str, baselines) -> Path:
    ref = (baselines or {}).get(name)
    default = BASELINE_CHECKPOINTS[name]
    try:
        return resolve_checkpoint(ref, default, f"{name} baseline")
    except CheckpointError as exc:
        raise CheckpointError(
            f"controller {name!r} needs its trained checkpoint: {exc} (train it with "
            f"`{_TRAIN_HINT[name]}` and pass --baseline {name}=PATH)"
        ) from exc


class DccController(HacLowController):
    """The DCC-style baseline: a low-level policy trained with recovery stages (preset
    ``dcc``: :mod:`hybrid_hac.sim.stages`, a 2-step history, a velocity estimate and no
    force head), run as HAC-Low runs. It makes no force estimate: its record's learned
    force is ``nan``."""

    def __init__(self, policy, name: str = "dcc"):
        super().__init__(policy, name)

    def act(self, obs: dict, env) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        actions, record = super().act(obs, env)
        record["force_learned_body"] = np.full((env.num_envs, 3), np.nan)
        return actions, record


def _baseline_low(name: str, baselines, policy):
    """A baseline that is a low-level checkpoint: ``policy`` if given, else loaded."""
    if policy is not None:
        return policy
    from hybrid_hac.policy.checkpoint import load_low_level

    return load_low_level(_baseline_path(name, baselines))[0]


def _make_low_scratch(scenario, low, high, policy, baselines):
    policy = _baseline_low("hac-low-scratch", baselines, policy)
    return HacLowController(policy, name="hac-low-scratch")


def _make_dcc(scenario, low, high, policy, baselines):
    return DccController(_baseline_low("dcc", baselines, policy))


class PaLocoController:
    """The PA-LOCO-style baseline (:mod:`hybrid_hac.policy.paloco`): the student
    encoder over the 50-step history, its actor and (``use_residual``) the residual;
    or, ``teacher``, the teacher on the privileged observation (simulation only). It
    makes no force or velocity estimate in physical units: those records are ``nan``.

    Args:
        net: a ``PaLocoNetworks`` (eval mode is set here).
        use_residual: add the residual actor (a residual-stage checkpoint).
        teacher: act with the teacher instead.
        name: registry name.
    """

    modes: tuple[str, ...] = ()

    def __init__(self, net, use_residual: bool, teacher: bool = False, name: str = "pa-loco"):
        self.net = net.eval()
        self.use_residual = bool(use_residual)
        self.teacher = bool(teacher)
        self.name = name

    @property
    def history_length(self) -> int:
        return int(self.net.config.history_len)

    @property
    def force_history_length(self) -> int:
        """Force entries of the privileged observation the teacher was trained on."""
        return dict(self.net.config.critic_layout.parts)["force_history"] // 3

    def reset(self, env) -> None:
        c = self.net.config
        if (env.history_length, env.obs_dim) != (c.history_len, c.obs_dim):
            raise CheckpointError(
                f"{self.name} expects a history of {c.history_len} x {c.obs_dim} "
                f"observations; the environment gives {env.history_length} x {env.obs_dim}"
            )
        if self.teacher and env.critic_obs_layout.signature() != c.critic_signature:
            raise CheckpointError(
                f"{self.name}: the environment's privileged observation "
                f"({env.critic_obs_layout.signature()}) is not the teacher's "
                f"({c.critic_signature})"
            )
        env.set_command_offset(0.0)

    def act(self, obs: dict, env) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        history = torch.from_numpy(np.ascontiguousarray(obs["history"], dtype=np.float32))
        critic = None
        if self.teacher:
            critic = torch.from_numpy(np.ascontiguousarray(obs["critic"], dtype=np.float32))
        actions = self.net.act_inference(history, self.use_residual, critic)
        n = env.num_envs
        return actions.numpy().astype(np.float64), {
            "force_learned_body": np.full((n, 3), np.nan),
            "velocity_learned_body": np.full((n, 3), np.nan),
            "residual": np.zeros((n, 3)),
        }


def _make_paloco(teacher: bool):
    def make(scenario, low, high, policy, baselines):
        from hybrid_hac.policy.paloco import PaLocoNetworks, load_paloco

        name = "pa-loco-teacher" if teacher else "pa-loco"
        if policy is not None:
            # a caller's networks, or (given another kind of policy: an untrained run)
            # untrained ones of the training configuration's sizes
            if not isinstance(policy, PaLocoNetworks):
                from hybrid_hac.config import replace
                from hybrid_hac.rl.paloco_train import PaLocoTrainConfig

                cfg = PaLocoTrainConfig()
                sig = cfg.env.critic_layout().signature()
                policy = PaLocoNetworks(replace(cfg.network, critic_signature=sig))
            return PaLocoController(policy, not teacher, teacher, name)
        net, meta = load_paloco(
            _baseline_path("pa-loco", baselines), stage="teacher" if teacher else "student"
        )
        residual = meta["paloco_stage"] == "residual"
        if not teacher and not residual:
            log.info("%s: a student-stage checkpoint: the student alone, no residual", name)
        return PaLocoController(net, residual, teacher, name)

    return make


def _make_analytic(scenario, low, high, policy, baselines):
    h = scenario.high_level
    return HacAnalyticController(_load_low(scenario, low, policy), h.law, h.feed_back)


def _make_hac(scenario, low, high, policy, baselines):
    ref = high or scenario.high_checkpoint
    try:
        path = resolve_checkpoint(ref, DEFAULT_HIGH, "high-level")
    except CheckpointError as exc:
        raise CheckpointError(
            f"controller 'hac' needs a trained high-level policy: {exc} "
            "(stage two is not trained yet; train it and pass --high)"
        ) from exc
    from hybrid_hac.compliance.residual_policy import (
        check_low_level_pairing,
        load_high_level_policy,
        warn_if_trained_on_another_low_level,
    )

    net, meta = load_high_level_policy(path)
    h = scenario.high_level
    low_policy = _load_low(scenario, low, policy)
    conditioned = bool(meta.get("impedance_conditioned", False))
    check_low_level_pairing(net, conditioned, low_policy)
    warn_if_trained_on_another_low_level(meta, low_policy)
    return HacController(low_policy, net, conditioned, h.law.alpha, h.law.beta, h.feed_back)


def _make_hybrid(scenario, low, high, policy, baselines):
    """One :class:`~hybrid_hac.compliance.HybridController` per robot, loaded as a user
    loads it (:meth:`~hybrid_hac.compliance.HybridController.from_pretrained`: the
    checkpoints' deploy facts and robot, the law the high level was trained against);
    ``policy`` (an untrained low level, for smoke tests) is used as it is."""
    from hybrid_hac.compliance.controller import ControllerConfig, HybridController

    ref = high or scenario.high_checkpoint
    if ref is None and (ASSETS_DIR / f"{DEFAULT_HIGH}.pt").is_file():
        ref = DEFAULT_HIGH  # an explicit high level must exist; the default may be absent
    if ref is None:
        log.info("hac-hybrid: no high-level checkpoint; the best mode is ANALYTIC")
    h = scenario.high_level
    # The simulator gives every physics sample: the observer takes all of them.
    cfg = ControllerConfig(
        law=h.law,
        observer_substeps=scenario_env_config(scenario).decimation,
        apply_residual=h.feed_back,
    )
    compliance = "hybrid" if ref is not None else "analytic"
    if policy is None:
        low_path = resolve_checkpoint(low or scenario.low_checkpoint, DEFAULT_LOW, "low-level")
        high_path = None if ref is None else resolve_checkpoint(ref, DEFAULT_HIGH, "high-level")
        # The scenario's high_level settings are hac-analytic's and a conditioned
        # policy's inputs; with a high level the fallback is the law it was trained
        # against (from_pretrained replaces them; not a user's choice: no warning).
        with _quiet("hybrid_hac.compliance.controller"):
            template = HybridController.from_pretrained(
                low_path, high_path, cfg, compliance=compliance
            )
    else:
        from hybrid_hac.compliance.residual_policy import load_high_level_policy
        from hybrid_hac.robot import load_robot

        high_policy, conditioned = None, False
        if ref is not None:
            high_policy, meta = load_high_level_policy(
                resolve_checkpoint(ref, DEFAULT_HIGH, "high-level")
            )
            conditioned = bool(meta.get("impedance_conditioned", False))
        template = HybridController(load_robot("go1"), policy, high_policy, cfg, conditioned)

    def factory():
        t = template
        return HybridController(t.robot, t.low, t.high, t.config, t.conditioned, t.deploy)

    return HacHybridController(factory)


class _quiet:
    """Lower ``logger``'s warnings to nothing for the block (a replaced setting that
    the evaluation, not a user, chose)."""

    def __init__(self, logger: str):
        self._logger = logging.getLogger(logger)

    def __enter__(self):
        self._level = self._logger.level
        self._logger.setLevel(logging.ERROR)

    def __exit__(self, *exc):
        self._logger.setLevel(self._level)


CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "hac-low": _make_low,
    "hac-analytic": _make_analytic,
    "hac": _make_hac,
    "hac-hybrid": _make_hybrid,
    "dcc": _make_dcc,
    "pa-loco": _make_paloco(teacher=False),
    "pa-loco-teacher": _make_paloco(teacher=True),
    "hac-low-scratch": _make_low_scratch,
}
"""name -> factory ``(scenario, low, high, policy, baselines) -> Controller``."""
assert tuple(CONTROLLERS) == CONTROLLER_NAMES


def make_controller(
    name: str,
    scenario: Scenario,
    low: str | Path | None = None,
    high: str | Path | None = None,
    policy=None,
    baselines: dict[str, str | Path] | None = None,
) -> Controller:
    """Build a registered controller.

    Args:
        name: one of :data:`CONTROLLERS`.
        scenario: supplies the high-level settings and default checkpoints.
        low: low-level checkpoint (path or shipped name); default the scenario's, then
            ``go1_low``.
        high: high-level checkpoint, likewise (``go1_high_b10``).
        policy: an already built low-level ``HacActorCritic`` (e.g. randomly
            initialised for tests); overrides ``low`` (and a baseline's checkpoint).
        baselines: baseline name -> checkpoint (path or shipped name); default
            :data:`BASELINE_CHECKPOINTS`.

    Raises:
        ConfigError: unknown name, or a controller that cannot be built yet.
        CheckpointError: a checkpoint that is missing or does not fit.
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"controller: unknown {name!r}; expected one of {list(CONTROLLERS)}")
    return CONTROLLERS[name](scenario, low, high, policy, baselines)


def build_controllers(
    scenario: Scenario,
    selection: list | tuple | None = None,
    low: str | Path | None = None,
    high: str | Path | None = None,
    policy=None,
    baselines: dict[str, str | Path] | None = None,
) -> list[Controller]:
    """The controllers a scenario runs, built (the runner's and the CLI's one path).

    Args:
        scenario: the experiment.
        selection: items to build, in order: registered names, labels of the
            scenario's variants, :class:`~hybrid_hac.eval.scenario.ControllerVariant`
            objects or already built controllers; ``None`` = the scenario's
            ``controllers`` then its ``variants``.
        low, high: checkpoints, as for :func:`make_controller` (a variant's own
            ``high_checkpoint`` wins over ``high``).
        policy: an already built low level for every controller (smoke tests).
        baselines: baseline checkpoints, as for :func:`make_controller`.

    Raises:
        ConfigError: an item that is neither a name nor one of the scenario's labels
            (the message lists them), or two controllers with the same name.
    """
    by_label = {v.label: v for v in scenario.variants}
    items = [*scenario.controllers, *scenario.variants] if selection is None else list(selection)
    built: list[Controller] = []
    for item in items:
        if isinstance(item, str) and item in by_label:
            item = by_label[item]
        if isinstance(item, ControllerVariant):
            c = make_controller(
                item.controller,
                item.scenario_for(scenario),
                low=item.low_checkpoint or low,
                high=item.high_checkpoint or high,
                policy=policy,
                baselines=baselines,
            )
            c.name = item.label
        elif isinstance(item, str):
            if item not in CONTROLLERS:
                raise ConfigError(
                    f"controllers: unknown {item!r}; expected one of "
                    f"{list(CONTROLLERS) + list(by_label)}"
                )
            c = make_controller(
                item, scenario, low=low, high=high, policy=policy, baselines=baselines
            )
        else:
            c = item
        built.append(c)
    names = [c.name for c in built]
    if len(set(names)) != len(names):
        raise ConfigError(f"controllers: names must be unique, got {names}")
    return built
