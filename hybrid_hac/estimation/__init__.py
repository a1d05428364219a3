"""Estimation of the external force on the trunk: model-based observer and shared types.

The model-based chain (no torch needed)::

    from hybrid_hac.estimation import ExternalForceObserver
    obs = ExternalForceObserver(robot, dt=0.005)
    est = obs.update(sample)   # ForceEstimate: force_world (3,) [N], ...

Parts, usable alone: :class:`MomentumObserver` (residual r (18,)),
:class:`ContactWrenchQP` (r -> foot forces + trunk force), :class:`BaseVelocityKF`
(trunk linear velocity, world frame); :class:`ForceFusion`, a third estimate (the
learned and the model-based forces fused by their errors). They are the reference
implementation; by default the observer runs the same arithmetic compiled (numba,
:mod:`hybrid_hac.estimation.compiled_observer`; ``engine="numpy"`` selects the parts).
"""

from hybrid_hac._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "BaseVelocityKF": "base_velocity_kf",
        "ContactKinematics": "contact_qp",
        "ContactWrenchQP": "contact_qp",
        "ContactWrenchSolution": "contact_qp",
        "QPMatrices": "contact_qp",
        "trunk_com_jacobian": "contact_qp",
        "AttitudeFilter": "external_force_observer",
        "ExternalForceObserver": "external_force_observer",
        "ObserverConfig": "external_force_observer",
        "ForceFusion": "fusion",
        "FusionConfig": "fusion",
        "MomentumObserver": "momentum_observer",
        "joint_friction_torque": "momentum_observer",
        "Estimator": "types",
        "ForceEstimate": "types",
        "ProprioSample": "types",
        "LearnedEstimator": "learned",  # needs torch
    },
)


__all__ = [
    "AttitudeFilter",
    "BaseVelocityKF",
    "ContactKinematics",
    "ContactWrenchQP",
    "ContactWrenchSolution",
    "Estimator",
    "ExternalForceObserver",
    "ObserverConfig",
    "ForceEstimate",
    "ForceFusion",
    "FusionConfig",
    "LearnedEstimator",
    "MomentumObserver",
    "ProprioSample",
    "QPMatrices",
    "joint_friction_torque",
    "trunk_com_jacobian",
]
