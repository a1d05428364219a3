"""The degradation ladder: what the legs do when the proprioception fails.

The :class:`~hybrid_hac.compliance.supervisor.Supervisor` decides the COMPLIANCE
(whose residual command, if any, is applied). This module decides the LOCOMOTION:
whether the low-level policy can be fed, and what the joints are given when it cannot.
It chooses by what is still known (fault -> action -> how long -> next rung):

``WALK``
    no fault -> the low level on the sample, compliance as the supervisor decides ->
    while the data hold -> ``SUBSTITUTE`` or ``BRIDGE``.
``SUBSTITUTE``
    the gyro bad, the orientation and the joints good -> the low level on body rates
    from the orientation's change, no compliance -> while they hold -> ``WALK`` when
    the gyro is back, ``BRIDGE`` when more fails.
``BRIDGE``
    the joints or the orientation bad, or the stream stale -> the gait carried on
    blind: the last gait cycle of the walking targets replayed in phase
    (:func:`gait_cycle`; the replayed targets count as walked, so a fault soon after
    finds the cycle again; a policy with a gait clock and a gait bent out of shape, as
    by a push, replays the clock's last period) at the walking gains; when the robot
    was not stepping, its
    mean targets over the last ``hold_window`` held (the part of the window before the
    walk began counted as the standing pose: a policy's first actions after a start
    are not a posture to hold) -> up to ``bridge_time`` -> ``WALK`` when the data return (the
    policy afresh), else ``STOP`` (stepping) or ``SIT`` (not stepping).
    The controller's model bridge (``ControllerConfig.model_bridge``, its default)
    carries the gait on by the policy itself, at zero command, on the robot's model
    run on from the last good sample (:mod:`~hybrid_hac.compliance.predictor`;
    :meth:`DegradationLadder.carry`), here and in ``STOP``; the replayed cycle (or
    the held pose) is its fallback.
``STOP``
    still bad on a stepping robot -> it folds while it steps: the replayed cycle blended
    on a smoothstep into the sitting pose over ``stop_time`` at the walking gains, so
    the trunk is low and the stride short before the feet stop (planting a robot that
    walks, or that a push drags along at 1-2 m/s, tips it over) -> ``WALK`` when the
    data return (the policy afresh), else ``SIT``.
``SIT``
    still bad -> targets moved smoothly from the last ones (the sitting pose after a
    ``STOP``) to the sitting pose at ``sit_kp`` / ``sit_kd``: the trunk lands
    slowly -> ``sit_time`` (never cut short) -> ``DAMP``.
``DAMP``
    sat -> damping mode (no stiffness, ``damp_kd``; the vendor SDKs' safe state) ->
    until the data have been good for ``recovery_dwell`` -> ``STAND``.
``STAND``
    data good again -> targets moved from the joints' pose to the standing pose at the
    walking gains -> ``stand_time`` -> ``WALK`` (the policy afresh); ``SIT`` on a
    relapse.

"The policy afresh" (:attr:`DegradationLadder.fresh_start`): its history refilled
from the first good sample, as at the start of an episode (a history with a gap in it
is not one the policy was trained on), and the supervisor held at ``NO_COMPLIANCE``
for that step, climbing after its own dwell. The controller hands the compliance
residual over smoothly across the mode changes (``ControllerConfig.transfer_time``).

An accelerometer or torque fault alone does not stop the policy (it reads neither);
it takes the observer, hence the cross-check: the controller then walks without
compliance. The targets of ``SIT``, ``DAMP`` and ``STAND`` need no sensor data (the
joints' own PD loop holds them), so they are safe on a frozen or NaN stream.

Every rung change is one :class:`RungChange` in a bounded log (:attr:`changes`) and
one log line (rate-limited with counts: :class:`RateLimitedLog`).
"""

from __future__ import annotations

import collections
import enum
import logging
import math
from dataclasses import dataclass

import numpy as np

from hybrid_hac.errors import ConfigError
from hybrid_hac.robot import RobotModel

__all__ = [
    "LadderConfig",
    "DegradationLadder",
    "RateLimitedLog",
    "Rung",
    "RungChange",
    "gait_cycle",
]

log = logging.getLogger(__name__)


class Rung(enum.StrEnum):
    """What drives the joints (see the module docstring)."""

    WALK = "walk"
    SUBSTITUTE = "substitute"
    BRIDGE = "bridge"
    SIT = "sit"
    DAMP = "damp"
    STAND = "stand"
    STOP = "stop"

    @property
    def policy_runs(self) -> bool:
        """The low-level policy is fed and drives the joints."""
        return self in (Rung.WALK, Rung.SUBSTITUTE)


@dataclass(frozen=True)
class LadderConfig:
    """Timings, gains and the sitting pose of the :class:`DegradationLadder`.

    Attributes:
        bridge_time: how long the bridge carries the gait on blind before the stop [s]
            (a walking Go1 keeps its balance on a replayed cycle for about 1 s, on
            held targets for about 0.1 s).
        replay_gait: replay the last gait cycle on the bridge; False holds the mean
            walking targets of the last ``hold_window`` (a standing robot's bridge
            either way).
        hold_window: the walking targets averaged into the held pose [s] (0: the last
            targets alone); steps of the window before the walk began count as the
            standing pose.
        stop_time: duration of the stop's blend of the replayed gait into the sitting
            pose [s]; 0 leaves the stop out (the bridge hands over to the sit-down, as
            it does for a robot that was not stepping).
        gait_window: walking targets kept to find the gait cycle in [s].
        replay_periods: how many of the last gait periods the bridge replays, as many
            as ``gait_window`` holds (1: the last period, repeated).
        close_cycle: replay the cycle with its drift removed, so that it joins itself
            at the wrap (:func:`gait_cycle`'s ``close``).
        gait_period: ``(shortest, longest)`` gait period looked for [s].
        gait_correlation: the least normalized autocorrelation of the targets at the
            period for a cycle to count as one (a trot: 0.9-0.99).
        clock_correlation: with a gait clock, the least autocorrelation at the clock's
            period for a stepping robot's last clock period to be replayed when no
            period reaches ``gait_correlation`` (a gait bent by a push: 0.4-0.5 at the
            clock's period, where holding a pose tips a robot that is being pushed
            sideways within 0.3 s).
        gait_amplitude: the least RMS deviation of the targets from their mean [rad]
            for the robot to count as stepping (a standing robot's policy jitter:
            ~0.01).
        sit_time: duration of the sit-down's target motion [s].
        sit_kp: joint stiffness during the sit-down [N m/rad].
        sit_kd: joint damping during the sit-down [N m s/rad].
        damp_kd: joint damping of the damping mode [N m s/rad] (no stiffness).
        recovery_dwell: how long the data must be good before standing up [s].
        stand_time: duration of the stand-up's target motion [s].
        sit_thigh: thigh angle of the sitting pose, added to the standing pose's [rad].
        sit_calf: calf angle of the sitting pose, from the calf's lower limit [rad]
            (folded to 0.2 rad short of its stop by default).
        max_changes: rung changes kept in :attr:`DegradationLadder.changes`.
        log_interval: at most one log line per this many seconds [s] (the others are
            counted and reported with the next).

    The defaults come from ``benchmarks/bench_fault_trials.py`` (a frozen stream of
    0.2-3 s in the middle of a walk, half of the trials under a 15-30 N push; see
    ``docs/benchmarks.md``), not from the tests' cases.
    """

    bridge_time: float = 0.6
    replay_gait: bool = True
    hold_window: float = 0.5
    stop_time: float = 1.0
    gait_window: float = 1.0
    replay_periods: int = 1
    close_cycle: bool = False
    gait_period: tuple[float, float] = (0.2, 0.8)
    gait_correlation: float = 0.5
    clock_correlation: float = 0.2
    gait_amplitude: float = 0.03
    sit_time: float = 1.0
    sit_kp: float = 30.0
    sit_kd: float = 1.5
    damp_kd: float = 3.0
    recovery_dwell: float = 0.5
    stand_time: float = 1.2
    sit_thigh: float = 0.35
    sit_calf: float = 0.2
    max_changes: int = 1000
    log_interval: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.replay_gait, bool):
            raise ConfigError(
                f"LadderConfig.replay_gait: expected true or false, got {self.replay_gait!r}"
            )
        for name in ("gait_correlation", "clock_correlation", "gait_amplitude"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ConfigError(f"LadderConfig.{name}: expected a number, got {v!r}")
        lo_hi = self.gait_period
        if isinstance(lo_hi, list):
            object.__setattr__(self, "gait_period", tuple(lo_hi))
        for name in ("bridge_time", "hold_window", "stop_time", "recovery_dwell", "log_interval"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 <= v < math.inf):
                raise ConfigError(f"LadderConfig.{name}: expected a duration >= 0 [s], got {v!r}")
        for name in ("sit_time", "stand_time", "sit_kp", "sit_kd", "damp_kd", "gait_window"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 < v < math.inf):
                raise ConfigError(f"LadderConfig.{name}: expected a value > 0, got {v!r}")
        lo_hi = self.gait_period
        if not (
            isinstance(lo_hi, tuple)
            and len(lo_hi) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in lo_hi)
            and 0 < lo_hi[0] < lo_hi[1] < self.gait_window
        ):
            raise ConfigError(
                "LadderConfig.gait_period: expected (shortest, longest) [s] with "
                f"0 < shortest < longest < gait_window ({self.gait_window}), got {lo_hi!r}"
            )
        if not (isinstance(self.replay_periods, int) and self.replay_periods >= 1):
            raise ConfigError(
                f"LadderConfig.replay_periods: expected an integer >= 1, got "
                f"{self.replay_periods!r}"
            )
        for name in ("gait_correlation", "clock_correlation"):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(
                    f"LadderConfig.{name}: expected in (0, 1], got {getattr(self, name)!r}"
                )
        if not 0 <= self.gait_amplitude < math.inf:
            raise ConfigError(
                "LadderConfig.gait_amplitude: expected an RMS >= 0 [rad], got "
                f"{self.gait_amplitude!r}"
            )
        for name in ("replay_gait", "close_cycle"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"LadderConfig.{name}: expected true or false, got {getattr(self, name)!r}"
                )
        if not (isinstance(self.max_changes, int) and self.max_changes >= 1):
            raise ConfigError(
                f"LadderConfig.max_changes: expected an int >= 1, got {self.max_changes!r}"
            )


@dataclass(frozen=True)
class RungChange:
    """One rung change: control time [s], the rungs, the cause in words."""

    t: float
    from_rung: Rung
    to_rung: Rung
    cause: str


class RateLimitedLog:
    """Log lines at most once per ``interval`` seconds of control time; the lines
    held back are counted and the count is reported with the next line."""

    def __init__(self, logger: logging.Logger, interval: float) -> None:
        self.logger = logger
        self.interval = float(interval)
        self._last = -math.inf
        self._held = 0

    def reset(self) -> None:
        self._last = -math.inf
        self._held = 0

    def log(self, level: int, t: float, msg: str, *args) -> None:
        if t - self._last < self.interval:
            self._held += 1
            return
        if self._held:
            msg = f"{msg} (+{self._held} not logged in the previous {self.interval:g} s)"
            self._held = 0
        self._last = t
        self.logger.log(level, "t=%.3f s: " + msg, t, *args)


PREFER_MARGIN = 0.02
"""How far below the largest autocorrelation a preferred period's may be and still
be taken (a gait locked to its clock: the two agree to rounding)."""


def gait_cycle(
    targets: np.ndarray,
    min_lag: int,
    max_lag: int,
    min_correlation: float = 0.5,
    min_amplitude: float = 0.0,
    prefer_lag: int | None = None,
    prefer_correlation: float | None = None,
    periods: int = 1,
    close: bool = False,
) -> np.ndarray | None:
    """The last gait cycle of a periodic sequence of joint targets, or ``None``.

    The period is the lag ``p`` in ``[min_lag, max_lag]`` (steps) of the largest
    normalized autocorrelation of the targets about their mean,

        c(p) = sum_k <x_k, x_(k-p)> / sqrt(sum_k |x_k|^2 sum_k |x_(k-p)|^2),  x = q - mean(q),

    the sums over the ``n - p`` pairs in the window. With ``c(p) >= min_correlation``
    and an RMS of ``x`` of at least ``min_amplitude``, the last ``p`` targets are the
    cycle: replayed from its first entry, they continue the gait in phase (entry ``j``
    is the target of ``p`` steps before step ``n + j``). With ``prefer_lag`` (a gait
    clock's period) in the range and ``c(prefer_lag)`` within :data:`PREFER_MARGIN` of
    the largest, that lag is the period; and when no lag reaches ``min_correlation``,
    ``prefer_lag`` still is with ``c(prefer_lag) >= prefer_correlation`` (a gait locked
    to its clock but bent, e.g. by a push: its clock still says where the steps are).

    Args:
        targets: (n, 12) joint targets, oldest first, one per control step [rad].
        min_lag, max_lag: the periods looked for [steps]; ``max_lag < n``.
        min_correlation: the least ``c(p)``.
        min_amplitude: the least RMS of ``x`` over the window [rad].
        prefer_lag: the period to take when it qualifies [steps] (None: the best).
        prefer_correlation: the least ``c(prefer_lag)`` when no lag reaches
            ``min_correlation`` (None: no cycle then).
        periods: the cycle is the last ``k p`` targets, ``k`` the largest of
            ``1..periods`` with ``k p <= n`` (replayed, the last ``k`` periods as they
            were, in phase as well).
        close: remove the cycle's drift so that its replay is seamless: with ``d`` the
            mean change of the targets over one period (``q_k - q_(k-p)``, over the
            last ``min(p, n - p)`` steps) and ``L = k p``, entry ``j`` becomes
            ``q_(n-L+j) + k d (1 - j / L)``. The first entry then continues the last
            target (``q_n ~ q_(n-p) + d``), and the last joins the first again at the
            wrap, where a gait bent by a push (hips opening, steps widening) otherwise
            jumps back by ``k d``. The drift is carried on only as far as the last
            second's targets say: where they were no steady gait (a push released, a
            fault just before), ``d`` is not the gait's.

    Returns:
        (k p, 12) the cycle, or ``None`` (too short a window, not stepping, not periodic).
    """
    q = np.asarray(targets, dtype=np.float64)
    n = len(q)
    if n <= max_lag or min_lag < 1:
        return None
    x = q - q.mean(axis=0)
    if np.sqrt(np.mean(np.sum(x * x, axis=1) / q.shape[1])) < max(min_amplitude, 1e-12):
        return None

    def corr(p: int) -> float:
        a, b = x[p:], x[:-p]
        den = math.sqrt(float(np.sum(a * a)) * float(np.sum(b * b)))
        return float(np.sum(a * b)) / den if den > 0 else 0.0

    c = {p: corr(p) for p in range(min_lag, max_lag + 1)}
    period = max(c, key=c.get)
    if c[period] < min_correlation:
        if prefer_correlation is None or prefer_lag not in c or c[prefer_lag] < prefer_correlation:
            return None
        period = prefer_lag
    elif prefer_lag in c and c[prefer_lag] >= c[period] - PREFER_MARGIN:
        period = prefer_lag
    k = max(1, min(int(periods), n // period))
    cycle = q[n - k * period :].copy()
    if close:
        m = min(period, n - period)
        d = (q[n - m :] - q[n - m - period : n - period]).mean(axis=0)
        L = len(cycle)
        cycle += (k * d) * (1.0 - np.arange(L) / L)[:, None]
    return cycle


def _smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


class DegradationLadder:
    """The rung state machine of the module docstring, for one robot.

    Args:
        robot: its standing pose, gains and joint limits.
        config: the :class:`LadderConfig`.
        dt: the control period [s] (one :meth:`walked` target and one :meth:`step`
            per period; the replayed cycle advances one entry per period).
        clock_period: the period of the policy's gait clock [s], when it has one: the
            cycle takes that period when the targets correlate at it (the gait is
            locked to the clock), so the replay keeps the clock's phase.

    Per control step the controller calls :meth:`step` with what the sample allows;
    then, on a rung where the policy runs, :meth:`walked` with the policy's targets,
    and on one where it does not, :meth:`command` for the joints (after
    :meth:`carry`, on ``BRIDGE`` and ``STOP``, when something else than the replayed
    cycle carries the gait: the controller's model bridge).
    """

    def __init__(
        self,
        robot: RobotModel,
        config: LadderConfig | None = None,
        dt: float = 0.02,
        clock_period: float | None = None,
    ) -> None:
        self.config = cfg = config or LadderConfig()
        if not 0 < dt < math.inf:
            raise ConfigError(
                f"DegradationLadder.dt: expected a control period > 0 [s], got {dt!r}"
            )
        self.robot = robot
        self.dt = float(dt)
        """The control period [s]: one walking target per step (:meth:`walked`)."""
        stand = np.asarray(robot.default_joint_pos, dtype=np.float64)
        lower = robot.pin_model.lowerPositionLimit[robot.pin_joint_q_index]
        sit = stand.copy()
        sit[1::3] += cfg.sit_thigh
        sit[2::3] = lower[2::3] + cfg.sit_calf
        self.stand_pose = stand
        """(12,) the standing pose [rad] (the robot's default joints)."""
        self.sit_pose = sit
        """(12,) the sitting pose [rad]: hips as standing, thighs forward, calves folded."""
        self.carrier: str | None = None
        """What carries the gait through ``BRIDGE`` and ``STOP`` when :meth:`carry` is
        called (for the log), or None (the replayed cycle alone)."""
        self.changes: collections.deque[RungChange] = collections.deque(maxlen=cfg.max_changes)
        self._log = RateLimitedLog(log, cfg.log_interval)
        self._lags = (
            max(1, round(cfg.gait_period[0] / self.dt)),
            max(1, round(cfg.gait_period[1] / self.dt)),
        )
        self._clock_lag = None
        if clock_period is not None:
            if not 0 < clock_period < math.inf:
                raise ConfigError(
                    "DegradationLadder.clock_period: expected a period > 0 [s] or None, "
                    f"got {clock_period!r}"
                )
            self._clock_lag = round(clock_period / self.dt)
        self._hold_steps = max(1, round(cfg.hold_window / self.dt))
        self._gait_steps = max(self._lags[1] + 1, round(cfg.gait_window / self.dt))
        self._walked: collections.deque[np.ndarray] = collections.deque(
            maxlen=max(self._gait_steps, self._hold_steps)
        )
        self.reset()

    def reset(self) -> None:
        """Back to ``WALK`` (start of an episode), with no history."""
        self.rung = Rung.WALK
        self.changes.clear()
        self._log.reset()
        self._walked.clear()
        self._bad_since: float | None = None
        self._good_since: float | None = None
        self._phase_start = 0.0
        self._phase_from = self.stand_pose.copy()
        self._cycle: np.ndarray | None = None
        self._cycle_start = 0.0
        self._hold_pose = self.stand_pose.copy()
        self._carried: np.ndarray | None = None
        self._appended = False
        self.last_targets = self.stand_pose.copy()
        """(12,) the last walking targets [rad] (:meth:`walked`)."""
        self.fresh_start = False
        """True in the step in which the ladder hands back to ``WALK`` after
        ``BRIDGE``, ``STOP`` or ``STAND``: the controller starts the policy afresh."""

    def walked(self, targets: np.ndarray) -> None:
        """Record the policy's joint targets of this walking step (12,) [rad]: the
        bridge holds their mean (:meth:`held_pose`) or replays their last gait cycle."""
        self.last_targets = np.asarray(targets, dtype=np.float64).copy()
        self._walked.append(self.last_targets)

    def held_pose(self) -> np.ndarray:
        """(12,) the pose a bridge holds when the robot is not stepping [rad]: the mean
        walking targets of the last ``hold_window``, the steps before the walk began
        (fewer targets walked than the window holds) counted as the standing pose."""
        n = self._hold_steps
        recent = list(self._walked)[-n:]
        total = self.stand_pose * (n - len(recent))
        for q in recent:
            total = total + q
        return total / n

    @property
    def cycle(self) -> np.ndarray | None:
        """(p, 12) the gait cycle the bridge replays [rad], ``None`` when it holds."""
        return None if self._cycle is None else self._cycle.copy()

    def _start_bridge(self, t: float) -> None:
        cfg = self.config
        self._cycle = None
        if cfg.replay_gait and self._walked:
            window = list(self._walked)[-self._gait_steps :]
            self._cycle = gait_cycle(
                np.asarray(window),
                *self._lags,
                min_correlation=cfg.gait_correlation,
                min_amplitude=cfg.gait_amplitude,
                prefer_lag=self._clock_lag,
                prefer_correlation=cfg.clock_correlation,
                periods=cfg.replay_periods,
                close=cfg.close_cycle,
            )
        self._cycle_start = t
        if self._cycle is None:
            self._hold_pose = self.held_pose()

    def _change(self, t: float, new: Rung, cause: str) -> None:
        old = self.rung
        self.rung = new
        self.changes.append(RungChange(t, old, new, cause))
        level = logging.INFO if new.policy_runs else logging.WARNING
        self._log.log(level, t, "%s -> %s: %s", old, new, cause)

    def step(
        self,
        t: float,
        feedable: bool,
        substitute: bool = False,
        problem: str = "",
        joint_pos: np.ndarray | None = None,
    ) -> Rung:
        """The rung for this control step.

        Args:
            t: control time [s].
            feedable: the policy's inputs are known: joints and orientation good and
                the stream fresh (the gyro good, or ``substitute``).
            substitute: the gyro is bad and the body rates come from the orientation.
            problem: what is wrong, in words (for the log).
            joint_pos: (12,) measured joint positions when known [rad] (the stand-up
                starts there).
        """
        cfg = self.config
        self.fresh_start = False
        self._carried = None
        self._appended = False
        if feedable:
            self._bad_since = None
            if self._good_since is None:
                self._good_since = t
        else:
            self._good_since = None
            if self._bad_since is None:
                self._bad_since = t
        good_for = t - self._good_since if self._good_since is not None else -1.0
        r = self.rung
        if r.policy_runs:
            if not feedable:
                self._start_bridge(t)
                how = "the gait cycle replayed" if self._cycle is not None else "pose held"
                if self.carrier:
                    how = f"{self.carrier}; without it {how}"
                self._change(t, Rung.BRIDGE, f"{problem or 'policy inputs unknown'} ({how})")
            elif substitute and r is Rung.WALK:
                self._change(t, Rung.SUBSTITUTE, problem or "gyro bad")
            elif not substitute and r is Rung.SUBSTITUTE:
                self._change(t, Rung.WALK, "gyro good again")
        elif r is Rung.BRIDGE:
            if feedable:
                gap = t - self.changes[-1].t if self.changes else 0.0
                self.fresh_start = True
                self._change(
                    t,
                    Rung.SUBSTITUTE if substitute else Rung.WALK,
                    f"data back after {gap:.3f} s (bridged)",
                )
            elif t - self._bad_since >= cfg.bridge_time - 1e-9:
                self._start(t, self._bridge_targets(t))
                fold = cfg.stop_time > 0 and self._cycle is not None
                if not fold:  # not stepping: the sit-down from the held targets
                    self._cycle = None
                self._change(
                    t,
                    Rung.STOP if fold else Rung.SIT,
                    f"{problem or 'policy inputs unknown'} for {cfg.bridge_time} s",
                )
        elif r is Rung.STOP:
            if feedable:
                self.fresh_start = True
                self._change(
                    t,
                    Rung.SUBSTITUTE if substitute else Rung.WALK,
                    f"data back after {t - self._phase_start:.3f} s of the stop",
                )
            elif t - self._phase_start >= cfg.stop_time - 1e-9:
                self._start(t, self._targets(t))
                self._cycle = None
                self._change(
                    t,
                    Rung.SIT,
                    f"{problem or 'policy inputs unknown'} for "
                    f"{cfg.bridge_time + cfg.stop_time:.2f} s",
                )
        elif r is Rung.SIT:
            if t - self._phase_start >= cfg.sit_time - 1e-9:
                self._change(t, Rung.DAMP, "sat down")
        elif r is Rung.DAMP:
            if good_for >= cfg.recovery_dwell - 1e-9:
                start = self.sit_pose if joint_pos is None else np.asarray(joint_pos, float)
                self._start(t, start)
                self._change(t, Rung.STAND, f"data good for {cfg.recovery_dwell} s")
        elif r is Rung.STAND:
            if not feedable:
                self._start(t, self._targets(t))
                self._change(t, Rung.SIT, problem or "policy inputs unknown")
            elif t - self._phase_start >= cfg.stand_time - 1e-9:
                self.fresh_start = True
                self._change(t, Rung.SUBSTITUTE if substitute else Rung.WALK, "stood up")
        # SIT finishes before DAMP can climb: a sit-down is never cut short.
        if self.rung is Rung.BRIDGE and self._cycle is not None:
            self._walked.append(self._bridge_targets(t))  # the replayed gait is the gait
            self._appended = True
        if self.fresh_start:
            self._cycle = None
            if r is not Rung.BRIDGE:  # from the fold or a stand-up the gait starts over
                self._walked.clear()
        return self.rung

    def carry(self, targets: np.ndarray) -> None:
        """This step's targets (12,) [rad] of the gait carried on by something else
        than the replayed cycle (the policy on a model's prediction): ``BRIDGE`` gives
        them to the joints, and ``STOP`` blends them into the sitting pose, in place of
        the cycle's entry; on ``BRIDGE`` they count as walked. Call it after
        :meth:`step`, before :meth:`command`; a step without it replays the cycle."""
        if self.rung not in (Rung.BRIDGE, Rung.STOP):
            return
        self._carried = np.asarray(targets, dtype=np.float64).copy()
        if self.rung is Rung.BRIDGE:
            if self._appended:
                self._walked[-1] = self._carried
            else:
                self._walked.append(self._carried)
                self._appended = True

    def _start(self, t: float, start: np.ndarray) -> None:
        self._phase_start = t
        self._phase_from = np.asarray(start, dtype=np.float64).copy()

    def _bridge_targets(self, t: float) -> np.ndarray:
        """The bridge's targets at ``t``: the carried ones (:meth:`carry`), the
        cycle's entry in phase, or the held pose."""
        if self._carried is not None:
            return self._carried.copy()
        if self._cycle is None:
            return self._hold_pose.copy()
        j = round((t - self._cycle_start) / self.dt)
        return self._cycle[j % len(self._cycle)].copy()

    def _targets(self, t: float) -> np.ndarray:
        cfg = self.config
        if self.rung is Rung.SIT:
            s = _smoothstep((t - self._phase_start) / cfg.sit_time)
            return self._phase_from + s * (self.sit_pose - self._phase_from)
        if self.rung is Rung.STAND:
            s = _smoothstep((t - self._phase_start) / cfg.stand_time)
            return self._phase_from + s * (self.stand_pose - self._phase_from)
        if self.rung is Rung.STOP:
            s = _smoothstep((t - self._phase_start) / cfg.stop_time)
            return (1.0 - s) * self._bridge_targets(t) + s * self.sit_pose
        if self.rung is Rung.DAMP:
            return self.sit_pose.copy()
        if self.rung is Rung.BRIDGE:
            return self._bridge_targets(t)
        return self.last_targets.copy()

    def command(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(targets, kp, kd)`` (12,) each for a rung where the policy does not run
        [rad, N m/rad, N m s/rad]."""
        cfg = self.config
        targets = self._targets(t)
        if self.rung is Rung.SIT:
            kp, kd = cfg.sit_kp, cfg.sit_kd
        elif self.rung is Rung.DAMP:
            kp, kd = 0.0, cfg.damp_kd
        else:  # BRIDGE, STOP, STAND: the walking gains
            kp, kd = self.robot.kp, self.robot.kd
        nj = self.robot.num_joints
        return targets, np.full(nj, float(kp)), np.full(nj, float(kd))
