"""A batched stand-in for the model-based observer's output, for training.

Stage two can let the residual policy read the external force estimated by the
model-based :class:`~hybrid_hac.estimation.ExternalForceObserver` (the observer is
the better estimator above ~10 N on a walking Go1, docs/benchmarks.md). Running one
Pinocchio observer per robot inside a 500-robot training loop costs ~0.2 ms per robot
and policy step (four compiled updates; 0.6 ms with the NumPy reference), more than
the environment's own step, so training reads a surrogate with the observer's
measured behaviour instead, and deployment feeds the real observer:

* lag: the observer is a first-order filter of the true force (its momentum-residual
  gain), measured rise 95-120 ms (10-90 %) on a standing Go1 and a ~58 ms lag on a
  walking one: a first-order low-pass with time constant ``tau`` [s] drawn per robot
  and episode from ``time_constant``;
* error: 1.3-2.8 N RMS per axis on a trotting Go1 at 200 Hz when the stage-two
  policies were trained (0.6-1.7 N with the load-weighted velocity filter;
  foot impacts, model error): white noise of standard deviation drawn per robot
  and episode from
  ``noise_std`` [N], plus a per-episode constant bias of standard deviation
  ``bias_std`` [N] (the contact-model and mass-model error);
* start: zero after a reset, as the observer's estimate is zero until it has run.

Everything is in the frame of the force given to :meth:`ObserverSurrogate.update`
(the trunk frame in stage two).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_hac.errors import ConfigError, InputError

__all__ = ["BatchLowPass", "ObserverSurrogate", "SurrogateConfig"]


@dataclass(frozen=True)
class SurrogateConfig:
    """How the surrogate lags and errs (each range drawn per robot and episode).

    Attributes:
        time_constant: [s] range of the first-order lag's time constant.
        noise_std: [N] range of the white noise's standard deviation per axis.
        bias_std: [N] standard deviation of the per-episode constant bias per axis.
    """

    time_constant: tuple[float, float] = (0.03, 0.10)
    noise_std: tuple[float, float] = (0.5, 3.0)
    bias_std: float = 1.0

    def __post_init__(self) -> None:
        for name in ("time_constant", "noise_std"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ConfigError(
                    f"SurrogateConfig.{name}: expected 0 <= low <= high, got ({lo}, {hi})"
                )
        if self.bias_std < 0:
            raise ConfigError(f"SurrogateConfig.bias_std: expected >= 0, got {self.bias_std}")


class BatchLowPass:
    """First-order low-pass of ``[N, 3]`` signals, one time constant per row.

    ``y += (1 - exp(-dt / tau)) (x - y)``; a row with ``tau = 0`` passes ``x`` through.

    Args:
        num_envs: rows (robots).
        tau: [s] time constant(s), a scalar or ``[num_envs]`` (>= 0); ``self.tau`` may
            be changed per row later.
        dt: [s] update period.
    """

    def __init__(self, num_envs: int, tau, dt: float):
        tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), (num_envs,)).copy()
        if not np.all(tau >= 0) or not dt > 0:
            raise ConfigError(f"low-pass: expected tau >= 0 and dt > 0 [s], got {tau}, {dt}")
        self.tau = tau
        self.dt = float(dt)
        self.y = np.zeros((num_envs, 3))

    def reset(self, ids=None) -> None:
        """Zero the rows ``ids`` (all when None)."""
        if ids is None:
            self.y[:] = 0.0
        else:
            self.y[ids] = 0.0

    def update(self, x: np.ndarray) -> np.ndarray:
        """Filter ``x`` [N, 3]; returns the filtered [N, 3] (a copy)."""
        k = 1.0 - np.exp(-self.dt / np.maximum(self.tau, 1e-300))
        self.y += k[:, None] * (np.asarray(x, dtype=np.float64) - self.y)
        return self.y.copy()


class ObserverSurrogate:
    """First-order lag + bias + white noise of a true force, for ``num_envs`` robots.

    Args:
        num_envs: robots.
        dt: [s] update period (the policy period, 0.02 s).
        config: lag and error ranges.
        rng: the random generator (draws per episode and the noise).
    """

    def __init__(
        self,
        num_envs: int,
        dt: float,
        config: SurrogateConfig | None = None,
        rng: np.random.Generator | None = None,
    ):
        if not dt > 0:
            raise ConfigError(f"ObserverSurrogate.dt: expected > 0 [s], got {dt}")
        self.cfg = config or SurrogateConfig()
        self.dt = float(dt)
        self.num_envs = int(num_envs)
        self.rng = rng or np.random.default_rng()
        n = self.num_envs
        self.lag = BatchLowPass(n, 0.0, self.dt)
        self.noise = np.zeros(n)
        self.bias = np.zeros((n, 3))
        self.reset(np.arange(n))

    def reset(self, ids: np.ndarray) -> None:
        """New episodes for robots ``ids``: estimate zero, new lag and error draws."""
        ids = np.asarray(ids, dtype=np.int64)
        k = len(ids)
        self.lag.reset(ids)
        self.lag.tau[ids] = self.rng.uniform(*self.cfg.time_constant, k)
        self.noise[ids] = self.rng.uniform(*self.cfg.noise_std, k)
        self.bias[ids] = self.rng.normal(0.0, self.cfg.bias_std, (k, 3))

    def update(self, force: np.ndarray) -> np.ndarray:
        """Advance one period with the true ``force`` [N, 3] [N]; returns the
        estimate [N, 3] [N]: ``y += (1 - exp(-dt/tau)) (f - y)``, then bias and noise."""
        f = np.asarray(force, dtype=np.float64)
        if f.shape != (self.num_envs, 3):
            raise InputError(
                f"ObserverSurrogate.update: force: expected shape ({self.num_envs}, 3) [N], "
                f"got {f.shape}"
            )
        filtered = self.lag.update(f)
        noise = self.rng.normal(0.0, 1.0, (self.num_envs, 3)) * self.noise[:, None]
        return filtered + self.bias + noise

    @property
    def tau(self) -> np.ndarray:
        """[N] the lag's time constants [s] of the current episodes."""
        return self.lag.tau

    @property
    def filtered(self) -> np.ndarray:
        """[N, 3] the lagged force (before bias and noise) [N]."""
        return self.lag.y

    def state_dict(self) -> dict:
        return {
            "filtered": self.filtered.copy(),
            "tau": self.tau.copy(),
            "noise": self.noise.copy(),
            "bias": self.bias.copy(),
        }

    def load_state_dict(self, s: dict) -> None:
        for k in ("filtered", "tau", "noise", "bias"):
            getattr(self, k)[:] = s[k]  # (tau and filtered: views of the lag's state)
