"""What the learners share: Adam with the fastest kernel, clipping without host syncs, CPU weight copies."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import Tensor, nn


def adam(parameters: Iterable[nn.Parameter], lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel where torch has one for the device (CPU since torch 2.4), else foreach."""
    parameters = list(parameters)
    try:
        return torch.optim.Adam(parameters, lr=lr, fused=True)
    except RuntimeError:
        return torch.optim.Adam(parameters, lr=lr, foreach=True)


def clip_gradients(parameters: Iterable[nn.Parameter], max_norm: float | None) -> Tensor:
    """Clip to ``max_norm`` (None: leave them) and return the global norm before clipping (no host sync)."""
    grads = [p for p in parameters if p.grad is not None]
    if max_norm is None:
        return torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(p.grad) for p in grads]))
    return torch.nn.utils.clip_grad_norm_(grads, max_norm)


def cpu_state(module: nn.Module) -> dict[str, Tensor]:
    """A copy of ``module``'s weights on the CPU (a learner's ``policy_state()`` for the actors)."""
    return {k: v.detach().to("cpu", copy=True) for k, v in module.state_dict().items()}
