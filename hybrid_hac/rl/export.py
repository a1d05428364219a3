"""Export the policies to ONNX and TorchScript, with their layout and normalization.

The observation normalizers are modules inside the networks, so the exported graphs
take RAW observations. Beside each file a JSON file records what a robot driver needs
to build the inputs and use the outputs: the observation layout (names, sizes,
order), the canonical joint order, the default pose, the action scale and the PD
gains.

Low level: input ``history`` [B, H, 71]; outputs ``actions`` [B, 12],
``force_body`` [B, 3] [N], ``velocity_body`` [B, 3] [m/s], ``latent`` [B, L].
High level: input ``obs`` [B, obs_dim]; output ``residual`` [B, 3].
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

from hybrid_hac.robot import RobotModel
from hybrid_hac.sim.observations import ObsLayout, policy_layout

__all__ = ["LowLevelExport", "export_high_level", "export_low_level"]


class LowLevelExport(nn.Module):
    """Deterministic low-level policy + estimator heads as one graph."""

    def __init__(self, policy):
        super().__init__()
        self.policy = policy.eval()

    def forward(self, history: torch.Tensor):
        out = self.policy.estimator_forward(history)
        actions = self.policy.action_mean(history[:, -1], out.latent)
        force = out.force_scaled * self.policy.config.force_scale
        return actions, force, out.velocity_body, out.latent


def _metadata(robot: RobotModel, layout: ObsLayout, extra: dict) -> dict:
    return {
        "observation_layout": layout.to_dict(),
        "observation_signature": layout.signature(),
        "joint_names": list(robot.joint_names),
        "default_joint_pos": robot.default_joint_pos.tolist(),
        "kp": robot.kp,
        "kd": robot.kd,
        **extra,
    }


def export_low_level(
    policy,
    robot: RobotModel,
    out_dir: str | Path,
    name: str = "low_level",
    action_scale: float = 0.25,
) -> dict[str, Path]:
    """Write ``<name>.onnx``, ``<name>.ts`` (TorchScript) and ``<name>.json``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    module = LowLevelExport(policy)
    hist_len, obs_dim = policy.history_shape
    example = torch.zeros(1, hist_len, obs_dim)
    paths = {
        "onnx": out_dir / f"{name}.onnx",
        "torchscript": out_dir / f"{name}.ts",
        "json": out_dir / f"{name}.json",
    }
    with torch.no_grad():
        torch.onnx.export(
            module,
            (example,),
            str(paths["onnx"]),
            input_names=["history"],
            output_names=["actions", "force_body", "velocity_body", "latent"],
            dynamic_axes={
                k: {0: "batch"}
                for k in ("history", "actions", "force_body", "velocity_body", "latent")
            },
            dynamo=False,
        )
        traced = torch.jit.trace(module, (example,), check_trace=False)
    traced.save(str(paths["torchscript"]))
    meta = _metadata(
        robot,
        policy_layout(robot.num_joints),
        {
            "inputs": {"history": [None, hist_len, obs_dim]},
            "outputs": {
                "actions": 12,
                "force_body": 3,
                "velocity_body": 3,
                "latent": policy.latent_size,
            },
            "action_scale": action_scale,
            "joint_targets": "q* = default_joint_pos + action_scale * actions",
        },
    )
    paths["json"].write_text(json.dumps(meta, indent=2))
    return paths


def export_high_level(
    policy, robot: RobotModel, layout: ObsLayout, out_dir: str | Path, name: str = "high_level"
) -> dict[str, Path]:
    """Write the residual policy as ``<name>.onnx``, ``<name>.ts`` and ``<name>.json``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    policy = policy.eval()
    example = torch.zeros(1, layout.size)
    paths = {
        "onnx": out_dir / f"{name}.onnx",
        "torchscript": out_dir / f"{name}.ts",
        "json": out_dir / f"{name}.json",
    }
    with torch.no_grad():
        torch.onnx.export(
            policy,
            (example,),
            str(paths["onnx"]),
            input_names=["obs"],
            output_names=["residual"],
            dynamic_axes={"obs": {0: "batch"}, "residual": {0: "batch"}},
            dynamo=False,
        )
        traced = torch.jit.trace(policy, (example,), check_trace=False)
    traced.save(str(paths["torchscript"]))
    meta = _metadata(robot, layout, {"outputs": {"residual": ["dvx", "dvy", "dwz"]}})
    paths["json"].write_text(json.dumps(meta, indent=2))
    return paths
