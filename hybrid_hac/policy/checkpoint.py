"""Checkpoints: atomic writes, ``weights_only`` loading, layout signatures.

A checkpoint is a plain dict of tensors and plain data (no pickled classes), written
to a temporary file and renamed into place, so an interrupted write (even SIGKILL)
leaves the previous checkpoint intact. Numpy arrays are stored as tensors and turned
back on load. Every checkpoint carries its configuration and the signatures of the
observation layouts it was trained with; :func:`check_layout` refuses a checkpoint
whose layout differs from the code's, naming the difference.
"""

from __future__ import annotations

import hashlib
import logging
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hybrid_hac.errors import CheckpointError
from hybrid_hac.policy.layouts import layout_difference, policy_layout, signature_size

__all__ = [
    "ASSETS_DIR",
    "DeployInfo",
    "PAPER_DEPLOY",
    "TRAINING_STATE",
    "check_layout",
    "deploy_info",
    "load_low_level",
    "code_version",
    "from_storable",
    "load_checkpoint",
    "resolve_checkpoint",
    "resume_config",
    "save_checkpoint",
    "to_storable",
    "weights_digest",
]

FORMAT_VERSION = 2
"""The checkpoint format this code writes. 2: a stage-two checkpoint holds its admittance
law as one ``law`` block (at the top level, in its config and in its network's law
prior); 1 spelled out its settings in each, and :func:`load_checkpoint` reads such a
file as format 2."""

_LAW_KEYS = ("alpha", "beta", "form", "threshold_on")

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
"""Where the shipped checkpoints live (``<name>.pt``)."""


def resolve_checkpoint(
    name_or_path: str | os.PathLike | None, default: str | None = None, what: str = ""
) -> Path:
    """A checkpoint path from a path or a shipped name (``hybrid_hac/assets/<name>.pt``).

    Args:
        name_or_path: a file, or the name of a shipped checkpoint; ``None`` = ``default``.
        default: the shipped name used when ``name_or_path`` is None.
        what: what the checkpoint is, for the error message (``"low-level"``).

    Raises:
        CheckpointError: neither a file nor a shipped checkpoint (names what was tried
            and what is shipped).
    """
    ref = default if name_or_path is None else name_or_path
    if ref is None:
        raise CheckpointError(f"no {what or 'checkpoint'} given and no default")
    p = Path(ref)
    if p.is_file():
        return p
    name = p.name.removesuffix(".pt") if p.parent == Path(".") else None
    shipped = ASSETS_DIR / f"{name}.pt" if name else None
    if shipped is not None and shipped.is_file():
        return shipped
    have = sorted(x.stem for x in ASSETS_DIR.glob("*.pt")) if ASSETS_DIR.is_dir() else []
    label = f"{what} checkpoint" if what else "checkpoint"
    raise CheckpointError(
        f"{label} {str(ref)!r} not found: no such file, and no shipped checkpoint of that "
        f"name (shipped: {', '.join(have) or 'none yet'}); give a shipped name or a path"
    )


def to_storable(x: Any) -> Any:
    """Recursively turn numpy arrays into tensors and tuples into lists."""
    if isinstance(x, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(x))
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, dict):
        return {k: to_storable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_storable(v) for v in x]
    return x


def from_storable(x: Any) -> Any:
    """Inverse of :func:`to_storable` for the parts that were numpy (tensors -> numpy)."""
    if isinstance(x, torch.Tensor):
        return x.numpy()
    if isinstance(x, dict):
        return {k: from_storable(v) for k, v in x.items()}
    if isinstance(x, list):
        return [from_storable(v) for v in x]
    return x


def save_checkpoint(obj: dict, path: str | os.PathLike) -> Path:
    """Write ``obj`` atomically to ``path`` (temporary file, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    obj = {"format_version": FORMAT_VERSION, **obj}
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | os.PathLike, stage: str | None = None) -> dict:
    """Load a checkpoint with ``torch.load(weights_only=True)``.

    Args:
        stage: when given (``"low"``, ``"high"``), a checkpoint of another stage is a
            :class:`CheckpointError` naming both.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt, truncated or foreign file
        # Not torch's own message: it suggests weights_only=False, which would run any
        # code a pickle holds.
        raise CheckpointError(
            f"{path} is not a readable hybrid_hac checkpoint ({_file_kind(path)}; "
            f"torch.load failed with {type(exc).__name__}). Use a file written by "
            "hybrid-hac train or a shipped name; a checkpoint is never loaded with "
            "weights_only=False, since that would run whatever code the file holds"
        ) from exc
    if not isinstance(ckpt, dict) or "format_version" not in ckpt:
        raise CheckpointError(f"{path} is not a hybrid_hac checkpoint (no format_version)")
    if ckpt["format_version"] > FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has format {ckpt['format_version']}; this code reads up to {FORMAT_VERSION}"
        )
    if stage is not None and ckpt.get("stage") != stage:
        raise CheckpointError(f"{path} is a {ckpt.get('stage')!r} checkpoint, not {stage!r}")
    return _upgrade(ckpt)


def _upgrade(ckpt: dict) -> dict:
    """A format-1 checkpoint read as format 2 (the only difference: a stage-two law's
    settings, at the top level, in the config and in the network's law prior, become
    one ``law`` block; the reward's law had no bound, the prior's had one)."""
    if ckpt["format_version"] >= 2 or ckpt.get("stage") != "high":
        return ckpt
    ckpt = dict(ckpt, format_version=2)

    def fold(d: dict, keys=_LAW_KEYS, bound=None) -> dict:
        d = dict(d)
        law = {k: d.pop(k) for k in keys if k in d}
        return {**d, "law": {"max_correction": bound, **law}} if law else d

    ckpt = fold(ckpt)
    if isinstance(ckpt.get("config"), dict):
        ckpt["config"] = fold(ckpt["config"])
    prior = ckpt.get("network", {}).get("law_prior")
    if isinstance(prior, dict):
        prior = fold(prior, (*_LAW_KEYS, "max_correction"))
        ckpt["network"] = {**ckpt["network"], "law_prior": prior}
    return ckpt


def _file_kind(path: Path) -> str:
    """A few words on what a file that torch cannot read looks like."""
    size = path.stat().st_size
    head = path.read_bytes()[:512]
    if size == 0:
        return "the file is empty"
    if head.startswith(b"PK"):
        return f"a zip archive of {size} bytes, perhaps truncated or from another program"
    try:
        head.decode("utf-8")
        return f"a text file of {size} bytes"
    except UnicodeDecodeError:
        return f"{size} bytes of binary data that is not a torch archive"


def resume_config(path, stage: str, config_cls, cfg):
    """Load a checkpoint to resume and the run's config.

    The saved config wins, except ``total_samples`` and ``max_wall_time_s`` from
    ``cfg``, which extend (or cap) the resumed run.

    Returns:
        ``(checkpoint dict, config)``.
    """
    from hybrid_hac.config import from_dict, replace, to_dict

    ckpt = load_checkpoint(path, stage)
    saved = from_dict(config_cls, ckpt["config"])
    new_keys = _missing_keys(ckpt["config"], to_dict(saved))
    if new_keys:
        logging.getLogger(__name__).warning(
            "resuming %s: its config predates these fields, which take today's defaults: %s",
            path,
            ", ".join(new_keys),
        )
    return ckpt, replace(
        saved, total_samples=cfg.total_samples, max_wall_time_s=cfg.max_wall_time_s
    )


def _missing_keys(saved: dict, full: dict, prefix: str = "") -> list[str]:
    """Dotted names of the fields of ``full`` that the saved config dict lacks."""
    out = []
    for k, v in full.items():
        if k not in saved:
            out.append(prefix + k)
        elif isinstance(v, dict) and isinstance(saved[k], dict):
            out.extend(_missing_keys(saved[k], v, f"{prefix}{k}."))
    return out


def check_layout(ckpt: dict, key: str, expected_signature: str, path: str = "") -> None:
    """Refuse a checkpoint whose layout ``key`` differs from ``expected_signature``."""
    found = ckpt.get("layouts", {}).get(key)
    if found is None:
        raise CheckpointError(f"checkpoint {path} records no {key!r} observation layout")
    diff = layout_difference(expected_signature, found)
    if diff:
        raise CheckpointError(
            f"checkpoint {path} was trained with another {key!r} observation layout: {diff}"
        )


def weights_digest(state_dict: dict) -> str:
    """SHA-1 of a module's weights (every tensor of ``state_dict``, in key order, as
    float32 bytes): one policy's fingerprint, the same on every machine."""
    h = hashlib.sha1()
    for key in sorted(state_dict):
        t = state_dict[key]
        if not isinstance(t, torch.Tensor):
            continue
        h.update(key.encode())
        h.update(t.detach().to("cpu", torch.float32).contiguous().numpy().tobytes())
    return h.hexdigest()


def code_version() -> str:
    """Package version plus the git commit when run from a checkout."""
    from hybrid_hac import __version__

    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
            check=False,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return f"{__version__}+{rev}" if rev else __version__


@dataclass(frozen=True)
class DeployInfo:
    """What running a low-level checkpoint needs besides its weights: the facts of
    the environment it was trained in (its ``deploy`` block, or for a checkpoint
    without one, read from its training configuration).

    Attributes:
        robot: robot name (:func:`hybrid_hac.robot.load_robot`).
        dt: policy period [s] (physics step x decimation).
        physics_dt: the simulator's step [s] (the sensor period it was trained with).
        action_scale: q* = q_default + action_scale * a [rad].
        clip_actions: actions are clipped to +-clip_actions.
        clock_frequency: f of the clock signal [Hz].
        history_length: H, observations in the encoder's history.
        command_ranges: ``((vx_lo, vx_hi), (vy_lo, vy_hi), (wz_lo, wz_hi))`` the
            commands were drawn from [m/s, m/s, rad/s].
        ablation: which estimation heads the policy uses (``"full"``, ...).
    """

    robot: str
    dt: float
    physics_dt: float
    action_scale: float
    clip_actions: float
    clock_frequency: float
    history_length: int
    command_ranges: tuple[tuple[float, float], ...]
    ablation: str = "full"

    def to_dict(self) -> dict:
        """Plain form (the checkpoint's ``deploy`` block)."""
        return {
            "robot": self.robot,
            "dt": self.dt,
            "physics_dt": self.physics_dt,
            "action_scale": self.action_scale,
            "clip_actions": self.clip_actions,
            "clock_frequency": self.clock_frequency,
            "history_length": self.history_length,
            "command_ranges": [list(r) for r in self.command_ranges],
            "ablation": self.ablation,
        }


PAPER_DEPLOY = DeployInfo(
    robot="go1",
    dt=0.02,
    physics_dt=0.005,
    action_scale=0.25,
    clip_actions=10.0,
    clock_frequency=2.5,
    history_length=10,
    command_ranges=((-2.0, 2.0), (-1.0, 1.0), (-2.0, 2.0)),
)
"""The paper's stage-one facts (50 Hz policy on 200 Hz physics, legged_gym's action
scale and clip, the 2.5 Hz clock, H = 10, Table III's command ranges): what
:class:`~hybrid_hac.compliance.HybridController` assumes for a policy given without
its checkpoint. Equal to what :class:`~hybrid_hac.sim.config.EnvConfig`'s defaults
give (tested)."""


def deploy_info(ckpt: dict, path: str = "") -> DeployInfo:
    """The :class:`DeployInfo` of a low-level checkpoint dict.

    Raises:
        CheckpointError: a field it needs is missing (named).
    """
    block = ckpt.get("deploy")
    try:
        if block is not None:
            return DeployInfo(
                robot=str(block["robot"]),
                dt=float(block["dt"]),
                physics_dt=float(block["physics_dt"]),
                action_scale=float(block["action_scale"]),
                clip_actions=float(block["clip_actions"]),
                clock_frequency=float(block["clock_frequency"]),
                history_length=int(block["history_length"]),
                command_ranges=tuple(tuple(float(v) for v in r) for r in block["command_ranges"]),
                ablation=str(block.get("ablation", "full")),
            )
        env = ckpt["config"]["env"]
        cmd = env["commands"]
        return DeployInfo(
            robot=str(env["robot"]),
            dt=float(env["physics_dt"]) * int(env["decimation"]),
            physics_dt=float(env["physics_dt"]),
            action_scale=float(env["action_scale"]),
            clip_actions=float(env["clip_actions"]),
            clock_frequency=float(env["clock_frequency"]),
            history_length=int(env["history_length"]),
            command_ranges=tuple(
                tuple(float(v) for v in cmd[k]) for k in ("vx_range", "vy_range", "wz_range")
            ),
            ablation=str(ckpt["config"].get("ablation", "full")),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(
            f"checkpoint {path} lacks what deployment needs ({type(exc).__name__}: {exc}); "
            "expected a 'deploy' block or a training config with env.physics_dt, "
            "decimation, action_scale, clip_actions, clock_frequency, history_length, commands"
        ) from exc


def load_low_level(path: str | os.PathLike):
    """Load a low-level checkpoint's policy for inference, without training code.

    Returns:
        ``(policy, deploy, meta)``: the ``HacActorCritic`` in eval mode, its
        :class:`DeployInfo`, and the checkpoint's other metadata (samples, version,
        metrics, ...; no weights or training state).

    Raises:
        CheckpointError: not a low-level checkpoint, another observation layout than
            this code builds (the difference named), or missing fields.
    """
    from hybrid_hac.policy.networks import HacActorCritic, actor_critic_config

    ckpt = load_checkpoint(path, "low")
    if "config" not in ckpt or "model" not in ckpt:
        raise CheckpointError(f"{path} lacks its config or model weights")
    pol = policy_layout()
    check_layout(ckpt, "policy", pol.signature(), str(path))
    deploy = deploy_info(ckpt, str(path))
    critic_sig = ckpt["layouts"].get("critic")
    if critic_sig is None:
        raise CheckpointError(f"checkpoint {path} records no 'critic' observation layout")
    actions = pol.slice("last_action")  # a_{t-1}: one entry per action
    cfg = actor_critic_config(
        dict(ckpt["config"].get("network", {})),
        deploy.ablation,
        pol.size,
        signature_size(critic_sig),
        deploy.history_length,
        actions.stop - actions.start,
    )
    policy = HacActorCritic(cfg)
    policy.load_state_dict(ckpt["model"])
    policy.eval()
    meta = {k: v for k, v in ckpt.items() if k not in ("model", *TRAINING_STATE)}
    return policy, deploy, meta


TRAINING_STATE = ("ppo", "optim", "storage", "env", "obs", "torch_rng", "metric_log")
"""Checkpoint keys that only a training run needs (optimizer, rollout, simulator and
random-generator state, the per-iteration metrics): what a deployable checkpoint
leaves out."""
