"""A learned force estimator that reads the motors and the accelerometer.

The policy's force head reads only what the policy reads (joint angles and speeds,
gyro, gravity direction, commands and actions over 10 steps); from that input no
estimator fitted offline gets below about 10 N horizontally on the model card's
protocol (``docs/model_card_go1_low_v2.md``). The momentum balance that a model-based
observer uses needs two more signals every Go1 reports: the joints' torques and the
IMU's specific force. With them, an MLP over 10 steps of per-step features reads the
horizontal force about 2.5x better (``python -m hybrid_hac.experiments.force_probe
--imu``). This module is that estimator: proprioceptive only (it never reads the
model-based observer, so that the two cross-check independently), trained by
supervision on a low-level policy's walks (:mod:`hybrid_hac.experiments.force_net_train`).

Per policy step the estimator takes that step's proprioceptive samples (one to a few,
e.g. the four 200 Hz samples of a 50 Hz step) and reduces them to one feature vector
(:data:`FEATURES`, :func:`step_features`): the mean accelerometer, gyro and joint
torque over the samples, the last sample's joint angles and speeds, and the gravity
direction in the trunk frame from the last orientation. ``history`` such vectors,
oldest first, are standardized and fed to an MLP that outputs the external force on
the trunk, trunk frame [N]. With ``ForceNetConfig.memory_s > 0`` (1.2.0 on) the
vertical force also reads the features' running mean since the estimator's reset
(:func:`running_mean`): the episode's memory, from which it tells a payload (there all
along) from a vertical push (there since its onset), which a window of a gait cycle
cannot.

    from hybrid_hac.estimation.proprio_force import ProprioForceEstimator
    est = ProprioForceEstimator.from_pretrained("go1_force_net")
    estimate = est.update(samples)   # ForceEstimate (source "proprio"), or warming up
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation.types import ForceEstimate, ProprioSample
from hybrid_hac.robot import quat_to_rotmat_wxyz
from hybrid_hac.robot_params import NUM_JOINTS

__all__ = [
    "FEATURES",
    "FEATURE_DIM",
    "ForceNet",
    "ForceNetConfig",
    "ProprioForceEstimator",
    "feature_slices",
    "memory_rate",
    "resolve_force_net",
    "running_mean",
    "step_features",
]

# One policy step's features, in order: (name, size, unit, reduction over the samples).
FEATURES: tuple[tuple[str, int, str, str], ...] = (
    ("gravity", 3, "unit vector, trunk frame", "last"),
    ("gyro", 3, "rad/s, trunk frame", "mean"),
    ("accel", 3, "m/s^2 specific force, trunk frame", "mean"),
    ("joint_pos", NUM_JOINTS, "rad", "last"),
    ("joint_vel", NUM_JOINTS, "rad/s", "last"),
    ("joint_torque", NUM_JOINTS, "N m", "mean"),
)
FEATURE_DIM = sum(f[1] for f in FEATURES)


def feature_slices() -> dict[str, slice]:
    """Where each of :data:`FEATURES` lies in a feature vector."""
    out, start = {}, 0
    for name, size, _, _ in FEATURES:
        out[name] = slice(start, start + size)
        start += size
    return out


def step_features(
    joint_pos: np.ndarray,
    joint_vel: np.ndarray,
    joint_torque: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    quat_wxyz: np.ndarray,
) -> np.ndarray:
    """One policy step's feature vector from its samples (axis -2 is the samples).

    Args:
        joint_pos, joint_vel, joint_torque: ``[..., S, 12]`` canonical joint order
            [rad, rad/s, N m].
        gyro, accel: ``[..., S, 3]`` trunk frame [rad/s, m/s^2].
        quat_wxyz: ``[..., S, 4]`` trunk orientation, world <- trunk.

    Returns:
        ``[..., FEATURE_DIM]`` float32 (:data:`FEATURES`' order).
    """
    q = np.asarray(quat_wxyz, dtype=np.float64)[..., -1, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # R^T (0, 0, -1): the third row of R, negated
    gravity = -np.stack(
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1
    )
    parts = {
        "gravity": gravity,
        "gyro": np.asarray(gyro).mean(axis=-2),
        "accel": np.asarray(accel).mean(axis=-2),
        "joint_pos": np.asarray(joint_pos)[..., -1, :],
        "joint_vel": np.asarray(joint_vel)[..., -1, :],
        "joint_torque": np.asarray(joint_torque).mean(axis=-2),
    }
    return np.concatenate([parts[name] for name, *_ in FEATURES], axis=-1).astype(np.float32)


_SL = feature_slices()


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0.0, x, np.expm1(np.minimum(x, 0.0)))


def memory_rate(k: int, memory_steps: float) -> float:
    """The weight of the ``k``-th step's features (0 first) in the running mean: ``1/(k+1)``
    (the plain mean) until that falls below ``1/memory_steps``, then ``1/memory_steps`` (an
    exponential average over about ``memory_steps`` steps)."""
    return max(1.0 / (k + 1), 1.0 / memory_steps)


def running_mean(features: np.ndarray, memory_steps: float) -> np.ndarray:
    """The memory input of every step: ``m_0 = f_0``, ``m_k = m_(k-1) + a_k (f_k - m_(k-1))``
    with ``a_k = memory_rate(k, memory_steps)``.

    Args:
        features: ``[T, ..., FEATURE_DIM]`` one robot's (or a batch's) step features from
            its reset on, time first.
        memory_steps: the average's horizon in policy steps (``memory_s / policy_dt``).

    Returns:
        ``[T, ..., FEATURE_DIM]`` float32, row ``k`` the mean including step ``k``.
    """
    f = np.asarray(features, np.float64)
    out = np.empty(f.shape, np.float32)
    m = f[0].copy()
    out[0] = m
    for k in range(1, len(f)):
        m += memory_rate(k, memory_steps) * (f[k] - m)
        out[k] = m
    return out


@dataclass(frozen=True)
class ForceNetConfig:
    """The estimator network.

    Attributes:
        history: policy steps of features the MLP reads (oldest first); 20 (0.4 s, about
            a gait cycle) measured better than 10 (``docs/model_card_go1_force_net.md``).
        hidden: hidden layer widths (ELU).
        force_scale: [N] the network outputs force / force_scale (O(1) targets).
        policy_dt: [s] the policy period the features were made at.
        memory_s: [s] horizon of the running mean of the features (:func:`running_mean`);
            0: no memory (files from before 1.2.0). 10 s (1.2.0): the plain mean over a
            20 s training walk's first half, then an exponential average, so that a
            deployed estimator's steady state is in the training data.
        memory_axes: which outputs read the memory: ``"z"`` (1.2.0: the MLP reads the
            window alone, and the vertical force comes from a small head on the MLP's
            last hidden layer and the memory: the payload is a vertical matter, and the
            horizontal force keeps the window-only estimate that holds on plants the
            training never saw) or ``"xyz"`` (the MLP reads the memory beside the
            window: measured better on the model card's protocol and 2-3 N off on
            heavily damped Go1s walking fast, ``docs/model_card_go1_force_net.md``).
    """

    history: int = 20
    hidden: tuple[int, ...] = (512, 256, 128)
    force_scale: float = 20.0
    policy_dt: float = 0.02
    memory_s: float = 10.0
    memory_axes: str = "z"

    @property
    def memory_steps(self) -> float:
        """The memory's horizon in policy steps (0: no memory)."""
        return self.memory_s / self.policy_dt

    @property
    def input_dim(self) -> int:
        """The standardized input: the window, and the memory when there is one."""
        return (self.history + (1 if self.memory_s > 0 else 0)) * FEATURE_DIM

    @property
    def z_head(self) -> bool:
        """Whether the vertical force comes from the memory's own head."""
        return self.memory_s > 0 and self.memory_axes == "z"

    def __post_init__(self) -> None:
        if not (isinstance(self.history, int) and self.history >= 1):
            raise ConfigError(f"ForceNetConfig.history: expected an int >= 1, got {self.history!r}")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ConfigError(f"ForceNetConfig.hidden: expected widths >= 1, got {self.hidden!r}")
        if not (self.force_scale > 0 and self.policy_dt > 0):
            raise ConfigError("ForceNetConfig.force_scale and policy_dt: expected > 0")
        if not (math.isfinite(self.memory_s) and self.memory_s >= 0):
            raise ConfigError(f"ForceNetConfig.memory_s: expected >= 0 s, got {self.memory_s!r}")
        if self.memory_axes not in ("xyz", "z"):
            raise ConfigError(
                f"ForceNetConfig.memory_axes: expected 'xyz' or 'z', got {self.memory_axes!r}"
            )
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))


class ForceNet(nn.Module):
    """Standardized feature history ``[B, history, FEATURE_DIM]`` (and, with a memory, the
    running mean ``[B, FEATURE_DIM]``) -> force ``[B, 3]`` [N]."""

    def __init__(self, config: ForceNetConfig | None = None):
        super().__init__()
        self.config = config or ForceNetConfig()
        n_in = self.config.input_dim
        self.register_buffer("mean", torch.zeros(n_in))
        self.register_buffer("std", torch.ones(n_in))
        if self.config.z_head:  # the MLP reads the window; the head its last layer + memory
            n_in = self.config.history * FEATURE_DIM
            last = self.config.hidden[-1]
            self.z_head = nn.Sequential(
                nn.Linear(last + FEATURE_DIM, 64), nn.ELU(), nn.Linear(64, 1)
            )
        layers: list[nn.Module] = []
        for h in self.config.hidden:
            layers += [nn.Linear(n_in, h), nn.ELU()]
            n_in = h
        layers.append(nn.Linear(n_in, 3))
        self.mlp = nn.Sequential(*layers)

    def set_normalization(self, features: np.ndarray, memory: np.ndarray | None = None) -> None:
        """Mean and std per input from ``[S, history, FEATURE_DIM]`` training windows (and
        their ``[S, FEATURE_DIM]`` memory rows when the net has a memory)."""
        flat = np.asarray(features, np.float32).reshape(len(features), -1)
        if self.config.memory_s > 0:
            flat = np.concatenate([flat, self._memory_rows(memory, len(flat))], axis=1)
        t = torch.as_tensor(flat)
        self.mean.copy_(t.mean(0))
        self.std.copy_(t.std(0).clamp(min=1e-4))

    def _memory_rows(self, memory, n: int):
        if memory is None or tuple(memory.shape) != (n, FEATURE_DIM):
            got = None if memory is None else tuple(memory.shape)
            raise InputError(f"memory: expected [{n}, {FEATURE_DIM}] running means, got {got}")
        return memory

    def forward(self, history: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        x = history.reshape(history.shape[0], -1)
        if self.config.memory_s > 0:
            x = torch.cat([x, self._memory_rows(memory, x.shape[0]).to(x.dtype)], dim=1)
        x = (x - self.mean) / self.std
        if not self.config.z_head:
            return self.mlp(x) * self.config.force_scale
        nw = self.config.history * FEATURE_DIM
        h = self.mlp[:-1](x[:, :nw])
        out = self.mlp[-1](h)
        z = self.z_head(torch.cat([h, x[:, nw:]], dim=1))
        return torch.cat([out[:, :2], z], dim=1) * self.config.force_scale

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path, metadata: dict | None = None) -> None:
        """Weights, config and ``metadata`` (training record) in one torch file."""
        torch.save(
            {
                "kind": "force_net",
                "config": asdict(self.config),
                "state_dict": self.state_dict(),
                "metadata": dict(metadata or {}),
            },
            Path(path),
        )

    @classmethod
    def load(cls, path: str | Path) -> tuple[ForceNet, dict]:
        """``(net in eval mode, metadata)`` from :meth:`save`'s file."""
        blob = torch.load(Path(path), map_location="cpu", weights_only=True)
        kind = blob.get("kind") if isinstance(blob, dict) else type(blob).__name__
        if kind != "force_net":
            raise ConfigError(f"{path}: not a force_net file (kind {kind!r})")
        cfg = dict(blob["config"])
        cfg["hidden"] = tuple(cfg["hidden"])
        cfg.setdefault("memory_s", 0.0)  # files from before the memory have none
        cfg.setdefault("memory_axes", "xyz")
        net = cls(ForceNetConfig(**cfg))
        net.load_state_dict(blob["state_dict"])
        return net.eval(), dict(blob.get("metadata", {}))


def resolve_force_net(name_or_path: str | Path) -> Path:
    """The file of a shipped estimator name (``hybrid_hac/assets/<name>.pt``) or a path."""
    p = Path(name_or_path)
    if p.suffix == ".pt" and p.exists():
        return p
    asset = Path(__file__).resolve().parent.parent / "assets" / f"{name_or_path}.pt"
    if asset.exists():
        return asset
    raise ConfigError(f"force estimator {str(name_or_path)!r}: no such file or shipped asset")


class ProprioForceEstimator:
    """One robot's learned force estimate from its proprioceptive samples.

    Call :meth:`update` once per policy step with that step's samples (oldest first).
    Until ``history`` steps have been seen, and after a step with unusable samples
    (its history restarts), the estimate is unhealthy with the reason named.

    Args:
        net: a trained :class:`ForceNet`.
        max_force: [N] a larger estimate is unhealthy.
    """

    def __init__(self, net: ForceNet, max_force: float = 300.0, metadata: dict | None = None):
        self.net = net.eval()
        self.config = net.config
        self.max_force = float(max_force)
        self.metadata = dict(metadata or {})
        # The forward pass in NumPy, float32 as trained: a few small matrix products
        # per step (the first layer's weights stay in cache at half the float64 size);
        # the standardization folded into the first layer.
        lin = [m for m in net.mlp if isinstance(m, nn.Linear)]
        w = [m.weight.detach().double().numpy().T for m in lin]
        b = [m.bias.detach().double().numpy() for m in lin]
        mean = net.mean.detach().double().numpy()
        inv_std = 1.0 / net.std.detach().double().numpy()
        nw = w[0].shape[0]  # the first layer's inputs: the window (and the memory)
        b[0] = b[0] - (mean[:nw] * inv_std[:nw]) @ w[0]
        w[0] = inv_std[:nw, None] * w[0]
        self._w = [np.ascontiguousarray(x, dtype=np.float32) for x in w]
        self._b = [np.ascontiguousarray(x, dtype=np.float32) for x in b]
        self._zw: list[np.ndarray] = []
        self._zb: list[np.ndarray] = []
        if self.config.z_head:  # the memory's standardization folded into its rows
            zl = [m for m in net.z_head if isinstance(m, nn.Linear)]
            zw = [m.weight.detach().double().numpy().T for m in zl]
            zb = [m.bias.detach().double().numpy() for m in zl]
            last = zw[0].shape[0] - FEATURE_DIM
            zb[0] = zb[0] - (mean[nw:] * inv_std[nw:]) @ zw[0][last:]
            zw[0][last:] = inv_std[nw:, None] * zw[0][last:]
            self._zw = [np.ascontiguousarray(x, dtype=np.float32) for x in zw]
            self._zb = [np.ascontiguousarray(x, dtype=np.float32) for x in zb]
        # the window's rows, oldest first, then the memory's when the net has one
        rows = self.config.history + (1 if self.config.memory_s > 0 else 0)
        self._buf = np.zeros((rows, FEATURE_DIM), np.float32)
        self._raw = np.zeros((8, 4 + 3 + 3 + 3 * NUM_JOINTS))  # one row per sample
        self._seen = 0
        self._mem = np.zeros(FEATURE_DIM)  # running mean of the features since reset()
        self._mem_k = 0

    @classmethod
    def from_pretrained(cls, name_or_path: str | Path = "go1_force_net", **kwargs):
        """A shipped estimator by name (``hybrid_hac/assets/<name>.pt``) or a file."""
        net, meta = ForceNet.load(resolve_force_net(name_or_path))
        return cls(net, metadata=meta, **kwargs)

    def measured_error(self) -> tuple[float, float, float] | None:
        """The per-axis RMSE [N] (trunk frame) its training record measured on held-out
        walks (the first low level, outside the 0.3 s after each force change), or
        None when the file has no such record."""
        try:
            first = next(iter(self.metadata["scores"].values()))["settled"]
            err = tuple(float(first[f"rmse_{a}"]) for a in "xyz")
        except (KeyError, StopIteration, TypeError, ValueError):
            return None
        return err if all(math.isfinite(e) and e > 0 for e in err) else None

    def reset(self) -> None:
        """Forget the history and the memory (a new episode, another robot)."""
        self._seen = 0
        self._mem_k = 0

    def restart(self) -> None:
        """Forget the window alone (data that stopped or went bad: the estimate warms up
        again); the memory is the robot's and is kept, as for a step with NaN."""
        self._seen = 0

    def forward(self, window: np.ndarray, memory: np.ndarray | None = None) -> np.ndarray:
        """Force [N] (3,) float64, trunk frame, of one ``[history, FEATURE_DIM]`` window
        (and its ``[FEATURE_DIM]`` running mean when the net has a memory)."""
        x = np.asarray(window, dtype=np.float32).reshape(-1)
        if self.config.memory_s > 0:
            if memory is None or np.shape(memory) != (FEATURE_DIM,):
                got = None if memory is None else np.shape(memory)
                raise InputError(f"memory: expected [{FEATURE_DIM}] running means, got {got}")
            x = np.concatenate([x, np.asarray(memory, np.float32)])
        return self._forward_flat(x)

    def _forward_flat(self, x: np.ndarray) -> np.ndarray:
        x = x.reshape(-1)
        nw = self._w[0].shape[0]  # what the MLP reads: all of x, or the window alone
        h = x[:nw]
        for w, b in zip(self._w[:-1], self._b[:-1], strict=True):
            h = _elu(h @ w + b)
        out = h @ self._w[-1] + self._b[-1]
        if self._zw:  # the vertical head reads the last hidden layer and the memory
            z = _elu(np.concatenate([h, x[nw:]]) @ self._zw[0] + self._zb[0])
            out[2] = (z @ self._zw[1] + self._zb[1])[0]
        return out.astype(np.float64) * self.config.force_scale

    def update(self, samples: Sequence[ProprioSample]) -> ForceEstimate:
        """The estimate after this policy step's samples (oldest first).

        Raises:
            InputError: no samples.
        """
        if not samples:
            raise InputError("samples: expected the policy step's samples, got none")
        n = len(samples)
        if n > len(self._raw):
            self._raw = np.zeros((n, self._raw.shape[1]))
        raw = self._raw[:n]  # quat (4), gyro, accel, q, dq, tau: one row per sample
        for row, s in zip(raw, samples, strict=True):
            row[:4] = s.quat_wxyz
            row[4:7] = s.gyro
            row[7:10] = s.accel
            row[10:22] = s.joint_pos
            row[22:34] = s.joint_vel
            row[34:46] = s.joint_torque
        # step_features' reduction, written out for one robot (tests compare the two)
        quat = raw[-1, :4]
        norm = math.sqrt(float(quat @ quat))
        if not norm > 0.0 or not np.isfinite(raw).all():
            self._seen = 0
            return self._unhealthy("proprio estimator: a sample holds NaN or inf")
        w, x, y, z = (quat / norm).tolist()
        feat = np.empty(FEATURE_DIM, np.float32)
        feat[_SL["gravity"]] = (2 * (w * y - x * z), -2 * (y * z + w * x), 2 * (x * x + y * y) - 1)
        mean = raw.sum(axis=0) * (1.0 / n)
        feat[_SL["gyro"]] = mean[4:7]
        feat[_SL["accel"]] = mean[7:10]
        feat[_SL["joint_pos"]] = raw[-1, 10:22]
        feat[_SL["joint_vel"]] = raw[-1, 22:34]
        feat[_SL["joint_torque"]] = mean[34:46]
        R = quat_to_rotmat_wxyz(quat / norm)
        H = self.config.history
        self._buf[: H - 1] = self._buf[1:H]
        self._buf[H - 1] = feat
        self._seen += 1
        if self.config.memory_s > 0:  # running_mean's rule, one step
            if self._mem_k == 0:
                self._mem[:] = feat
            else:
                self._mem += memory_rate(self._mem_k, self.config.memory_steps) * (feat - self._mem)
            self._mem_k += 1
            self._buf[H] = self._mem
        if self._seen < H:
            return self._unhealthy(f"proprio estimator: warming up ({self._seen} of {H} steps)")
        f_body = self._forward_flat(self._buf)
        problems = []
        mag = math.sqrt(float(f_body @ f_body))
        if not math.isfinite(mag):
            problems.append("proprio estimate holds NaN or inf")
        elif mag > self.max_force:
            problems.append(f"proprio force {mag:.0f} N above {self.max_force:.0f} N")
        return ForceEstimate(
            force_world=R @ f_body,
            force_body=f_body,
            healthy=not problems,
            source="proprio",
            problems=tuple(problems),
        )

    def _unhealthy(self, why: str) -> ForceEstimate:
        return ForceEstimate(
            force_world=np.zeros(3),
            force_body=np.zeros(3),
            healthy=False,
            source="proprio",
            problems=(why,),
        )
