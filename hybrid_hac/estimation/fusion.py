"""A third force estimate: the learned and the model-based ones fused by their errors.

Per trunk axis, a scalar Kalman filter on the external force ``f`` [N] modelled as a
random walk::

    predict:  P <- P + q dt                         (q = process_std^2 [N^2/s])
    update:   K = P / (P + sigma_i^2),  f <- f + K (z_i - f),  P <- (1 - K) P

with one update per healthy input ``z_i`` (the learned head's and the observer's
trunk-frame force), each weighted by its own measured error ``sigma_i`` [N]. With
both inputs and a slowly moving force this is their inverse-variance average; with
one input it follows that one; with none it holds its value and reports itself
unhealthy. The fused estimate is reported beside the two; the supervisor's
cross-check compares the two inputs, never the fusion (which depends on both).

Default errors: the learned head's per-axis RMSE under persistent forces up to 50 N
(``docs/model_card_go1_low.md``: about 8 / 7 / 5 N), the observer's under pushes on the
nominal plant (``docs/benchmarks.md``, plant-mismatch benchmark: 1.0-1.4 N
horizontally; vertical not measured there, 2.5 N assumed). Set them from the
measured errors of the policy and the robot at hand (a calibrated observer on the
robot's own card).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybrid_hac.errors import ConfigError
from hybrid_hac.estimation.types import ForceEstimate

__all__ = ["ForceFusion", "FusionConfig", "rotate_wxyz"]


@dataclass(frozen=True)
class FusionConfig:
    """Settings of :class:`ForceFusion`.

    Attributes:
        sigma_learned: (3,) the learned estimate's error per trunk axis [N].
        sigma_observer: (3,) the model-based estimate's error per trunk axis [N].
        process_std: how fast the force may move, as a random walk [N / sqrt(s)].
        initial_std: the prior's spread at a reset [N].
    """

    sigma_learned: tuple[float, float, float] = (8.0, 7.0, 5.0)
    sigma_observer: tuple[float, float, float] = (1.2, 1.2, 2.5)
    process_std: float = 10.0
    initial_std: float = 20.0

    def __post_init__(self) -> None:
        for name in ("sigma_learned", "sigma_observer"):
            v = getattr(self, name)
            if len(v) != 3 or not all(np.isfinite(x) and x > 0 for x in v):
                raise ConfigError(f"fusion.{name}: expected 3 positive errors [N], got {v!r}")
        for name in ("process_std", "initial_std"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"fusion.{name}: expected a positive number, got {v!r}")


_EMPTY_FEET = np.zeros((4, 3))
_EMPTY_FEET.flags.writeable = False
_NO_CONTACTS = np.zeros(4, dtype=bool)
_NO_CONTACTS.flags.writeable = False
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False
_NO_RESIDUAL = np.zeros(0)
_NO_RESIDUAL.flags.writeable = False


def rotate_wxyz(q, v) -> list[float]:
    """``R(q) v`` for a unit quaternion ``q`` (w, x, y, z) and a 3-vector, in plain
    floats (a few microseconds; this runs in the 50 Hz loop)."""
    w, x, y, z = (float(c) for c in q)
    vx, vy, vz = (float(c) for c in v)
    # t = 2 (q_vec x v); v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return [
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    ]


class ForceFusion:
    """The fused force, one per robot (see the module docstring).

    The filter runs on plain floats (three axes, two inputs): it adds a few
    microseconds to a control step.

    Attributes:
        force_body: (3,) the current estimate, trunk frame [N].
        variance: (3,) its variance per axis [N^2].
    """

    def __init__(self, config: FusionConfig | None = None) -> None:
        self.config = config if config is not None else FusionConfig()
        self._r = {
            "learned": [float(s) ** 2 for s in self.config.sigma_learned],
            "observer": [float(s) ** 2 for s in self.config.sigma_observer],
        }
        self._q = float(self.config.process_std) ** 2
        self.reset()

    def reset(self) -> None:
        """Forget the estimate (zero force, the prior's spread)."""
        self._f = [0.0, 0.0, 0.0]
        self._p = [float(self.config.initial_std) ** 2] * 3

    @property
    def force_body(self) -> np.ndarray:
        return np.array(self._f)

    @property
    def variance(self) -> np.ndarray:
        return np.array(self._p)

    def update(
        self,
        dt: float,
        learned: ForceEstimate | None,
        observer: ForceEstimate | None,
        quat_wxyz: np.ndarray | None = None,
    ) -> ForceEstimate:
        """Advance by ``dt`` [s] and fuse the healthy inputs (``None``, unhealthy or
        not finite: left out).

        Args:
            quat_wxyz: (4,) unit trunk orientation (world <- trunk) for the world-frame
                copy; ``None`` leaves ``force_world`` as ``nan``.

        Returns:
            A :class:`ForceEstimate` with ``source="fused"``, healthy when at least one
            input was used.
        """
        f, p = self._f, self._p
        grow = self._q * float(dt)
        p = [pi + grow for pi in p]
        used = False
        for name, est in (("learned", learned), ("observer", observer)):
            if est is None or not est.healthy:
                continue
            fb = est.force_body
            z = fb.tolist() if type(fb) is np.ndarray and fb.dtype.kind == "f" else [
                float(c) for c in fb
            ]  # fmt: skip
            if len(z) != 3 or not all(math.isfinite(c) for c in z):
                continue
            r = self._r[name]
            for i in range(3):
                gain = p[i] / (p[i] + r[i])
                f[i] += gain * (z[i] - f[i])
                p[i] *= 1.0 - gain
            used = True
        self._p = p
        world = rotate_wxyz(quat_wxyz, f) if quat_wxyz is not None else [math.nan] * 3
        return ForceEstimate(
            force_world=np.array(world),
            force_body=np.array(f),
            healthy=used,
            foot_forces_world=_EMPTY_FEET,
            contacts=_NO_CONTACTS,
            base_velocity_world=_ZERO3,
            residual=_NO_RESIDUAL,
            source="fused",
            problems=() if used else ("no healthy input to fuse",),
            torque_world=_ZERO3,
            torque_body=_ZERO3,
        )
