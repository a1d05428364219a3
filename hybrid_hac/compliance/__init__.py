"""Compliance: the analytic admittance law, its reward, and the supervisor.

* :class:`AdmittanceLaw` / :func:`admittance_correction`: force -> residual velocity
  command, the paper's form and a continuous one.
* :func:`compliance_reward`: HAC-LOCO's resistance-compliance reward, whose target is
  the same law (NumPy and torch).
* :class:`Supervisor`: cross-validates the learned and model-based force estimates
  and picks a :class:`Mode` every step; :class:`StreamMonitor` flags a frozen
  proprioception stream.

* :class:`HybridController`: the deployable 50 Hz loop body that composes them with
  the policies and both estimators (imported on first use: it needs torch).
"""

from hybrid_hac.compliance.admittance import (
    FORMS,
    THRESHOLD_ON,
    AdmittanceForm,
    AdmittanceLaw,
    ThresholdOn,
    admittance_correction,
    compliance_reward,
    limit_residual,
)
from hybrid_hac.compliance.supervisor import (
    Decision,
    Flag,
    Mode,
    StreamMonitor,
    StreamStatus,
    Supervisor,
    SupervisorConfig,
    Transition,
)

_LAZY = {"HybridController", "ControllerConfig", "ControlOutput"}


def __getattr__(name: str):
    if name in _LAZY:
        from hybrid_hac.compliance import controller

        return getattr(controller, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "limit_residual",
    "FORMS",
    "THRESHOLD_ON",
    "AdmittanceForm",
    "AdmittanceLaw",
    "ThresholdOn",
    "admittance_correction",
    "compliance_reward",
    "ControlOutput",
    "ControllerConfig",
    "Decision",
    "Flag",
    "HybridController",
    "Mode",
    "StreamMonitor",
    "StreamStatus",
    "Supervisor",
    "SupervisorConfig",
    "Transition",
]
