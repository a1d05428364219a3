"""Estimation of the external force on the trunk: model-based observer and shared types.

The model-based chain (no torch needed)::

    from hybrid_hac.estimation import ExternalForceObserver
    obs = ExternalForceObserver(robot, dt=0.005)
    est = obs.update(sample)   # ForceEstimate: force_world (3,) [N], ...

Parts, usable alone: :class:`MomentumObserver` (residual r (18,)),
:class:`ContactWrenchQP` (r -> foot forces + trunk force), :class:`BaseVelocityKF`
(trunk linear velocity, world frame). They are the reference implementation; by
default the observer runs the same arithmetic compiled (numba,
:mod:`hybrid_hac.estimation.compiled_observer`; ``engine="numpy"`` selects the parts).
"""

from hybrid_hac.estimation.base_velocity_kf import BaseVelocityKF
from hybrid_hac.estimation.contact_qp import (
    ContactKinematics,
    ContactWrenchQP,
    ContactWrenchSolution,
    QPMatrices,
    trunk_com_jacobian,
)
from hybrid_hac.estimation.external_force_observer import (
    AttitudeFilter,
    ExternalForceObserver,
    env_proprio_samples,
    sample_from_mujoco,
    samples_from_env_proprio,
    step_and_sample,
)
from hybrid_hac.estimation.momentum_observer import MomentumObserver, joint_friction_torque
from hybrid_hac.estimation.types import Estimator, ForceEstimate, ProprioSample


def __getattr__(name: str):
    # The learned estimator needs torch; import it only when asked for.
    if name == "LearnedEstimator":
        from hybrid_hac.estimation.learned import LearnedEstimator

        return LearnedEstimator
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "AttitudeFilter",
    "BaseVelocityKF",
    "ContactKinematics",
    "ContactWrenchQP",
    "ContactWrenchSolution",
    "Estimator",
    "ExternalForceObserver",
    "ForceEstimate",
    "LearnedEstimator",
    "MomentumObserver",
    "ProprioSample",
    "QPMatrices",
    "joint_friction_torque",
    "env_proprio_samples",
    "sample_from_mujoco",
    "step_and_sample",
    "samples_from_env_proprio",
    "trunk_com_jacobian",
]
