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

from hybrid_hac.policy.layouts import ObsLayout, policy_layout
from hybrid_hac.robot import RobotModel

__all__ = ["LowLevelExport", "export_high_level", "export_low_level", "onnx_export"]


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


def onnx_export(module: nn.Module, example: torch.Tensor, f, inputs: list[str], outputs: list[str]):
    """``torch.onnx.export`` of a batch-first module with a dynamic batch axis.

    Args:
        module: the graph (eval mode).
        example: one input of batch size 1.
        f: a path or a binary file object.
        inputs, outputs: tensor names.
    """
    import warnings

    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # tracer notes about shape checks
        torch.onnx.export(
            module,
            (example,),
            f,
            input_names=inputs,
            output_names=outputs,
            dynamic_axes={k: {0: "batch"} for k in (*inputs, *outputs)},
            dynamo=False,
        )


ONNX_HINT = 'pip install "hybrid_hac[export]"  (or: pip install onnx)'
"""What to run for ONNX export: torch writes ONNX files only with the onnx package."""


def onnx_available() -> bool:
    """Whether torch can write ONNX here (the ``onnx`` package is importable)."""
    import importlib.util

    return importlib.util.find_spec("onnx") is not None


def _write(module, example, out_dir, name, inputs, outputs, meta) -> dict[str, Path]:
    import warnings

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "onnx": out_dir / f"{name}.onnx",
        "torchscript": out_dir / f"{name}.ts",
        "json": out_dir / f"{name}.json",
    }
    if onnx_available():
        onnx_export(module, example, str(paths["onnx"]), inputs, outputs)
    else:
        del paths["onnx"]
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.jit.trace(module, (example,), check_trace=False).save(str(paths["torchscript"]))
    paths["json"].write_text(json.dumps(meta, indent=2))
    return paths


def export_low_level(
    policy,
    robot: RobotModel,
    out_dir: str | Path,
    name: str = "low_level",
    action_scale: float = 0.25,
) -> dict[str, Path]:
    """Write ``<name>.onnx``, ``<name>.ts`` (TorchScript) and ``<name>.json``.

    Returns the paths written by kind (``"onnx"``, ``"torchscript"``, ``"json"``); the
    ONNX file is left out where the onnx package is missing (:func:`onnx_available`,
    :data:`ONNX_HINT`)."""
    hist_len, obs_dim = policy.history_shape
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
    return _write(
        LowLevelExport(policy),
        torch.zeros(1, hist_len, obs_dim),
        out_dir,
        name,
        ["history"],
        ["actions", "force_body", "velocity_body", "latent"],
        meta,
    )


def export_high_level(
    policy, robot: RobotModel, layout: ObsLayout, out_dir: str | Path, name: str = "high_level"
) -> dict[str, Path]:
    """Write the residual policy as ``<name>.onnx``, ``<name>.ts`` and ``<name>.json``
    (ONNX only where the onnx package is installed, as :func:`export_low_level`)."""
    meta = _metadata(robot, layout, {"outputs": {"residual": ["dvx", "dvy", "dwz"]}})
    return _write(
        policy.eval(), torch.zeros(1, layout.size), out_dir, name, ["obs"], ["residual"], meta
    )
