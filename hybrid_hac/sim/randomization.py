"""Per-robot domain randomization (paper Table III): draw, and write into a MjModel.

Parameters are drawn per robot at every reset into a ``[N, 11]`` array in
:data:`hybrid_hac.sim.observations.PRIVILEGED_PARAMS` order (the critic's d_t) and
written into that robot's own ``MjModel``.

Restitution: MuJoCo contacts are spring-dampers (``solref = (timeconst,
dampratio)``), with no restitution coefficient. A linear spring-damper of damping
ratio zeta bounces with restitution e = exp(-zeta pi / sqrt(1 - zeta^2)), so
zeta(e) = -ln e / sqrt(pi^2 + ln^2 e); e = 0 gives zeta = 1 (MuJoCo's default,
critically damped) and e = 0.2 gives zeta = 0.456.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hybrid_hac.sim.config import DomainRandConfig
from hybrid_hac.sim.observations import PRIVILEGED_PARAMS

__all__ = ["ModelDefaults", "apply_params", "damping_ratio_for_restitution", "sample_params"]

_IDX = {n: i for i, n in enumerate(PRIVILEGED_PARAMS)}


def damping_ratio_for_restitution(e: np.ndarray | float) -> np.ndarray:
    """Contact damping ratio zeta giving restitution ``e`` (0 -> 1, 0.2 -> 0.456)."""
    e = np.asarray(e, dtype=np.float64)
    le = np.log(np.clip(e, 1e-9, 1.0))
    return np.where(e <= 1e-9, 1.0, -le / np.sqrt(np.pi**2 + le**2))


def nominal_params() -> np.ndarray:
    """(11,) parameters of the un-randomized robot."""
    p = np.zeros(len(PRIVILEGED_PARAMS))
    p[_IDX["friction"]] = 1.0
    p[_IDX["inertia_scale"]] = 1.0
    p[_IDX["kp_factor"]] = 1.0
    p[_IDX["kd_factor"]] = 1.0
    p[_IDX["motor_strength"]] = 1.0
    return p


def sample_params(cfg: DomainRandConfig, n: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``[n, 11]`` parameters in their ranges (nominal when disabled): uniformly,
    friction skewed by ``cfg.friction_skew`` (1: uniform; see :class:`DomainRandConfig`)."""
    p = np.tile(nominal_params(), (n, 1))
    if not cfg.enabled:
        return p
    u = lambda r, size=n: rng.uniform(r[0], r[1], size=size)
    lo, hi = cfg.friction  # u ** 1 is u: skew 1 is the uniform draw, draw for draw
    p[:, _IDX["friction"]] = lo + (hi - lo) * rng.uniform(0.0, 1.0, size=n) ** cfg.friction_skew
    p[:, _IDX["restitution"]] = u(cfg.restitution)
    p[:, _IDX["trunk_mass_delta"]] = u(cfg.trunk_mass)
    for k in ("com_x", "com_y", "com_z"):
        p[:, _IDX[k]] = u(cfg.com_displacement)
    p[:, _IDX["inertia_scale"]] = u(cfg.inertia_scale)
    p[:, _IDX["kp_factor"]] = u(cfg.kp_factor)
    p[:, _IDX["kd_factor"]] = u(cfg.kd_factor)
    p[:, _IDX["motor_strength"]] = u(cfg.motor_strength)
    p[:, _IDX["action_delay"]] = u(cfg.action_delay)
    return p


def delay_steps(params: np.ndarray, physics_dt: float) -> np.ndarray:
    """Action delay in whole physics steps ``[N]`` (int), from ``params[:, action_delay]``."""
    return np.rint(params[:, _IDX["action_delay"]] / physics_dt).astype(np.int64)


@dataclass(frozen=True)
class ModelDefaults:
    """The nominal values that randomization scales, read once from a fresh model."""

    trunk_body: int
    trunk_mass: float
    trunk_inertia: np.ndarray
    trunk_ipos: np.ndarray
    kp: float
    kd: float
    solref: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel, trunk_body: int, kp: float, kd: float):
        return cls(
            trunk_body=trunk_body,
            trunk_mass=float(model.body_mass[trunk_body]),
            trunk_inertia=model.body_inertia[trunk_body].copy(),
            trunk_ipos=model.body_ipos[trunk_body].copy(),
            kp=kp,
            kd=kd,
            solref=model.geom_solref.copy(),
        )


def apply_params(
    model: mujoco.MjModel, data: mujoco.MjData, params: np.ndarray, defaults: ModelDefaults
) -> None:
    """Write one robot's parameters (11,) into its ``model`` (and refresh constants).

    Friction and the restitution damping ratio go to every geom, so MuJoCo's contact
    mixing (max friction, mean solref) yields exactly the drawn values.
    """
    b = defaults.trunk_body
    model.body_mass[b] = defaults.trunk_mass + params[_IDX["trunk_mass_delta"]]
    model.body_inertia[b] = defaults.trunk_inertia * params[_IDX["inertia_scale"]]
    model.body_ipos[b] = defaults.trunk_ipos + params[[_IDX["com_x"], _IDX["com_y"], _IDX["com_z"]]]
    model.geom_friction[:, 0] = params[_IDX["friction"]]
    model.geom_solref[:, 0] = defaults.solref[:, 0]
    model.geom_solref[:, 1] = damping_ratio_for_restitution(params[_IDX["restitution"]])
    s = params[_IDX["motor_strength"]]
    kp = defaults.kp * params[_IDX["kp_factor"]] * s
    kd = defaults.kd * params[_IDX["kd_factor"]] * s
    model.actuator_gainprm[:, 0] = kp
    model.actuator_biasprm[:, 1] = -kp
    model.actuator_biasprm[:, 2] = -kd
    mujoco.mj_setConst(model, data)
