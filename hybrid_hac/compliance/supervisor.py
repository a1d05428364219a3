"""The supervisor: cross-validates the two force estimators and picks a compliance mode.

Every control step the :class:`Supervisor` looks at the learned estimate, the
model-based observer's estimate, the proprioception stream's health and the learned
residual policy's output, and chooses one :class:`Mode`, best first:

``LEARNED``
    the learned residual policy's output ``a'`` is applied.
``ANALYTIC``
    ``a' = AdmittanceLaw(force)`` on the force named by :attr:`Decision.force_source`
    (the observer's whenever it is healthy).
``NO_COMPLIANCE``
    ``a' = 0``: the low-level policy tracks the user's command.
``SAFE``
    the proprioception cannot be trusted: the policies must not be fed; the
    controller falls back to its safe action (e.g. PD hold/damping).

Rules (``cfg`` is :class:`SupervisorConfig`):

1. A bad sample (``sample_ok`` False) -> ``SAFE`` in the same step. A sample that is
   not fresh (repeated, timestamp not advancing; see :class:`StreamMonitor`) leaves
   the compliant modes at once (``NO_COMPLIANCE``: nothing is corrected on stale
   data) and is tolerated so until samples have been stale for
   ``cfg.stale_timeout``, then ``SAFE``.
2. An estimate is *usable* when it is present, ``healthy``, finite, and its force
   norm is at most ``cfg.max_force``. The policy output is *usable* when present,
   of shape (3,), finite, ``|a'_x|, |a'_y| <= cfg.max_residual_xy`` and
   ``|a'_wz| <= cfg.max_residual_yaw`` (the box stage two trains in).
   ``policy_output=None`` means "no learned policy": the best mode is then
   ``ANALYTIC`` (that is not a fault).
3. ``LEARNED`` needs a usable learned estimate and a usable policy output; losing
   either leaves ``LEARNED`` in the same step.
4. Cross-check: when both estimates are usable their disagreement
   ``|f_learned - f_observer|`` (trunk frame, horizontal by default) is compared
   with a Schmitt trigger: it starts disagreeing above ``cfg.disagreement_tolerance``
   and stops only below ``cfg.agreement_tolerance``. Disagreeing continuously for
   ``cfg.disagreement_dwell`` forbids ``LEARNED`` (-> ``ANALYTIC`` on the
   observer, the model-based estimate being trusted); a disagreement of
   ``cfg.immediate_disagreement`` or more forbids it in the same step.
5. Observer unusable, learned path usable: ``LEARNED`` stays allowed, flagged
   :attr:`Flag.NO_CROSS_CHECK`, unless ``cfg.require_cross_check``; without a policy
   (or with the check required) -> ``ANALYTIC`` on the learned force, flagged too.
6. Both estimates unusable -> ``NO_COMPLIANCE``.
7. Going down is immediate (in the step the fault is seen, rules 1-6). Going up to a
   better mode requires that mode's conditions to have held *strictly* (fresh
   samples, no disagreement at all, both paths usable) for ``cfg.recovery_dwell``
   continuously; any relapse restarts the clock. This, and the Schmitt trigger, keep
   the mode from chattering.

8. ``compliance_problem`` (the controller's: a partial sample on which the policy
   still walks, a policy started afresh after a fault) forbids ``ANALYTIC`` and ``LEARNED``.

Every mode change is appended to :attr:`Supervisor.transitions` (the latest
``cfg.max_transitions``) with its time and cause, and logged at most once per
``cfg.log_interval`` seconds (the ones held back are counted in the next line).
"""

from __future__ import annotations

import collections
import enum
import logging
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hybrid_hac.compliance.ladder import RateLimitedLog
from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation.types import ForceEstimate, ProprioSample

__all__ = [
    "Mode",
    "Flag",
    "SupervisorConfig",
    "Decision",
    "Transition",
    "Supervisor",
    "StreamStatus",
    "StreamMonitor",
    "implausible_values",
]

logger = logging.getLogger(__name__)


class Mode(enum.StrEnum):
    """Which source of the residual command the controller uses (best first)."""

    LEARNED = "learned"
    ANALYTIC = "analytic"
    NO_COMPLIANCE = "no_compliance"
    SAFE = "safe"

    @property
    def rank(self) -> int:
        """3 for ``LEARNED`` down to 0 for ``SAFE``; higher is better."""
        return _RANK[self]


_RANK = {Mode.SAFE: 0, Mode.NO_COMPLIANCE: 1, Mode.ANALYTIC: 2, Mode.LEARNED: 3}
_BEST_FIRST = tuple(sorted(Mode, key=_RANK.__getitem__, reverse=True))


class Flag(enum.StrEnum):
    """Conditions noted in a :class:`Decision` (several may hold at once)."""

    BAD_SAMPLE = "bad_sample"
    """``sample_ok`` was False."""
    STALE_SAMPLE = "stale_sample"
    """The sample is not fresh (possibly still within ``stale_timeout``)."""
    LEARNED_UNUSABLE = "learned_unusable"
    """The learned estimate is missing, unhealthy, non-finite or out of bounds."""
    OBSERVER_UNUSABLE = "observer_unusable"
    """The observer's estimate is missing, unhealthy, non-finite or out of bounds."""
    POLICY_UNUSABLE = "policy_unusable"
    """The policy output is non-finite, of the wrong shape, or out of bounds."""
    NO_POLICY = "no_policy"
    """No learned policy output was given (``policy_output=None``)."""
    DISAGREEMENT = "disagreement"
    """The estimators disagree (Schmitt trigger on); maybe still within the dwell."""
    NO_CROSS_CHECK = "no_cross_check"
    """A learned force is used while the observer cannot check it."""
    RECOVERING = "recovering"
    """A better mode's conditions hold but not yet for ``recovery_dwell``."""


@dataclass(frozen=True)
class SupervisorConfig:
    """Thresholds and timings of the :class:`Supervisor`.

    Attributes:
        disagreement_tolerance: learned-vs-observer force difference above which the
            estimators disagree [N].
        agreement_tolerance: difference below which a disagreement ends [N]
            (hysteresis band, ``<= disagreement_tolerance``).
        disagreement_axes: ``"xy"`` compares the horizontal trunk-frame force (what the
            admittance law acts on; the vertical channel carries mass-model offsets),
            ``"xyz"`` the full vector.
        disagreement_dwell: how long a disagreement must last before ``LEARNED`` is
            left for ``ANALYTIC`` [s].
        immediate_disagreement: a disagreement this large leaves ``LEARNED`` in the
            same step, without the dwell [N] (``>= disagreement_tolerance``).
        recovery_dwell: how long a better mode's conditions must hold continuously
            before the supervisor returns to it [s].
        max_force: physical bound on an estimate's force norm [N]; above it the
            estimate is unusable.
        max_residual_xy: bound on each horizontal entry of the policy's residual,
            ``|a'_x|`` and ``|a'_y|`` [m/s]: 3 m/s, the box stage two trains in (each
            entry cut to ``HighLevelTrainConfig.max_residual``, as the deployed
            network's output is; a law-prior policy's law part is cut there too). At
            2 m/s the beta = 10 policy's 2.0-2.1 m/s under the compliance experiment's
            30 N (the law: 2.0) sent ``hac-hybrid`` to ANALYTIC for 50 % of the run
            instead of 24 % (32 robots).
        max_residual_yaw: bound on the policy's yaw-rate residual ``|a'_wz|`` [rad/s]
            (3, the same box).
        stale_timeout: how long samples may stay not-fresh before ``SAFE`` [s].
        max_identical_samples: :class:`StreamMonitor` calls a stream frozen after this
            many consecutive samples bit-identical to their predecessor (``None``:
            content not checked, only timestamps). Noise-free simulators at rest may
            need ``None``; then samples without timestamps cannot be told frozen at all
            (the monitor warns once).
        dt: nominal control period [s] (50 Hz); also sets the tolerance of time
            comparisons (``1e-3 * dt``).
        require_cross_check: if True, ``LEARNED`` needs a usable observer too.
        initial_mode: mode before the first step (a :class:`Mode` or its value); from a
            worse mode the supervisor climbs only after ``recovery_dwell`` of good
            conditions, which doubles as the estimators' warm-up.
        max_mode: the best mode the supervisor may choose: ``LEARNED`` (the hybrid),
            ``ANALYTIC`` (the analytic law at most: no learned residual), or
            ``NO_COMPLIANCE`` (the low level alone, never a correction).
        limit_margin: a joint speed or torque beyond this many times the motor's limit
            (the URDF's velocity and effort) is not a reading but a fault
            (:func:`implausible_values`), as NaN is.
        max_body_rate: a trunk rate beyond this is a fault [rad/s] (a Go1's gyro reads
            up to about 35 rad/s; a walking or falling trunk stays below 15).
        max_accel: an accelerometer reading beyond this is a fault [m/s^2] (16 g, the
            usual IMU range).
        max_transitions: mode changes kept in :attr:`Supervisor.transitions`.
        log_interval: at most one mode-change log line per this many seconds [s].
    """

    disagreement_tolerance: float = 10.0
    agreement_tolerance: float = 8.0
    disagreement_axes: Literal["xy", "xyz"] = "xy"
    disagreement_dwell: float = 0.1
    immediate_disagreement: float = 20.0
    recovery_dwell: float = 0.5
    max_force: float = 300.0
    max_residual_xy: float = 3.0
    max_residual_yaw: float = 3.0
    stale_timeout: float = 0.1
    max_identical_samples: int | None = 5
    dt: float = 0.02
    require_cross_check: bool = False
    initial_mode: Mode = Mode.NO_COMPLIANCE
    max_mode: Mode = Mode.LEARNED
    limit_margin: float = 2.0
    max_body_rate: float = 30.0
    max_accel: float = 157.0
    max_transitions: int = 1000
    log_interval: float = 1.0

    def __post_init__(self) -> None:
        positive = (
            ("disagreement_tolerance", "[N]"),
            ("agreement_tolerance", "[N]"),
            ("max_force", "[N]"),
            ("max_residual_xy", "[m/s]"),
            ("max_residual_yaw", "[rad/s]"),
            ("dt", "[s]"),
            ("limit_margin", "(times the limits)"),
            ("max_body_rate", "[rad/s]"),
            ("max_accel", "[m/s^2]"),
        )
        for name, unit in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0 < value < math.inf):
                raise ConfigError(f"{name}: expected a finite value > 0 {unit}, got {value!r}")
        if not (isinstance(self.max_transitions, int) and self.max_transitions >= 1):
            raise ConfigError(
                f"max_transitions: expected an int >= 1, got {self.max_transitions!r}"
            )
        for name in ("disagreement_dwell", "recovery_dwell", "stale_timeout", "log_interval"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0 <= value < math.inf):
                raise ConfigError(f"{name}: expected a finite duration >= 0 [s], got {value!r}")
        if not self.immediate_disagreement >= self.disagreement_tolerance:
            raise ConfigError(
                "immediate_disagreement: expected >= disagreement_tolerance "
                f"({self.disagreement_tolerance} N), got {self.immediate_disagreement}"
            )
        if self.agreement_tolerance > self.disagreement_tolerance:
            raise ConfigError(
                "agreement_tolerance: expected <= disagreement_tolerance "
                f"({self.disagreement_tolerance} N), got {self.agreement_tolerance}"
            )
        if self.disagreement_axes not in ("xy", "xyz"):
            raise ConfigError(
                f"disagreement_axes: expected 'xy' or 'xyz', got {self.disagreement_axes!r}"
            )
        n = self.max_identical_samples
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise ConfigError(f"max_identical_samples: expected None or an int >= 1, got {n!r}")
        for name in ("initial_mode", "max_mode"):
            value = getattr(self, name)
            if isinstance(value, str) and value in {m.value for m in Mode}:
                object.__setattr__(self, name, Mode(value))  # from CLI/TOML
            if not isinstance(getattr(self, name), Mode):
                raise ConfigError(
                    f"{name}: expected one of {[m.value for m in Mode]}, got {value!r}"
                )
        if self.max_mode is Mode.SAFE:
            raise ConfigError("max_mode: expected learned, analytic or no_compliance, got safe")


@dataclass(frozen=True)
class Transition:
    """One mode change.

    Attributes:
        t: control time of the step that changed the mode [s].
        from_mode: mode before.
        to_mode: mode after.
        cause: why, in words (the fault seen, or the recovery).
    """

    t: float
    from_mode: Mode
    to_mode: Mode
    cause: str


def implausible_values(
    sample: ProprioSample,
    velocity_limits: np.ndarray,
    torque_limits: np.ndarray,
    config: SupervisorConfig,
) -> list[str]:
    """What in a (finite, well-shaped) sample no sensor of a working robot reports:
    joint speeds or torques beyond ``config.limit_margin`` times the motors' limits, a
    trunk rate beyond ``config.max_body_rate``, an acceleration beyond
    ``config.max_accel``. Each such value is a fault, as NaN is.

    Args:
        sample: the sample (:meth:`ProprioSample.problems` empty).
        velocity_limits: (12,) the motors' speed limits [rad/s].
        torque_limits: (12,) the motors' torque limits [N m].
        config: the thresholds.

    Returns:
        one message per bad field, naming the worst joint or axis and the bound.
    """
    out = []
    m = config.limit_margin
    for name, value, limit, unit in (
        ("joint_vel", sample.joint_vel, velocity_limits, "rad/s"),
        ("joint_torque", sample.joint_torque, torque_limits, "N m"),
    ):
        ratio = np.abs(value) / np.asarray(limit)
        j = int(np.argmax(ratio))
        if ratio[j] > m:
            out.append(
                f"{name}[{j}]: {value[j]:.4g} {unit}, beyond {m:g} x the motor's "
                f"{limit[j]:.4g} {unit} (not a reading a working robot gives)"
            )
    for name, value, bound, unit in (
        ("gyro", sample.gyro, config.max_body_rate, "rad/s"),
        ("accel", sample.accel, config.max_accel, "m/s^2"),
    ):
        v = np.asarray(value, dtype=np.float64).ravel()
        norm = math.sqrt(float(v @ v))
        if norm > bound:
            out.append(f"{name}: |{name}| = {norm:.4g} {unit}, beyond {bound:g} {unit}")
    return out


@dataclass(frozen=True)
class Decision:
    """What the supervisor decided this step.

    Attributes:
        mode: the mode to act in.
        reason: why this mode, in words.
        flags: conditions seen this step (:class:`Flag`).
        force_source: ``"observer"`` or ``"learned"``: the estimate the analytic law
            must use in ``ANALYTIC`` mode (and the one ``LEARNED`` rests on: always
            ``"learned"``); ``None`` in ``NO_COMPLIANCE`` and ``SAFE``.
        disagreement: learned-vs-observer force difference this step [N]; NaN when
            either estimate is unusable.
        changed: True when this step changed the mode.
    """

    mode: Mode
    reason: str
    flags: frozenset[Flag] = frozenset()
    force_source: str | None = None
    disagreement: float = math.nan
    changed: bool = False


def _estimate_problem(est: ForceEstimate | None, max_force: float) -> str | None:
    """Why an estimate must not be used, or None when it is usable."""
    if est is None:
        return "missing"
    if not est.healthy:
        return "unhealthy" + (f" ({'; '.join(est.problems)})" if est.problems else "")
    for name in ("force_body", "force_world"):
        arr = np.asarray(getattr(est, name), dtype=float)
        if arr.shape != (3,):
            return f"{name}: expected shape (3,), got {arr.shape}"
        x, y, z = arr.tolist()
        if not math.isfinite(x + y + z) and not np.isfinite(arr).all():
            return f"{name}: holds NaN or inf"
        norm = math.hypot(x, y, z)
        if norm > max_force:
            return f"{name}: |f| = {norm:.1f} N exceeds the bound {max_force:.1f} N"
    return None


def _policy_problem(a_prime: np.ndarray, cfg: SupervisorConfig) -> str | None:
    arr = np.asarray(a_prime, dtype=float)
    if arr.shape != (3,):
        return f"expected shape (3,), got {arr.shape}"
    values = arr.tolist()
    if not math.isfinite(sum(values)) and not np.isfinite(arr).all():
        return "holds NaN or inf"
    for i, axis in enumerate("xy"):
        if abs(values[i]) > cfg.max_residual_xy:
            return (
                f"|a'_{axis}| = {abs(values[i]):.3f} m/s exceeds the bound "
                f"{cfg.max_residual_xy} m/s"
            )
    if abs(values[2]) > cfg.max_residual_yaw:
        return (
            f"|a'_wz| = {abs(values[2]):.3f} rad/s exceeds the bound {cfg.max_residual_yaw} rad/s"
        )
    return None


class Supervisor:
    """Chooses the compliance mode every control step (rules in the module docstring).

    State is explicit and small: the current mode, the start times of the running
    disagreement / staleness episodes, and, per mode, since when its conditions have
    held strictly. :meth:`reset` forgets it (start of an episode).

    Example::

        sup = Supervisor(SupervisorConfig())
        decision = sup.step(learned, observer, sample_ok=True, sample_fresh=True,
                            policy_output=a_prime, t=t)
        if decision.mode is Mode.ANALYTIC: ...
    """

    def __init__(self, config: SupervisorConfig | None = None) -> None:
        self.config = config if config is not None else SupervisorConfig()
        self.transitions: collections.deque[Transition] = collections.deque(
            maxlen=self.config.max_transitions
        )
        self._log = RateLimitedLog(logger, self.config.log_interval)
        self.reset()

    def reset(self) -> None:
        """Back to ``config.initial_mode``, with no history and no transitions."""
        c = self.config
        self.mode: Mode = c.initial_mode if c.initial_mode.rank <= c.max_mode.rank else c.max_mode
        self.transitions.clear()
        self._log.reset()
        self._t_last: float | None = None
        self._disagreeing = False
        self._disagree_since: float | None = None
        self._disagree_onset = math.nan
        self._stale_since: float | None = None
        self._clean_since: dict[Mode, float | None] = dict.fromkeys(Mode)

    def _held_for(self, since: float | None, t: float, duration: float) -> bool:
        return since is not None and t - since >= duration - 1e-3 * self.config.dt

    def step(
        self,
        learned: ForceEstimate | None,
        observer: ForceEstimate | None,
        sample_ok: bool,
        sample_fresh: bool,
        policy_output: np.ndarray | None,
        t: float,
        compliance_problem: str | None = None,
    ) -> Decision:
        """Decide the mode for this step.

        Args:
            learned: the learned estimator's estimate, or None when it gave none.
            observer: the model-based observer's estimate, or None.
            sample_ok: False when the proprioception sample is unusable
                (``ProprioSample.problems()`` not empty).
            sample_fresh: False when the sample is a repeat (see :class:`StreamMonitor`).
            policy_output: (3,) the learned residual policy's ``a'`` [m/s, m/s, rad/s],
                or None when there is no learned policy.
            t: control time [s], non-decreasing across calls.
            compliance_problem: why no correction may be applied although the policy
                is fed (rule 8), or None.

        Returns:
            The :class:`Decision`; on a mode change a :class:`Transition` is appended
            to :attr:`transitions`.
        """
        cfg = self.config
        t = float(t)
        if not math.isfinite(t):
            raise InputError(f"t: expected a finite time [s], got {t}")
        if self._t_last is not None and t < self._t_last:
            raise InputError(f"t: expected non-decreasing time, got {t} after {self._t_last} s")
        self._t_last = t
        flags: set[Flag] = set()
        why: dict[Mode, str] = {}  # why a mode is not allowed

        # --- proprioception (rule 1)
        if sample_fresh:
            self._stale_since = None
        else:
            flags.add(Flag.STALE_SAMPLE)
            if self._stale_since is None:
                self._stale_since = t
        stale_too_long = self._held_for(self._stale_since, t, cfg.stale_timeout)
        if not sample_ok:
            flags.add(Flag.BAD_SAMPLE)
            why[Mode.NO_COMPLIANCE] = "bad proprioception sample"
        elif stale_too_long:
            why[Mode.NO_COMPLIANCE] = (
                f"proprioception stale for {t - self._stale_since:.3f} s "
                f"(timeout {cfg.stale_timeout} s)"
            )
        proprio_allowed = Mode.NO_COMPLIANCE not in why
        proprio_clean = bool(sample_ok and sample_fresh)
        compliance_clean = proprio_clean and compliance_problem is None

        # --- estimates and policy (rule 2)
        learned_problem = _estimate_problem(learned, cfg.max_force)
        observer_problem = _estimate_problem(observer, cfg.max_force)
        learned_ok = learned_problem is None
        observer_ok = observer_problem is None
        if not learned_ok:
            flags.add(Flag.LEARNED_UNUSABLE)
        if not observer_ok:
            flags.add(Flag.OBSERVER_UNUSABLE)
        if policy_output is None:
            flags.add(Flag.NO_POLICY)
            policy_problem: str | None = "no learned policy output"
        else:
            policy_problem = _policy_problem(policy_output, cfg)
            if policy_problem is not None:
                flags.add(Flag.POLICY_UNUSABLE)
                policy_problem = f"policy output: {policy_problem}"
        policy_ok = policy_problem is None

        # --- cross-check (rule 4), Schmitt trigger with a dwell
        disagreement = math.nan
        if learned_ok and observer_ok:
            diff = np.asarray(learned.force_body, float) - np.asarray(observer.force_body, float)
            if cfg.disagreement_axes == "xy":
                diff = diff[:2]
            disagreement = math.hypot(*diff.tolist())
            if not self._disagreeing and disagreement > cfg.disagreement_tolerance:
                self._disagreeing = True
                self._disagree_since = t
                self._disagree_onset = disagreement
            elif self._disagreeing and disagreement < cfg.agreement_tolerance:
                self._disagreeing = False
                self._disagree_since = None
        else:  # no cross-check possible: the episode (if any) is over
            self._disagreeing = False
            self._disagree_since = None
        if self._disagreeing:
            flags.add(Flag.DISAGREEMENT)
        disagree_too_long = self._held_for(self._disagree_since, t, cfg.disagreement_dwell)

        # --- which modes are allowed (to stay in) and clean (to climb to)
        if not proprio_allowed:
            why[Mode.ANALYTIC] = why[Mode.NO_COMPLIANCE]
        elif compliance_problem is not None:
            why[Mode.ANALYTIC] = compliance_problem
        elif not sample_fresh:
            why[Mode.ANALYTIC] = "proprioception not fresh (no correction on stale data)"
        elif not (learned_ok or observer_ok):
            why[Mode.ANALYTIC] = (
                f"both estimators unusable (learned: {learned_problem}; "
                f"observer: {observer_problem})"
            )
        if Mode.ANALYTIC in why:
            why[Mode.LEARNED] = why[Mode.ANALYTIC]
        elif not learned_ok:
            why[Mode.LEARNED] = f"learned estimate {learned_problem}"
        elif not policy_ok:
            why[Mode.LEARNED] = policy_problem
        elif disagree_too_long:
            # The Schmitt trigger: on above the tolerance, off only below the agreement
            # tolerance; the difference now may lie between the two.
            why[Mode.LEARNED] = (
                f"estimators disagree for {t - self._disagree_since:.3f} s: "
                f"{self._disagree_onset:.1f} N > {cfg.disagreement_tolerance} N at the onset, "
                f"{disagreement:.1f} N now, not yet below {cfg.agreement_tolerance} N"
            )
        elif disagreement >= cfg.immediate_disagreement:
            why[Mode.LEARNED] = (
                f"estimators disagree by {disagreement:.1f} N >= {cfg.immediate_disagreement} N"
            )
        elif not observer_ok and cfg.require_cross_check:
            why[Mode.LEARNED] = f"no cross-check: observer estimate {observer_problem}"
        max_rank = _RANK[cfg.max_mode]
        for m in _BEST_FIRST:
            if _RANK[m] > max_rank:
                why[m] = f"{m.value} not enabled (max_mode {cfg.max_mode.value})"
        allowed = {m: m not in why for m in _BEST_FIRST}

        clean = {
            Mode.SAFE: True,
            Mode.NO_COMPLIANCE: proprio_clean,
            Mode.ANALYTIC: compliance_clean and (learned_ok or observer_ok),
        }
        clean[Mode.LEARNED] = clean[Mode.ANALYTIC] and allowed[Mode.LEARNED]
        clean[Mode.LEARNED] &= not self._disagreeing
        for m in _BEST_FIRST:
            clean[m] = clean[m] and _RANK[m] <= max_rank
            if not clean[m]:
                self._clean_since[m] = None
            elif self._clean_since[m] is None:
                self._clean_since[m] = t

        # --- choose (rule 7)
        previous = self.mode
        best_allowed = next(m for m in _BEST_FIRST if allowed[m])
        if not allowed[previous]:
            new = best_allowed
            cause = why[previous]
        else:
            new = previous
            cause = ""
            for m in _BEST_FIRST:
                if _RANK[m] <= _RANK[previous]:
                    break
                if self._held_for(self._clean_since[m], t, cfg.recovery_dwell):
                    new = m
                    cause = f"recovered: conditions for {m.value} held for {cfg.recovery_dwell} s"
                    break
                if clean[m]:
                    flags.add(Flag.RECOVERING)

        # --- force source for the analytic law and the learned path (rule 5)
        if new is Mode.LEARNED:
            force_source: str | None = "learned"
        elif new is Mode.ANALYTIC:
            force_source = "observer" if observer_ok else "learned"
        else:
            force_source = None
        if force_source == "learned" and not observer_ok:
            flags.add(Flag.NO_CROSS_CHECK)

        changed = new is not previous
        if changed:
            self.mode = new
            self.transitions.append(Transition(t, previous, new, cause))
            level = logging.INFO if new.rank > previous.rank else logging.WARNING
            self._log.log(level, t, "%s -> %s: %s", previous, new, cause)
        reason = cause if changed else self._steady_reason(new, why, flags, force_source)
        return Decision(new, reason, frozenset(flags), force_source, disagreement, changed)

    @staticmethod
    def _steady_reason(
        mode: Mode, why: dict[Mode, str], flags: set[Flag], force_source: str | None
    ) -> str:
        better = [m for m in Mode if m.rank == mode.rank + 1]
        if mode is Mode.LEARNED:
            return "learned path usable" + (
                "; no cross-check" if Flag.NO_CROSS_CHECK in flags else "; estimators agree"
            )
        held_back = why.get(better[0]) if better else None
        if held_back is None:
            held_back = (
                "no learned policy"
                if better and better[0] is Mode.LEARNED and Flag.NO_POLICY in flags
                else "waiting for the recovery dwell"
            )
        if mode is Mode.ANALYTIC:
            return f"admittance law on the {force_source} force; not learned: {held_back}"
        return f"{mode.value}; not better: {held_back}"


@dataclass(frozen=True)
class StreamStatus:
    """What :class:`StreamMonitor` saw in one sample.

    Attributes:
        fresh: the sample is new: its timestamp advanced and the stream is not frozen.
        timestamp_advanced: the timestamp is later than the previous sample's.
        identical_count: consecutive samples bit-identical to their predecessor,
            this one included (0 when it differs).
        reason: why not fresh, or ``""``.
    """

    fresh: bool
    timestamp_advanced: bool
    identical_count: int
    reason: str = ""


_STREAM_FIELDS = ("joint_pos", "joint_vel", "joint_torque", "gyro", "accel", "quat_wxyz")


@dataclass
class StreamMonitor:
    """Detects a frozen proprioception stream: a timestamp that does not advance, or
    sample contents that repeat bit for bit (a driver re-sending its last buffer).

    Attributes:
        max_identical_samples: frozen after this many consecutive identical samples
            (``None``: contents not compared); see
            :attr:`SupervisorConfig.max_identical_samples`.
    """

    max_identical_samples: int | None = 5
    _last: ProprioSample | None = field(default=None, init=False, repr=False)
    _identical: int = field(default=0, init=False, repr=False)
    _blind: bool = field(default=False, init=False, repr=False)

    @classmethod
    def from_config(cls, config: SupervisorConfig) -> StreamMonitor:
        """A monitor with the supervisor's ``max_identical_samples``."""
        return cls(max_identical_samples=config.max_identical_samples)

    def reset(self) -> None:
        """Forget the previous sample."""
        self._last = None
        self._identical = 0

    def update(self, sample: ProprioSample) -> StreamStatus:
        """Compare ``sample`` with the previous one; the first sample is fresh.

        A sample without a timestamp (``None``) is judged by its contents alone; with
        ``max_identical_samples=None`` as well nothing can tell it frozen (logged once).
        """
        last, self._last = self._last, sample
        if sample.timestamp is None and self.max_identical_samples is None and not self._blind:
            self._blind = True
            logger.warning(
                "StreamMonitor: samples without timestamps and max_identical_samples=None: "
                "a frozen stream cannot be detected"
            )
        if last is None:
            self._identical = 0
            return StreamStatus(True, True, 0)
        if sample.timestamp is None or last.timestamp is None:
            advanced = True  # no clock: the contents alone tell a frozen stream
        else:
            advanced = bool(sample.timestamp > last.timestamp)
        same = all(
            np.array_equal(np.asarray(getattr(sample, n)), np.asarray(getattr(last, n)))
            for n in _STREAM_FIELDS
        )
        self._identical = self._identical + 1 if same else 0
        reasons = []
        if not advanced:
            reasons.append(
                f"timestamp did not advance ({sample.timestamp} s after {last.timestamp} s)"
            )
        limit = self.max_identical_samples
        if limit is not None and self._identical >= limit:
            reasons.append(f"{self._identical} consecutive identical samples (limit {limit})")
        return StreamStatus(not reasons, advanced, self._identical, "; ".join(reasons))
