"""Fine-tuning BC with RL: the RL policy starts as the BC network's policy (the paper's fine-tuning baseline).

The original (``init_from_bc`` with ``rl_policy_layer_sizes=[]``, docs/original.md §7) copies the BC head's
offset-0 block into the mean layer of a Gaussian head with no hidden layer, and the BC encoder into the
observation network. Here the policy's input is the BC head's ([features, proprioception], in that order)
and its torso has the head's hidden layers (none for the ResNet's linear head, one tanh layer for hand_vil's),
so copying the head's rows of the continuous components makes the policy's mean, denormalized with the BC
statistics, the BC action. The BC gripper head is a classifier whose argmax is not differentiable (pitfall
27); its ±2 command is kept under the policy, whose gripper output starts at 0 and adds to it, so the first
actions are exactly the BC policy's. With the encoder frozen the features come from the base (cached in the
replay); with the full network an ``ObservationNet`` holding a copy of the BC encoder runs in the learner
(``rrlfd.rl.encoders``).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from rrlfd.errors import ConfigError


def bc_network_of(base: object) -> nn.Module:
    """The BC network behind ``base`` (a ``BCPolicy``, possibly wrapped for the policy's inputs).

    Raises:
        ConfigError: the base is not a BC policy.
    """
    inner = getattr(base, "base", base)
    network = getattr(inner, "network", None)
    if network is None or not hasattr(network, "head"):
        raise ConfigError(
            "fine-tuning starts from a BC network; train on a BC base (`--bc RUN`), not "
            f"{type(inner).__name__}."
        )
    return network


def bc_policy_shape(network: nn.Module) -> dict[str, Any]:
    """The ``DMPOConfig`` policy fields whose torso has the BC head's shape (to copy it in).

    A linear head (the ResNet's) gives no hidden layer; the hand_vil head (Dense → tanh → Dense) one tanh
    layer of its width.
    """
    head = network.head
    if isinstance(head, nn.Linear):
        return {"policy_hidden_sizes": ()}
    return {"policy_hidden_sizes": (int(head[0].out_features),), "policy_torso": "tanh"}


@torch.no_grad()
def init_policy_from_bc(policy: nn.Module, network: nn.Module) -> None:
    """Copy the BC head into ``policy``: hidden layers into the torso, offset-0 action rows into the mean.

    The mean layer's gripper row is zero, so the base's gripper command stands.

    Args:
        policy: a ``GaussianPolicy`` shaped by ``bc_policy_shape`` whose input is the BC head's input.
        network: the ``BCNetwork``.

    Raises:
        ConfigError: the policy's torso or sizes differ from the BC head's.
    """
    layers = [network.head] if isinstance(network.head, nn.Linear) else list(network.head)
    hidden, last = [m for m in layers[:-1] if isinstance(m, nn.Linear)], layers[-1]
    torso = [m for m in policy.torso.modules() if isinstance(m, nn.Linear)]
    sizes = [(m.in_features, m.out_features) for m in (*torso, policy.mean_head)]
    wanted = [(m.in_features, m.out_features) for m in hidden] + [(last.in_features, policy.action_dim)]
    if sizes != wanted or (hidden and not isinstance(policy.torso, nn.Sequential)):
        raise ConfigError(
            f"fine-tuning copies the BC head (layers {wanted}) into a policy of the same shape, got {sizes}; "
            "build it with `rrlfd train-rl --method finetune-*`, which sets the policy's layers."
        )
    for target, source in zip(torso, hidden, strict=True):
        target.load_state_dict(source.state_dict())
    gripper, grip_logits = network.gripper_index, network.num_grip_logits
    continuous = [j for j in range(network.action_dim) if j != gripper]  # env columns, in the head's order
    rows = torch.arange(grip_logits, network.block_dim)  # the offset-0 block's continuous outputs
    mean = policy.mean_head
    mean.weight.zero_()
    mean.bias.zero_()
    mean.weight[continuous] = last.weight[rows].to(mean.weight)
    mean.bias[continuous] = last.bias[rows].to(mean.bias)
