"""Compliance: the analytic admittance law, its reward, and the supervisor.

* :class:`AdmittanceLaw` / :func:`admittance_correction`: force -> residual velocity
  command, the paper's form and a continuous one.
* :func:`compliance_reward`: HAC-LOCO's resistance-compliance reward, whose target is
  the same law (NumPy and torch).
* :class:`Supervisor`: cross-validates the learned and model-based force estimates
  and picks a :class:`Mode` every step; :class:`StreamMonitor` flags a frozen
  proprioception stream.

``HybridController`` (``controller.py``) builds on these.
"""

from hybrid_hac.compliance.admittance import (
    FORMS,
    THRESHOLD_ON,
    AdmittanceForm,
    AdmittanceLaw,
    ThresholdOn,
    admittance_correction,
    compliance_reward,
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

__all__ = [
    "FORMS",
    "THRESHOLD_ON",
    "AdmittanceForm",
    "AdmittanceLaw",
    "ThresholdOn",
    "admittance_correction",
    "compliance_reward",
    "Decision",
    "Flag",
    "Mode",
    "StreamMonitor",
    "StreamStatus",
    "Supervisor",
    "SupervisorConfig",
    "Transition",
]
