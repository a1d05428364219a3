"""Bumpless transfer of the compliance residual across supervisor mode changes.

Each supervisor mode has its own residual command: the learned policy's (``LEARNED``),
the admittance law's on an estimate (``ANALYTIC``), none (``NO_COMPLIANCE``,
``SAFE``). A mode change would step the velocity command by the difference, at once:
after a fault, a robot that a 25 N push was moving sideways at 1 m/s under the law
is asked to stop (``SAFE``), and half a second later to move at 1 m/s again when the
law comes back; the low level falls on such steps (``benchmarks/bench_fault_trials.py``).
The classic remedy of switched controllers, a bumpless transfer, keeps the applied
residual continuous: at a change at time ``t_s`` the offset

    d = r_applied(t_s^-) - r_new(t_s)          (3,) [m/s, m/s, rad/s]

between the residual applied last and the new mode's is added to the new mode's
residual and decays linearly to zero over ``transfer_time`` of WALKING time:

    r(t) = r_new(t) + d * max(0, 1 - tau / transfer_time)

with ``tau`` the time the policy walked since the change (a change while the ladder
drives the joints, at a fault, waits for the policy to walk again; ``r_applied`` is
the residual of the last walking step). A change during a transfer starts a new one
from the residual applied at that moment, so the residual never jumps. After a
sit-down the controller resets the transfer: the robot stands up with no residual
(the push it answered before the fault is long gone). The transfer
does not slow the response within a mode: a push that grows under ``ANALYTIC`` moves
the command as fast as the law does.
"""

from __future__ import annotations

import math

import numpy as np

from hybrid_hac.errors import ConfigError

__all__ = ["ResidualTransfer"]


class ResidualTransfer:
    """The bumpless transfer of the module docstring, for one robot.

    Args:
        transfer_time: how long an offset takes to decay [s] of walking; 0 switches at
            once (the residual of the new mode, unchanged).
    """

    def __init__(self, transfer_time: float) -> None:
        if not (isinstance(transfer_time, int | float) and 0 <= transfer_time < math.inf):
            raise ConfigError(
                "ControllerConfig.transfer_time: expected a duration >= 0 [s], got "
                f"{transfer_time!r}"
            )
        self.transfer_time = float(transfer_time)
        self.reset()

    def reset(self) -> None:
        """No mode yet, no offset, nothing applied (the start of an episode)."""
        self._mode = None
        self._offset = np.zeros(3)
        self._left = 0.0
        self._applied = np.zeros(3)

    @property
    def offset(self) -> np.ndarray:
        """(3,) the part of the residual still being handed over [m/s, m/s, rad/s]."""
        if self._left <= 0.0:
            return np.zeros(3)
        return self._offset * (self._left / self.transfer_time)

    def step(self, mode, residual: np.ndarray, walking: bool, dt: float) -> np.ndarray:
        """The residual to apply this control step.

        Args:
            mode: the supervisor's mode of this step (any hashable).
            residual: (3,) this mode's residual command (zeros without compliance).
            walking: the policy walks this step (the offset decays only then).
            dt: the control period [s].

        Returns:
            (3,) ``residual`` plus what is left of the offset; call :meth:`applied`
            with what was applied after the command limits.
        """
        r = np.asarray(residual, dtype=np.float64)
        if self._mode is not None and mode != self._mode and self.transfer_time > 0:
            offset = self._applied - r
            if np.isfinite(offset).all():
                self._offset = offset
                self._left = self.transfer_time
        self._mode = mode
        out = r + self.offset
        if walking and self._left > 0:
            self._left = max(0.0, self._left - dt)
        return out

    def applied(self, residual: np.ndarray) -> None:
        """Record the residual applied in a walking step (3,) (after the limits); a
        non-finite one is not kept (the next change hands over from the last finite)."""
        r = np.asarray(residual, dtype=np.float64)
        if np.isfinite(r).all():
            self._applied = r.copy()
