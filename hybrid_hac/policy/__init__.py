"""Inference: what running a trained policy needs, and nothing of training.

* :mod:`.layouts`: the observation layouts of both stages (:class:`ObsLayout`, with
  signatures that checkpoints store) and the functions that build the observations;
* :mod:`.networks`: the low-level networks (:class:`HacActorCritic`: encoder,
  force and velocity heads, decoder, actor, asymmetric critic);
* :mod:`.checkpoint`: checkpoint I/O (atomic writes, ``weights_only`` loading, layout
  checks) and :func:`load_low_level` with the checkpoint's :class:`DeployInfo`;
* :mod:`.export`: ONNX and TorchScript export.

The layers: ``cli > eval > rl > {compliance, sim} > estimation > policy > robot``
(``tests/test_architecture.py``); nothing here imports the simulator, the estimators
or the training code.
"""

from hybrid_hac._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "ObsLayout": "layouts",
        "critic_layout": "layouts",
        "high_level_layout": "layouts",
        "policy_layout": "layouts",
        "ActorCriticConfig": "networks",
        "HacActorCritic": "networks",
        "DeployInfo": "checkpoint",
        "PAPER_DEPLOY": "checkpoint",
        "load_checkpoint": "checkpoint",
        "load_low_level": "checkpoint",
        "resolve_checkpoint": "checkpoint",
    },
)

__all__ = [
    "ActorCriticConfig",
    "DeployInfo",
    "HacActorCritic",
    "ObsLayout",
    "PAPER_DEPLOY",
    "critic_layout",
    "high_level_layout",
    "load_checkpoint",
    "load_low_level",
    "policy_layout",
    "resolve_checkpoint",
]
