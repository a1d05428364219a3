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

from hybrid_hac._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "FORMS": "admittance",
        "THRESHOLD_ON": "admittance",
        "AdmittanceForm": "admittance",
        "AdmittanceLaw": "admittance",
        "ThresholdOn": "admittance",
        "admittance_correction": "admittance",
        "compliance_reward": "admittance",
        "limit_residual": "admittance",
        "heading_rate": "admittance",
        "residual_command": "admittance",
        "Decision": "supervisor",
        "Flag": "supervisor",
        "Mode": "supervisor",
        "StreamMonitor": "supervisor",
        "StreamStatus": "supervisor",
        "Supervisor": "supervisor",
        "SupervisorConfig": "supervisor",
        "Transition": "supervisor",
        "ControlOutput": "controller",  # the controller needs torch
        "ControllerConfig": "controller",
        "HybridController": "controller",
    },
)

__all__ = [
    "heading_rate",
    "limit_residual",
    "residual_command",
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
