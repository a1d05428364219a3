"""The deployable 50 Hz loop body: :class:`HybridController`.

A robot driver calls :meth:`HybridController.step` once per control period with one
:class:`~hybrid_hac.estimation.ProprioSample` and the user's velocity command
``c = [vx, vy, wz]`` (trunk frame, as the low level was trained); it returns the joint
position targets (and the PD gains to apply) plus a record of what every part
estimated and decided. The controller holds all history itself (observation history,
last actions, the observer's state).

One step, in order:

1. check the sample: wrong shapes are programming errors and raise; NaN, inf, a
   non-unit quaternion or a frozen stream are faults and are handled (never raise):
   the :class:`~hybrid_hac.compliance.ladder.DegradationLadder` chooses by what is
   still known whether the low-level policy walks (on substituted body rates when the
   gyro alone is bad), bridges a fault by replaying the last gait cycle, or folds the
   legs, sits the robot down and stands it up again (its module docstring lists the
   rungs);
2. the model-based observer (momentum observer + contact QP + velocity KF) updates;
3. the learned estimate comes from the low-level encoder's latent of the previous
   step ``l_{t-1}`` (the high level's input, paper eq. o'_t);
4. the high-level residual policy, if any, proposes ``a'_t`` from ``o'_t``;
5. the :class:`~hybrid_hac.compliance.supervisor.Supervisor` chooses the mode:
   ``LEARNED`` (use a'_t), ``ANALYTIC`` (the admittance law on the observer's
   force), ``NO_COMPLIANCE`` (a' = 0) or ``SAFE`` (the policies are not fed: the
   ladder's rung drives the joints);
6. ``c*_t = c_t + a'_t`` enters the low-level observation o_t (``a'_t`` handed over
   smoothly across mode changes: :class:`~hybrid_hac.compliance.transfer.ResidualTransfer`);
   the low-level policy gives a_t and the joint targets
   ``q* = q_default + action_scale * a_t``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

import numpy as np
import torch

from hybrid_hac.compliance.admittance import AdmittanceLaw, limit_residual, residual_command
from hybrid_hac.compliance.ladder import DegradationLadder, LadderConfig, Rung
from hybrid_hac.compliance.predictor import StatePredictor
from hybrid_hac.compliance.supervisor import (
    Decision,
    Mode,
    StreamMonitor,
    Supervisor,
    SupervisorConfig,
    implausible_values,
)
from hybrid_hac.compliance.transfer import ResidualTransfer
from hybrid_hac.errors import CheckpointError, ConfigError, InputError
from hybrid_hac.estimation.external_force_observer import ExternalForceObserver, ObserverConfig
from hybrid_hac.estimation.fusion import ForceFusion, FusionConfig
from hybrid_hac.estimation.learned import learned_force_estimate
from hybrid_hac.estimation.types import SAMPLE_SHAPES, ForceEstimate, ProprioSample
from hybrid_hac.policy.checkpoint import PAPER_DEPLOY, DeployInfo, resolve_checkpoint
from hybrid_hac.policy.layouts import build_policy_obs, policy_layout
from hybrid_hac.robot import RobotModel, load_robot, quat_to_rotmat_wxyz

__all__ = [
    "ControlOutput",
    "ControllerConfig",
    "HybridController",
    "align_with_high_level",
    "limit_residual",
    "with_calibrated_observer",
]

log = logging.getLogger(__name__)

ZERO_TORQUE_NOTE = (
    "joint_torque is all zero: no joint carries the robot's weight, so the observer reads "
    "it as an external force (give the sample the measured motor torques)"
)
"""Appended to :attr:`ControlOutput.reason` for a sample whose torques are all zero."""

_TRAINED_LAW = ("form", "threshold_on")
_TRAINED_IMPEDANCE = ("alpha", "beta")


BRIDGE_ESTIMATE_AGE = 0.1
"""The oldest healthy observer estimate the model bridge starts from [s]."""

InferenceMode = Literal["auto", "onnx", "jit", "eager"]
INFERENCE_MODES: tuple[str, ...] = get_args(InferenceMode)
"""The values of :attr:`ControllerConfig.inference`."""


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of the deployed controller.

    Attributes:
        law: the analytic admittance law
            (:class:`~hybrid_hac.compliance.admittance.AdmittanceLaw`: threshold alpha
            [N], impedance beta [N s/m], form, threshold norm, bound): the fallback, and
            the inputs of an impedance-conditioned policy. Default: the paper's
            ``alpha = beta = 10``, paper form, bounded at 1.5 m/s. With a high-level
            policy, ``alpha``/``beta`` (a dedicated policy's), ``form`` and
            ``threshold_on`` are the law it was trained against: see
            :func:`align_with_high_level`, which :meth:`HybridController.from_pretrained`
            applies. ``max_correction`` is not aligned: it is the fallback's own safety
            bound, tighter than the policy's 3 m/s output box (with 3 m/s the
            supervised hybrid kept 28 of 32 robots under the cable-pulley's 44 N pull
            instead of 32).
        observer: the model-based observer's settings
            (:class:`~hybrid_hac.estimation.external_force_observer.ObserverConfig`;
            the controller runs it non-strict: a bad sample makes it unhealthy).
        observer_substeps: sensor samples the observer gets per control period: the
            one :meth:`HybridController.step` takes plus ``observer_substeps - 1``
            earlier ones passed as ``intermediate`` (a driver with a 200 Hz state
            stream: 4). The observer runs at the control period (the low-level
            checkpoint's :attr:`~hybrid_hac.policy.checkpoint.DeployInfo.dt`) divided
            by ``observer_substeps``; at 50 Hz
            alone it misses what happens within a 20 ms interval (on a trotting Go1
            in MuJoCo: 7-13 N RMS at 50 Hz against 1.3-1.5 N at 200 Hz).
        ladder: what the joints do when the data fail
            (:class:`~hybrid_hac.compliance.ladder.LadderConfig`).
        inference: how the policies run at batch 1: ``"onnx"`` (ONNX Runtime, one
            thread: the lowest latency), ``"jit"`` (frozen TorchScript graphs, 3x
            faster than eager), ``"eager"`` (plain modules, to inspect or patch them),
            or ``"auto"`` (onnx when onnxruntime is installed, else jit). The graphs
            are exported from the same modules; a test checks all modes agree.
        supervisor: the supervisor's thresholds.
        command_limits: ``((vx_lo, vx_hi), (vy_lo, vy_hi), (wz_lo, wz_hi))``: the
            applied residual is cut so that ``command + residual`` stays inside these
            ranges (``"trained"``, the default: the ranges the low level was trained
            on, its :attr:`~hybrid_hac.policy.checkpoint.DeployInfo.command_ranges`; a
            user command already outside them is left as it is, and the residual does
            not push it further out: :func:`limit_residual`); ``None``: no cut. The
            law's bound exceeds the trained lateral range (+-1 m/s): under the
            cable-pulley's 44 N pull an uncut residual asked for 1.5 m/s sideways and
            every robot fell.
        apply_residual: add the residual to the command (the deployed behaviour);
            False computes and reports it, uncut by ``command_limits``, but walks on
            the user's command (an evaluation that records the correction only).
        fusion: the third estimate, the learned and the model-based forces fused by
            their errors (:class:`~hybrid_hac.estimation.fusion.FusionConfig`), reported
            as :attr:`ControlOutput.fused` and used by nothing else (the supervisor
            compares the two it fuses); ``None``: not computed.
        transfer_time: a change of supervisor mode hands the applied residual over to
            the new mode's linearly over this much walking time [s]
            (:class:`~hybrid_hac.compliance.transfer.ResidualTransfer`); 0 switches at
            once. Not applied with ``apply_residual`` False (the correction is
            reported as the mode computed it).
        model_bridge: on the ladder's ``BRIDGE`` and ``STOP`` the low-level policy
            walks on at zero command on the robot's model carried on from the last
            good sample (:class:`~hybrid_hac.compliance.predictor.StatePredictor`:
            the observer's velocity and force, the IMU's orientation while it reads),
            the replayed gait cycle its fallback; when the data return the observer
            restarts from the prediction's velocity. False: the replay alone.
        blind_bridge: the model bridge also runs blind (a frozen stream, a bad IMU:
            the prediction alone, no orientation to hold it to the robot); False
            hands such faults to the replay, the model bridge keeping the faults of
            the joints alone. Blind, the prediction is as good as the model: on the
            plant-mismatch benchmark's ``all`` plant the fault trials of a frozen
            stream fell 12 times in 120 with it and 6 with the replay uncalibrated,
            1 and 6 calibrated, on the exact model 1 and 2 (``docs/benchmarks.md``);
            set False for a robot whose model is not calibrated.
        learned_force: a proprioceptive force estimator (shipped name, e.g.
            ``"go1_force_net"``, or the path of its file;
            :class:`~hybrid_hac.estimation.proprio_force.ProprioForceEstimator`) whose
            force replaces the policy's force head in the learned estimate: the one
            the supervisor compares with the observer's, the fusion fuses and the
            analytic fallback may act on. It reads the joints' torques and the
            accelerometer besides what the policy reads, over this step's samples
            (the intermediate ones included), never the observer; the velocity stays
            the policy head's, and the high-level policy reads the policy's own latent
            as it was trained to. The fusion then weighs it by the error its training
            record measured, unless ``fusion.sigma_learned`` was set.
            ``None`` (the default): the force head's (the paper's).
    """

    law: AdmittanceLaw = field(default_factory=lambda: AdmittanceLaw(max_correction=1.5))
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    observer_substeps: int = 1
    ladder: LadderConfig = field(default_factory=LadderConfig)
    inference: InferenceMode = "auto"
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    command_limits: tuple[tuple[float, float], ...] | Literal["trained"] | None = "trained"
    apply_residual: bool = True
    fusion: FusionConfig | None = field(default_factory=FusionConfig)
    transfer_time: float = 1.0
    model_bridge: bool = True
    blind_bridge: bool = True
    learned_force: str | None = None


def with_calibrated_observer(
    config: ControllerConfig, settings: dict, warn: bool = True
) -> ControllerConfig:
    """``config`` with the observer settings a calibration names
    (:attr:`~hybrid_hac.estimation.calibration.Calibration.observer`).

    A field of ``config.observer`` at its :class:`ObserverConfig` default takes the
    calibration's value (logged at info level); one the config set away from its
    default is the user's choice and is kept (a warning names both values, with
    ``warn``).

    Raises:
        ConfigError: a setting :class:`ObserverConfig` does not have (named).
    """
    known = {f.name for f in dataclasses.fields(ObserverConfig)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise ConfigError(
            f"calibration observer settings: unknown {unknown}; expected fields of "
            f"ObserverConfig ({', '.join(sorted(known))})"
        )
    default = ObserverConfig()
    changes = {}
    for k, v in settings.items():
        current = getattr(config.observer, k)
        if current == getattr(default, k):
            changes[k] = v
            log.info("ObserverConfig.%s: %r from the calibration", k, v)
        elif current != v:
            log.log(
                logging.WARNING if warn else logging.INFO,
                "ObserverConfig.%s: the config's %r kept; the calibration names %r",
                k,
                current,
                v,
            )
    if not changes:
        return config
    return dataclasses.replace(config, observer=dataclasses.replace(config.observer, **changes))


def align_with_high_level(
    config: ControllerConfig, meta: dict, warn: bool = True
) -> ControllerConfig:
    """``config`` with the admittance law a high-level checkpoint was trained against.

    The analytic fallback must be the learned policy's own target law, or every switch
    between ``LEARNED`` and ``ANALYTIC`` jumps the command (at 15 N a b10 policy trained
    on the continuous law gives 0.5 m/s; the paper form at the same (10, 10) 2.5 m/s).
    ``form`` and ``threshold_on`` are facts of every checkpoint's training; ``alpha``
    and ``beta`` are those of a dedicated policy (an impedance-conditioned one takes
    them as inputs: the config's are kept). The law's bound (``max_correction``) stays
    the config's: a safety bound of the fallback, tighter than the policy's output box
    (above it a switch to the fallback steps the command down, toward resisting).

    Args:
        config: the requested settings.
        meta: :func:`~hybrid_hac.compliance.residual_policy.load_high_level_policy`'s metadata
            (``impedance_conditioned``, and ``law``: the
            :class:`~hybrid_hac.compliance.admittance.AdmittanceLaw` it was trained
            against; without one the config is returned unchanged).
        warn: log a warning for each replaced setting the config set away from its
            default (the user asked for something else); the others, and all with
            False, are logged at info level.

    Returns:
        the config with those settings of its ``law`` replaced.
    """
    trained = meta.get("law")
    if trained is None:
        return config
    keys = _TRAINED_LAW
    if not meta.get("impedance_conditioned", False):
        keys = keys + _TRAINED_IMPEDANCE
    law = config.law
    changes = {k: getattr(trained, k) for k in keys if getattr(law, k) != getattr(trained, k)}
    default = ControllerConfig().law
    for k, v in changes.items():
        asked = getattr(law, k) != getattr(default, k)
        log.log(
            logging.WARNING if warn and asked else logging.INFO,
            "ControllerConfig.law.%s: %r replaced by %r, the law the high-level policy was "
            "trained against (its analytic fallback must be the same law)",
            k,
            getattr(law, k),
            v,
        )
    return dataclasses.replace(config, law=law.replace(**changes)) if changes else config


@dataclass(frozen=True)
class ControlOutput:
    """What one control step produced.

    Attributes:
        joint_targets: (12,) position targets [rad], canonical order.
        kp, kd: (12,) PD gains to apply with them.
        action: (12,) low-level policy action a_t (zeros in SAFE).
        command: (3,) the user's command c_t.
        residual: (3,) a'_t applied, the transfer's offset included (zeros while the
            policies are not fed; with ``apply_residual=False``: computed, not applied,
            and not cut by ``command_limits``).
        final_command: (3,) c*_t = c_t + a'_t.
        learned: the learned estimate (from l_{t-1}), or None.
        observer: the model-based estimate.
        proposed_residual: (3,) the learned policy's proposal, or None.
        mode: the supervisor's mode (``SAFE`` whenever the policies are not fed).
        reason: why.
        t: control time [s].
        rung: what drove the joints (:class:`~hybrid_hac.compliance.ladder.Rung`).
        fused: the two estimates fused (:mod:`hybrid_hac.estimation.fusion`), or None
            (``ControllerConfig.fusion = None``).
    """

    joint_targets: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    action: np.ndarray
    command: np.ndarray
    residual: np.ndarray
    final_command: np.ndarray
    learned: ForceEstimate | None
    observer: ForceEstimate
    proposed_residual: np.ndarray | None
    mode: Mode
    reason: str
    t: float
    rung: Rung = Rung.WALK
    fused: ForceEstimate | None = None


class HybridController:
    """The supervised hybrid compliance controller (see the module docstring).

    Args:
        robot: the robot description.
        low_policy: the low-level ``HacActorCritic`` (trained or randomly initialised
            with the right layout).
        high_policy: the high-level ``HighLevelActorCritic`` or None (then the best
            mode is ANALYTIC).
        config: the controller's settings.
        impedance_conditioned: the high-level policy takes [alpha, beta] as inputs.
        deploy: the low level's training facts (control period, action scale and
            clip, clock, history, command ranges); :func:`from_pretrained` passes the
            checkpoint's, ``None`` takes the paper's (:data:`PAPER_DEPLOY`).
    """

    def __init__(
        self,
        robot: RobotModel,
        low_policy,
        high_policy=None,
        config: ControllerConfig | None = None,
        impedance_conditioned: bool = False,
        deploy: DeployInfo | None = None,
    ):
        self.robot = robot
        self.config = cfg = config or ControllerConfig()
        self.deploy = deploy or PAPER_DEPLOY
        self.dt = self.deploy.dt
        """Control period [s]."""
        self.command_limits = (
            self.deploy.command_ranges if cfg.command_limits == "trained" else cfg.command_limits
        )
        self.low = low_policy.eval()
        self.high = high_policy.eval() if high_policy is not None else None
        self.conditioned = impedance_conditioned
        self.layout = policy_layout(robot.num_joints)
        hist_len, obs_dim = self.low.history_shape
        if obs_dim != self.layout.size:
            raise CheckpointError(
                f"low-level policy expects {obs_dim} observation values; this code builds "
                f"{self.layout.size} ({self.layout.signature()})"
            )
        self.history_length = hist_len
        if self.high is not None:
            from hybrid_hac.compliance.residual_policy import check_low_level_pairing

            check_low_level_pairing(self.high, impedance_conditioned, self.low)
        self._infer_low, self._infer_high = _inference_functions(
            self.low, self.high, hist_len, obs_dim, self._high_obs_dim(), cfg.inference
        )
        if cfg.observer_substeps < 1:
            raise InputError(f"observer_substeps: expected >= 1, got {cfg.observer_substeps}")
        self.observer = ExternalForceObserver(
            robot, self.dt / cfg.observer_substeps, cfg.observer, strict=False
        )
        self.supervisor = Supervisor(cfg.supervisor)
        clock = self.deploy.clock_frequency
        self.ladder = DegradationLadder(
            robot, cfg.ladder, self.dt, clock_period=1.0 / clock if clock else None
        )
        self.transfer = ResidualTransfer(cfg.transfer_time)
        self.monitor = StreamMonitor.from_config(cfg.supervisor)
        for name in ("model_bridge", "blind_bridge"):
            if not isinstance(getattr(cfg, name), bool):
                raise ConfigError(f"{name}: expected true or false, got {getattr(cfg, name)!r}")
        self.predictor = StatePredictor(robot, self.dt) if cfg.model_bridge else None
        self.proprio_force = None
        """The proprioceptive force estimator of ``config.learned_force``, or None."""
        if cfg.learned_force is not None:
            from hybrid_hac.estimation.proprio_force import ProprioForceEstimator

            self.proprio_force = ProprioForceEstimator.from_pretrained(
                cfg.learned_force, max_force=cfg.supervisor.max_force
            )
            trained_dt = self.proprio_force.config.policy_dt
            if abs(trained_dt - self.dt) > 1e-9:
                raise ConfigError(
                    f"learned_force {cfg.learned_force!r}: trained at a {trained_dt} s policy "
                    f"period; this controller runs at {self.dt} s"
                )
        fusion_cfg = cfg.fusion
        measured = self.proprio_force.measured_error() if self.proprio_force else None
        if (
            measured is not None
            and fusion_cfg is not None
            and fusion_cfg.sigma_learned == FusionConfig().sigma_learned
        ):
            # the fusion weighs the learned force by its own measured error (the default
            # is the policy head's)
            fusion_cfg = dataclasses.replace(fusion_cfg, sigma_learned=measured)
        self.fusion = ForceFusion(fusion_cfg) if fusion_cfg is not None else None
        if self.predictor is not None:
            self.ladder.carrier = "the policy on the robot's model"
        from hybrid_hac.compliance.residual_policy import ForceInputFilter

        tau = float(getattr(self.high.config, "force_filter_tau", 0.0)) if self.high else 0.0
        self._force_filter = ForceInputFilter(1, tau, self.dt)
        self.law = cfg.law
        """The analytic law in use (:meth:`set_impedance` changes it live)."""
        self.reset()

    # ----------------------------------------------------------------- set-up
    @classmethod
    def from_pretrained(
        cls,
        low: str | Path = "go1_low",
        high: str | Path | None = None,
        config: ControllerConfig | None = None,
        robot: str | None = None,
        compliance: Literal["auto", "hybrid", "analytic", "none"] = "auto",
        calibration=None,
    ) -> HybridController:
        """Load checkpoints by shipped name (``hybrid_hac/assets/<name>.pt``) or path.

        ``compliance`` chooses what runs: ``"hybrid"`` (the learned residual policy,
        the analytic law as its fallback; needs ``high``), ``"analytic"`` (the law on
        the estimates, never a learned residual), ``"none"`` (the low level alone: the
        estimators run and are reported, the command is never corrected), or
        ``"auto"``: hybrid with a high level, analytic without (logged). It sets
        ``config.supervisor.max_mode``.

        ``calibration``: a :class:`~hybrid_hac.estimation.calibration.Calibration` or
        the path of its JSON file (``hybrid-hac calibrate``): the observer's model is
        the robot with the identified parameters, and its settings those the
        calibration names (:func:`with_calibrated_observer`: the friction rule the
        parameters were identified under, the output band measured on the log); the
        policies are unchanged.

        The control period, action scale and clip, clock and command ranges are the
        low-level checkpoint's (:class:`~hybrid_hac.policy.checkpoint.DeployInfo`);
        ``robot`` defaults to the one it was trained on. With a high-level checkpoint
        the admittance law (the analytic fallback) is the one it was trained against
        (:func:`align_with_high_level`; settings of an explicit ``config`` that
        disagree are replaced with a warning).
        """
        from hybrid_hac.policy.checkpoint import load_low_level

        if compliance == "auto":
            compliance = "hybrid" if high is not None else "analytic"
            log.info("from_pretrained: compliance=%r", compliance)
        ceiling = {"hybrid": Mode.LEARNED, "analytic": Mode.ANALYTIC, "none": Mode.NO_COMPLIANCE}
        if compliance not in ceiling:
            raise InputError(
                f"compliance: expected 'auto', 'hybrid', 'analytic' or 'none', got {compliance!r}"
            )
        if compliance == "hybrid" and high is None:
            raise InputError(
                "compliance='hybrid' needs a high-level checkpoint (high=...: e.g. "
                "'go1_high_b10'); without one choose 'analytic' or 'none'"
            )
        asked = config is not None  # settings the user chose (warned about when replaced)
        base = config or ControllerConfig()
        config = dataclasses.replace(
            base, supervisor=dataclasses.replace(base.supervisor, max_mode=ceiling[compliance])
        )
        low_path = resolve_checkpoint(low, what="low-level")
        low_policy, deploy, _ = load_low_level(low_path)
        high_policy = None
        conditioned = False
        if high is not None:
            from hybrid_hac.compliance.residual_policy import (
                load_high_level_policy,
                warn_if_trained_on_another_low_level,
            )

            high_policy, meta = load_high_level_policy(resolve_checkpoint(high, what="high-level"))
            conditioned = bool(meta.get("impedance_conditioned", False))
            warn_if_trained_on_another_low_level(meta, low_policy)
            config = align_with_high_level(config, meta, asked)
        params = None
        if calibration is not None:
            from hybrid_hac.estimation.calibration import Calibration

            if not isinstance(calibration, Calibration):
                calibration = Calibration.load(calibration)
            params = calibration.params
            config = with_calibrated_observer(config, calibration.observer, asked)
        robot_model = load_robot(robot or deploy.robot, params)
        ctrl = cls(robot_model, low_policy, high_policy, config, conditioned, deploy)
        if ctrl.proprio_force is not None:
            trained = {r.get("low") for r in ctrl.proprio_force.metadata.get("runs", [])}
            name = Path(str(low)).stem
            if trained and name not in trained:
                log.warning(
                    "learned_force %r was trained on the walks of %s; this low level is %r "
                    "(another gait: its estimate may be off; train one on its walks)",
                    config.learned_force,
                    ", ".join(sorted(str(t) for t in trained)),
                    name,
                )
        return ctrl

    def set_impedance(self, alpha: float, beta: float, form: str | None = None) -> None:
        """Change (alpha, beta) live: the analytic law and an impedance-conditioned
        policy's inputs. A dedicated high-level policy keeps the impedance it was
        trained with (only the fallback changes; logged as a warning).

        Raises:
            ConfigError: alpha < 0, beta <= 0 or an unknown form (the law unchanged).
        """
        law = self.law.replace(alpha=alpha, beta=beta, form=form or self.law.form)
        if self.high is not None and not self.conditioned and law != self.law:
            log.warning(
                "set_impedance(%s, %s): the high-level policy is not impedance-conditioned; "
                "only the analytic fallback changes (the learned policy keeps its trained law)",
                alpha,
                beta,
            )
        self.law = law

    def reset(self) -> None:
        """Start over (a new episode): histories, estimators, supervisor."""
        n = self.robot.num_joints
        self.t = 0.0
        self.steps = 0
        self.clock_steps = 0
        """Control steps of the policy's gait clock (its phase input): since the reset
        or the last fresh start from a standing pose; it runs on through a bridge, whose
        replayed gait keeps the clock's phase."""
        self.last_targets = np.asarray(self.robot.default_joint_pos, dtype=np.float64).copy()
        self.history = np.zeros((self.history_length, self.layout.size), np.float32)
        self.q_prev: np.ndarray | None = None
        self.dq_prev = np.zeros(n)
        self.last_action = np.zeros(n)
        self.last_residual = np.zeros(3)
        self.latent = np.zeros(self.low.latent_size, np.float32)
        self.learned_estimate: ForceEstimate | None = None
        self.last_good: ProprioSample | None = None
        self.observer.reset()
        if self.proprio_force is not None:
            self.proprio_force.reset()
        if self.fusion is not None:
            self.fusion.reset()
        self._force_filter.reset()
        self.supervisor.reset()
        self.ladder.reset()
        self.transfer.reset()
        self.monitor.reset()
        self._gaps = 0
        self._quat_prev: np.ndarray | None = None  # the last good orientation, its time
        self._quat_prev_t = 0.0
        self._observer_good: ForceEstimate | None = None  # the last healthy one, its time
        self._observer_good_t = -math.inf
        if self.predictor is not None:
            self.predictor.running = False

    # ------------------------------------------------------------------ step
    def _check_shapes(self, sample: ProprioSample, command: np.ndarray) -> None:
        bad = [
            f"{k}: expected shape {v}, got {np.shape(getattr(sample, k))}"
            for k, v in SAMPLE_SHAPES.items()
            if np.shape(getattr(sample, k)) != v
        ]
        if np.shape(command) != (3,):
            bad.append(f"command: expected shape (3,) [vx, vy, wz], got {np.shape(command)}")
        if bad:
            raise InputError("HybridController.step: " + "; ".join(bad))

    def step(
        self, sample: ProprioSample, command, intermediate: tuple | list = ()
    ) -> ControlOutput:
        """One 50 Hz control step (see the module docstring).

        Args:
            sample: the newest sensor sample.
            command: (3,) ``[vx, vy, wz]`` [m/s, m/s, rad/s].
            intermediate: the ``observer_substeps - 1`` samples since the previous
                step, oldest first (the observer only; none when
                ``observer_substeps == 1``). A bad one makes the observer's estimate
                unhealthy for a while, as a bad ``sample`` does. Fewer are a gap the
                observer bridges (its next interval is longer); of more, the oldest
                surplus ones are dropped; either is noted in ``reason``.

        Raises:
            InputError: only for programming errors, before any state changes: wrong
                shapes, or ``intermediate`` samples with ``observer_substeps == 1``;
                bad values in the sample are faults handled by the supervisor.
        """
        command = np.asarray(command, dtype=np.float64)
        self._check_shapes(sample, command)
        cfg = self.config
        t = self.t
        intermediate = list(intermediate)
        expected = cfg.observer_substeps - 1
        if intermediate and not expected:
            raise InputError(
                f"HybridController.step: intermediate: {len(intermediate)} samples given, but "
                "observer_substeps = 1 (set ControllerConfig.observer_substeps to the sensor "
                "samples per control period)"
            )
        gap_note = ""
        if len(intermediate) != expected:
            # A jittery stream is a fault, not an error: the observer bridges the gap
            # (missing samples widen its next interval; surplus old ones are dropped and
            # counted as elapsed sample periods).
            gap_note = f"intermediate: {len(intermediate)} samples, expected {expected}"
            self._gaps += 1
            level = logging.WARNING if self._gaps in (1, 100, 10000) else logging.DEBUG
            log.log(level, "t=%.3f s: %s (%d periods so far)", t, gap_note, self._gaps)
            missing = expected - len(intermediate)
            intermediate = intermediate[-expected:]  # expected >= 1 here (checked above)
            self.observer.skip(abs(missing))
        problems = sample.problems()
        problems += implausible_values(
            sample, self.robot.velocity_limits, self.robot.torque_limits, cfg.supervisor
        )  # NaN compares as plausible: each field is named once
        bad = {p.split(":")[0].split("[")[0] for p in problems}
        if bad - {"timestamp", "contacts"}:  # the observer takes them as NaN
            sample = dataclasses.replace(
                sample,
                **{
                    k: np.full(SAMPLE_SHAPES[k], np.nan)
                    for k in bad
                    if k in SAMPLE_SHAPES
                },
            )  # fmt: skip
        command_ok = bool(np.isfinite(command).all())
        if not command_ok:
            command = np.zeros(3)
        status = self.monitor.update(sample)
        fresh = status.fresh and "timestamp" not in bad
        # What the low-level policy needs: joints, orientation (gravity), body rates
        # (substituted from the orientation's change when the gyro alone is bad).
        feedable = fresh and not bad & {"joint_pos", "joint_vel", "quat_wxyz"}
        substitute = feedable and "gyro" in bad
        why = "; ".join(problems) or (status.reason and f"stream stale: {status.reason}")
        if feedable and "gyro" in bad:
            sample = dataclasses.replace(sample, gyro=self._rates_from_orientation(sample, t))
        if "quat_wxyz" not in bad:
            self._quat_prev = np.asarray(sample.quat_wxyz, dtype=np.float64)
            self._quat_prev_t = t
        joints = None if bad & {"joint_pos"} else sample.joint_pos
        rung = self.ladder.step(t, feedable, substitute, why, joints)
        # The supervisor: the policies are fed on a walking rung; compliance needs the
        # whole sample (an IMU or torque fault takes the observer and the cross-check).
        sample_ok = rung.policy_runs
        compliance_problem = None
        if sample_ok and problems:
            compliance_problem = f"no compliance on a partial sample ({why})"
        elif sample_ok and self.ladder.fresh_start:
            compliance_problem = f"the policy started afresh ({self.ladder.changes[-1].cause})"

        if self.predictor is not None and self.predictor.running and feedable:
            # The data are back after the model bridge: the observer restarts from the
            # prediction's velocity, not the velocity of before the gap.
            self.observer.set_velocity(self.predictor.velocity_world)
            self.predictor.running = False
        for s in intermediate:
            self.observer.consume(s)
        observer_est = self.observer.update(sample)
        if observer_est.healthy:
            self._observer_good, self._observer_good_t = observer_est, t
        learned_est = self.learned_estimate  # from l_{t-1}
        if self.proprio_force is not None:
            learned_est = self._proprio_learned(learned_est, intermediate, sample, bad)

        proposal = None
        if sample_ok:
            if self.ladder.fresh_start:  # the gait starts over (after a fault)
                from_rung = self.ladder.changes[-1].from_rung
                self._restart_policy(keep_clock=from_rung in (Rung.BRIDGE, Rung.STOP))
                learned_est = None
            s_t = self._proprio_features(sample)
            if self.high is not None and compliance_problem is None:
                proposal = self._high_level(s_t, command, observer_est)
        fused = None
        if self.fusion is not None:
            q = None if "quat_wxyz" in bad else sample.quat_wxyz  # unit: checked above
            fused = self.fusion.update(self.dt, learned_est, observer_est, q)
        decision: Decision = self.supervisor.step(
            learned_est,
            observer_est,
            sample_ok,
            fresh or not sample_ok,
            proposal,
            t,
            compliance_problem=compliance_problem,
        )
        mode = decision.mode

        residual = np.zeros(3)
        if mode is Mode.LEARNED and proposal is not None:
            residual = proposal
        elif mode is Mode.ANALYTIC:
            src = learned_est if decision.force_source == "learned" else observer_est
            if src is not None and np.isfinite(src.force_body).all():
                residual = np.asarray(self.law.correction(src.force_body), dtype=np.float64)
        if rung in (Rung.SIT, Rung.DAMP, Rung.STAND):
            self.transfer.reset()  # sat down: compliance starts over from nothing
        elif cfg.apply_residual:  # continuous across mode changes (bumpless transfer)
            handed = self.transfer.step(mode, residual, sample_ok, self.dt)
            if sample_ok:  # a mode change while the ladder drives waits for the walk
                residual = handed
        residual, final_command = residual_command(
            command, residual, self.command_limits, cfg.apply_residual
        )
        if sample_ok and cfg.apply_residual:
            self.transfer.applied(residual)

        nj = self.robot.num_joints
        kp = np.full(nj, self.robot.kp)
        kd = np.full(nj, self.robot.kd)
        action = np.zeros(nj)
        reason = decision.reason
        if sample_ok:
            self._push_history(self._observation(s_t, final_command))
            action, latent, est = self._low_level(sample)
            if not np.isfinite(action).all():
                # The low-level policy is the only gait generator: the ladder takes over.
                action = np.zeros(nj)
                reason = "low-level policy output is not finite"
                rung = self.ladder.step(t, False, False, reason, sample.joint_pos)
                targets, kp, kd = self.ladder.command(t)
                mode = Mode.SAFE
                self.learned_estimate = None
            else:
                self.latent = latent
                self.learned_estimate = est
                targets = self.robot.default_joint_pos + self.deploy.action_scale * action
                self.ladder.walked(targets)
            self.q_prev = np.asarray(sample.joint_pos, dtype=np.float64)
            self.dq_prev = np.asarray(sample.joint_vel, dtype=np.float64)
            self.last_action = action
            self.last_good = sample
            self.steps += 1
            if rung is Rung.SUBSTITUTE:
                reason = f"{reason}; walking on body rates from the orientation"
        else:
            carried = None
            if self.predictor is not None:
                carried = self._model_bridge(sample, bad, fresh, rung, t)
            if carried is not None:
                self.ladder.carry(carried)
            targets, kp, kd = self.ladder.command(t)
            self.learned_estimate = None
            reason = f"{rung.value}: {why}" if why else f"{rung.value}: {decision.reason}"
            if carried is not None:
                reason = f"{reason}; the policy on the model's prediction"
        # o'_t carries the policy's own a'_{t-1} (as in stage-two training) when it acted.
        learned = mode is Mode.LEARNED and proposal is not None
        self.last_residual = proposal if learned else residual
        if not command_ok:
            reason = f"command not finite (zero used); {reason}"
        if "joint_torque" not in bad and not np.any(sample.joint_torque):
            reason = f"{reason}; {ZERO_TORQUE_NOTE}"
        if gap_note:
            reason = f"{reason}; {gap_note}"
        self.clock_steps += 1
        self.last_targets = np.asarray(targets, dtype=np.float64)
        self.t = t + self.dt
        return ControlOutput(
            joint_targets=targets,
            kp=kp,
            kd=kd,
            action=action,
            command=command,
            residual=residual,
            final_command=final_command,
            learned=learned_est,
            observer=observer_est,
            proposed_residual=proposal,
            mode=mode,
            reason=reason,
            t=t,
            rung=rung,
            fused=fused,
        )

    # ------------------------------------------------------------- internals
    def _restart_policy(self, keep_clock: bool = False) -> None:
        """The low level's state as at a reset (its history refills from the next
        observation), but for what the joints were last given: the previous action
        is the one of the last targets applied (the ladder's, after a fault), and the
        gait clock runs on when the ladder kept the gait's phase (``keep_clock``: after a
        bridge or a fold, whose replayed cycle continued it). The estimators and the
        supervisor keep theirs."""
        self.steps = 0
        if not keep_clock:
            self.clock_steps = 0
        self.q_prev = None
        clip = self.deploy.clip_actions
        a = (self.last_targets - self.robot.default_joint_pos) / self.deploy.action_scale
        self.last_action = np.clip(a, -clip, clip)
        self.last_residual = np.zeros(3)
        self.latent = np.zeros(self.low.latent_size, np.float32)
        self._force_filter.reset()

    def _push_history(self, obs: np.ndarray) -> None:
        """Append o_t (D,) to the policy's history (a fresh start fills it with o_t)."""
        self.history[:-1] = self.history[1:].copy()
        if self.steps == 0:
            self.history[:] = obs
        self.history[-1] = obs

    def _model_bridge(self, sample: ProprioSample, bad: set, fresh: bool, rung: Rung, t: float):
        """The policy's targets (12,) [rad] on the predictor's state in a ``BRIDGE`` or
        ``STOP`` step (:mod:`~hybrid_hac.compliance.predictor`), at zero command, or
        None (another rung, no state to start from, or a prediction that ended).

        The bridge's first step starts the predictor from the last sample the policy
        walked on, with the observer's trunk velocity and force (a healthy estimate
        at most :data:`BRIDGE_ESTIMATE_AGE` old, else the ladder replays: after a
        restart the observer is still settling, and the push is not known);
        every step drives it one period with the targets last applied and, while the
        orientation and gyro still read (a joints-only fault on a fresh stream), sets
        its trunk's to theirs. The policy's history goes on from the walk's."""
        pred = self.predictor
        if rung not in (Rung.BRIDGE, Rung.STOP):
            pred.running = False
            return None
        last = self.ladder.changes[-1] if self.ladder.changes else None
        if last is not None and last.t == t and last.to_rung is Rung.BRIDGE:
            est = self._observer_good
            if (
                self.last_good is None
                or self.q_prev is None
                or est is None
                or t - self._observer_good_t > BRIDGE_ESTIMATE_AGE
            ):
                # Without the observer's velocity and push of just before, the model
                # would walk the robot in a world that is not the robot's: replay.
                pred.running = False
                return None
            pred.start(self.last_good, est.base_velocity_world, est.force_world)
        if not pred.running:
            return None
        imu = fresh and not bad & {"quat_wxyz", "gyro"}
        if not imu and not self.config.blind_bridge:
            pred.running = False  # the ladder replays from here on
            return None
        pred.step(
            self.last_targets,
            sample.quat_wxyz if imu else None,
            sample.gyro if imu else None,
        )
        if not pred.running:
            log.warning("t=%.3f s: the model bridge's prediction ended (not upright)", t)
            return None
        predicted = pred.sample(sample)
        self._push_history(self._observation(self._proprio_features(predicted), np.zeros(3)))
        action, latent, _ = self._low_level(predicted)
        if not np.isfinite(action).all():
            pred.running = False
            return None
        self.latent = latent
        self.q_prev = predicted.joint_pos
        self.dq_prev = predicted.joint_vel
        self.last_action = action
        return self.robot.default_joint_pos + self.deploy.action_scale * action

    def _rates_from_orientation(self, sample: ProprioSample, t: float) -> np.ndarray:
        """(3,) trunk-frame body rates [rad/s] from the change of orientation since the
        last good one, ``2 log(q_prev^-1 q) / dt`` (zeros without one)."""
        if self._quat_prev is None or t <= self._quat_prev_t:
            return np.zeros(3)
        import pinocchio as pin

        R0 = quat_to_rotmat_wxyz(self._quat_prev)
        R1 = quat_to_rotmat_wxyz(np.asarray(sample.quat_wxyz, dtype=np.float64))
        return np.asarray(pin.log3(R0.T @ R1), dtype=np.float64) / (t - self._quat_prev_t)

    def _proprio_features(self, sample: ProprioSample) -> dict:
        q = np.asarray(sample.joint_pos, dtype=np.float64)
        dq = np.asarray(sample.joint_vel, dtype=np.float64)
        R = quat_to_rotmat_wxyz(np.asarray(sample.quat_wxyz, dtype=np.float64))
        self._R = R
        q_prev = q if self.q_prev is None else self.q_prev
        dq_prev = dq if self.q_prev is None else self.dq_prev
        q0 = self.robot.default_joint_pos
        return {
            "ang_vel": np.asarray(sample.gyro, dtype=np.float64),
            "gravity": -R[2, :],
            "q_rel": q - q0,
            "dq": dq,
            "q_rel_prev": q_prev - q0,
            "dq_prev": dq_prev,
        }

    def _observation(self, s: dict, command: np.ndarray) -> np.ndarray:
        return build_policy_obs(
            s["ang_vel"][None],
            s["gravity"][None],
            s["q_rel"][None],
            s["dq"][None],
            s["q_rel_prev"][None],
            s["dq_prev"][None],
            np.array([self.clock_steps * self.dt]),
            self.deploy.clock_frequency,
            command[None],
            self.last_action[None],
        )[0]

    def _high_obs_dim(self) -> int:
        if self.high is None:
            return 0
        return self.high.config.obs_dim

    def _low_level(self, sample: ProprioSample):
        action, f_body, v_body, latent = self._infer_low(self.history)
        clip = self.deploy.clip_actions
        action = np.clip(action, -clip, clip)
        cfg = self.low.config
        est = learned_force_estimate(
            f_body, v_body, self._R, cfg.use_force_head, self.config.supervisor.max_force
        )
        return action, latent, est

    def _proprio_learned(self, head, intermediate, sample, bad) -> ForceEstimate | None:
        """The learned estimate with the proprioceptive estimator's force (this step's
        samples) and the head's velocity; its window restarts on a bad sample."""
        if bad - {"timestamp", "contacts"}:
            self.proprio_force.restart()
            return head
        est = self.proprio_force.update([*intermediate, sample])
        if head is None:
            return None
        problems = tuple(est.problems) + (() if head.healthy else tuple(head.problems))
        return dataclasses.replace(
            head,
            force_world=est.force_world,
            force_body=est.force_body,
            healthy=est.healthy and head.healthy,
            problems=problems,
        )

    def _high_level(self, s: dict, command: np.ndarray, observer_est) -> np.ndarray:
        from hybrid_hac.policy.layouts import high_level_observation

        imp = np.array([[self.law.alpha, self.law.beta]]) if self.conditioned else None
        f_obs = None
        if getattr(self.high.config, "force_input", "latent") == "observer":
            # The observer's force, zero while it has none to give (as in training,
            # where the estimate starts at zero after a reset), through the policy's
            # input filter.
            f_obs = np.zeros((1, 3))
            if (
                observer_est is not None
                and observer_est.healthy
                and np.isfinite(observer_est.force_body).all()
            ):
                f_obs[0] = observer_est.force_body
            f_obs = self._force_filter.update(f_obs)
        obs = high_level_observation(
            self._observation(s, command)[None],
            command[None],
            self.latent[None],
            self.last_residual[None],
            self.last_action[None],
            imp,
            f_obs,
        )[0]
        return self._infer_high(obs)


def _inference_functions(low, high, hist_len: int, obs_dim: int, high_dim: int, mode: str):
    """Batch-1 inference callables: ``low(history [H, D]) -> (action (12,), f_body (3,)
    [N], v_body (3,) [m/s], latent (L,))`` and ``high(obs (D',)) -> a' (3,)``."""
    from hybrid_hac.policy.export import LowLevelExport

    if mode not in INFERENCE_MODES:
        raise ConfigError(f"inference: expected one of {INFERENCE_MODES}, got {mode!r}")
    low_mod = LowLevelExport(low).eval()
    high_mod = high
    if mode == "auto":
        try:
            import onnxruntime  # noqa: F401

            mode = "onnx"
        except ImportError:
            mode = "jit"
    if mode == "onnx":
        return _onnx_functions(low_mod, high, hist_len, obs_dim, high_dim)
    if mode == "jit":
        import warnings

        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")
            ex = torch.zeros(1, hist_len, obs_dim)
            low_mod = torch.jit.optimize_for_inference(
                torch.jit.trace(low_mod, (ex,), check_trace=False).eval()
            )
            if high is not None:
                high_mod = torch.jit.optimize_for_inference(
                    torch.jit.trace(
                        high.eval(), (torch.zeros(1, high_dim),), check_trace=False
                    ).eval()
                )

    @torch.inference_mode()
    def infer_low(history: np.ndarray):
        a, f, v, lat = low_mod(torch.from_numpy(history)[None])
        return (
            a[0].numpy().astype(np.float64),
            f[0].numpy().astype(np.float64),
            v[0].numpy().astype(np.float64),
            lat[0].numpy().copy(),
        )

    @torch.inference_mode()
    def infer_high(obs: np.ndarray) -> np.ndarray:
        return high_mod(torch.from_numpy(obs)[None])[0].numpy().astype(np.float64)

    return infer_low, (infer_high if high is not None else None)


def _onnx_functions(low_mod, high, hist_len: int, obs_dim: int, high_dim: int):
    """ONNX Runtime sessions of the two policies, one thread each, run through an I/O
    binding: the input is copied into one pre-allocated tensor and the outputs land in
    pre-allocated arrays, so a call allocates nothing in ONNX Runtime (less per call than
    ``InferenceSession.run``, whose outputs are new arrays). What is returned is a copy."""
    import io

    import onnxruntime as ort

    from hybrid_hac.policy.export import onnx_export

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1

    def bound_session(module, example, inputs, outputs):
        buf = io.BytesIO()
        onnx_export(module, example, buf, inputs, outputs)
        sess = ort.InferenceSession(buf.getvalue(), opts, providers=["CPUExecutionProvider"])
        binding = sess.io_binding()
        x = ort.OrtValue.ortvalue_from_numpy(example.numpy().astype(np.float32))
        binding.bind_ortvalue_input(inputs[0], x)
        for name in outputs:
            binding.bind_output(name)
        sess.run_with_iobinding(binding)  # the outputs' shapes, for their buffers
        outs = []
        for name, value in zip(outputs, binding.get_outputs(), strict=True):
            arr = np.empty(value.shape(), np.float32)
            binding.bind_output(name, "cpu", 0, np.float32, arr.shape, arr.ctypes.data)
            outs.append(arr)

        def run(inp: np.ndarray) -> list[np.ndarray]:
            x.update_inplace(np.ascontiguousarray(inp[None], dtype=np.float32))
            sess.run_with_iobinding(binding)
            return outs

        return run

    low_run = bound_session(
        low_mod, torch.zeros(1, hist_len, obs_dim), ["history"], ["a", "f", "v", "latent"]
    )

    def infer_low(history: np.ndarray):
        a, f, v, lat = low_run(history)
        return (
            a[0].astype(np.float64),
            f[0].astype(np.float64),
            v[0].astype(np.float64),
            lat[0].copy(),
        )

    if high is None:
        return infer_low, None
    high_run = bound_session(high.eval(), torch.zeros(1, high_dim), ["obs"], ["residual"])

    def infer_high(obs: np.ndarray) -> np.ndarray:
        return high_run(obs)[0][0].astype(np.float64)

    return infer_low, infer_high
