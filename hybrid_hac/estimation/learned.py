"""The learned estimator: the low-level policy's encoder and heads as an estimator.

Wraps a :class:`~hybrid_hac.policy.networks.HacActorCritic` so that its force head
(f_hat, trunk frame) and velocity head (v_hat, trunk frame) come out as a
:class:`ForceEstimate`, the same record the model-based observer returns, so the
supervisor can compare them field by field.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from hybrid_hac.estimation.types import ForceEstimate
from hybrid_hac.robot import quat_to_rotmat_wxyz

__all__ = ["LearnedEstimator", "learned_force_estimate"]


def learned_force_estimate(
    f_body: np.ndarray,
    v_body: np.ndarray,
    R_world_body: np.ndarray,
    has_force_head: bool = True,
    max_force: float = 300.0,
) -> ForceEstimate:
    """The :class:`ForceEstimate` of the policy heads' outputs.

    Args:
        f_body: (3,) force head output, trunk frame [N].
        v_body: (3,) velocity head output, trunk frame [m/s].
        R_world_body: (3, 3) trunk orientation.
        has_force_head: False for a policy trained without one (then unhealthy).
        max_force: [N] a larger estimate is unhealthy.
    """
    problems = []
    f_body = np.asarray(f_body, dtype=np.float64)
    v_body = np.asarray(v_body, dtype=np.float64)
    fx, fy, fz = f_body.tolist()
    if not math.isfinite(fx + fy + fz + sum(v_body.tolist())) and not (
        np.isfinite(f_body).all() and np.isfinite(v_body).all()
    ):
        problems.append("learned estimate holds NaN or inf")
    elif math.hypot(fx, fy, fz) > max_force:
        problems.append(f"learned force {math.hypot(fx, fy, fz):.0f} N above {max_force:.0f} N")
    if not has_force_head:
        problems.append("policy trained without a force head")
    return ForceEstimate(
        force_world=R_world_body @ f_body,
        force_body=f_body,
        healthy=not problems,
        base_velocity_world=R_world_body @ v_body,
        source="learned",
        problems=tuple(problems),
    )


class LearnedEstimator:
    """Force and velocity estimates from the H-step observation history.

    Args:
        policy: a low-level ``HacActorCritic`` (eval mode is set here).
        max_force: [N] an estimate above this is reported unhealthy.
    """

    def __init__(self, policy, max_force: float = 300.0):
        self.policy = policy.eval()
        self.max_force = max_force
        self.latent: np.ndarray | None = None

    def reset(self) -> None:
        self.latent = None

    @torch.inference_mode()
    def estimate(
        self, history: np.ndarray, quat_wxyz: np.ndarray
    ) -> tuple[ForceEstimate, np.ndarray]:
        """Estimate from one robot's history.

        Args:
            history: [H, obs_dim] raw policy observations, oldest first.
            quat_wxyz: (4,) trunk orientation (to express the force in the world frame).

        Returns:
            ``(estimate, latent (latent_size,))``.
        """
        h = torch.from_numpy(np.ascontiguousarray(history, dtype=np.float32))[None]
        out = self.policy.estimator_forward(h)
        latent = out.latent[0].numpy().copy()
        cfg = self.policy.config
        f_body = out.force_scaled[0].numpy().astype(np.float64) * cfg.force_scale
        v_body = out.velocity_body[0].numpy().astype(np.float64)
        R = quat_to_rotmat_wxyz(np.asarray(quat_wxyz, dtype=np.float64))
        self.latent = latent
        est = learned_force_estimate(f_body, v_body, R, cfg.use_force_head, self.max_force)
        return est, latent
