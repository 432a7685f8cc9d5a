"""What the learners share: fast Adam, clipping without host syncs, skipped bad steps, CPU weights, bf16."""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import torch
from torch import Tensor, nn

from rrlfd.errors import DataError, TrainingError


def adam(parameters: Iterable[nn.Parameter], lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel where torch has one for the device (CPU since torch 2.4), else foreach."""
    parameters = list(parameters)
    try:
        return torch.optim.Adam(parameters, lr=lr, fused=True)
    except RuntimeError:
        return torch.optim.Adam(parameters, lr=lr, foreach=True)


def bf16_autocast(device: torch.device, enabled: bool) -> contextlib.AbstractContextManager[Any]:
    """bfloat16 autocast on ``device`` where ``enabled`` (a learner's ``use_bf16``), else nothing."""
    if not enabled:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def clip_gradients(parameters: Iterable[nn.Parameter], max_norm: float | None) -> Tensor:
    """Clip to ``max_norm`` (None: leave them) and return the global norm before clipping (no host sync)."""
    grads = [p for p in parameters if p.grad is not None]
    if max_norm is None:
        return torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(p.grad) for p in grads]))
    return torch.nn.utils.clip_grad_norm_(grads, max_norm)


def step_if_finite(optimizer: torch.optim.Optimizer, loss: Tensor, grad_norm: Tensor) -> bool:
    """Apply ``optimizer.step()`` unless the loss or the gradient norm is NaN or inf; then drop the gradients.

    Args:
        optimizer: the optimizer whose parameters hold the gradients of ``loss``.
        loss: [] the loss the gradients came from.
        grad_norm: [] their global norm before clipping (clipping turns a non-finite norm into NaN grads).

    Returns:
        Whether the step was applied; if not, the weights and the optimizer's state are unchanged.
    """
    # The one host sync of the step: a NaN that reached Adam's moments would stay in the weights for good.
    finite = bool(torch.isfinite(loss) & torch.isfinite(grad_norm))
    if finite:
        optimizer.step()
    else:
        optimizer.zero_grad(set_to_none=True)
    return finite


class NonfiniteGuard:
    """Skip a learner's non-finite optimizer steps, count them, and stop a run that has them in every update.

    A learner calls ``step`` in place of each ``optimizer.step()`` and ``end_update`` once at the end of each
    update. ``consecutive`` is part of the learner's state, so that a resumed run counts on.

    Args:
        max_updates: raise after this many updates in a row with at least one skipped step.
        learner: the learner's flag prefix (``dmpo``, ``td3``), for the error message.
        device: where the metric tensor goes.
    """

    def __init__(self, max_updates: int, learner: str, device: torch.device) -> None:
        self.max_updates, self.learner, self.device = max_updates, learner, device
        self.consecutive = 0
        self._skipped = 0

    def step(self, optimizer: torch.optim.Optimizer, loss: Tensor, grad_norm: Tensor) -> bool:
        """``step_if_finite``, counting the step in this update's metric if it was skipped."""
        applied = step_if_finite(optimizer, loss, grad_norm)
        self._skipped += not applied
        return applied

    def end_update(self) -> Tensor:
        """Close the update: returns [] how many of its optimizer steps were skipped.

        Raises:
            TrainingError: if this is the ``max_updates``-th update in a row with a skipped step.
        """
        skipped, self._skipped = self._skipped, 0
        self.consecutive = self.consecutive + 1 if skipped else 0
        if self.consecutive >= self.max_updates:
            name = self.learner
            raise TrainingError(
                f"the {name} learner's loss or gradients were NaN or inf in {self.consecutive} updates in a "
                f"row (their steps were skipped); lower the learning rates (`--{name}.critic-lr`, "
                f"`--{name}.policy-lr`), check the rewards and observations for NaN or inf, or raise "
                f"`--{name}.max-nonfinite-updates`."
            )
        return torch.tensor(float(skipped), device=self.device)


def cpu_state(module: nn.Module) -> dict[str, Tensor]:
    """A copy of ``module``'s weights on the CPU (a learner's ``policy_state()`` for the actors)."""
    return {k: v.detach().to("cpu", copy=True) for k, v in module.state_dict().items()}


def learner_state(learner: Any, networks: Sequence[str], optimizers: Sequence[str]) -> dict[str, Any]:
    """The resumable state shared by the learners: step counts, generator, networks and optimizers by name.

    Args:
        learner: a learner with ``num_steps``, ``nonfinite`` (a :class:`NonfiniteGuard`), ``generator``
            and the named attributes.
        networks: its modules' attribute names (online and target).
        optimizers: its optimizers' attribute names.
    """
    return {
        "num_steps": learner.num_steps,
        "nonfinite_updates": learner.nonfinite.consecutive,
        **{name: getattr(learner, name).state_dict() for name in (*networks, *optimizers)},
        "generator": learner.generator.get_state(),
    }


def load_learner_state(
    learner: Any, state: Mapping[str, Any], networks: Sequence[str], optimizers: Sequence[str]
) -> None:
    """Restore what :func:`learner_state` saved.

    Raises:
        DataError: a network of the state does not fit the learner's (another config or size).
    """
    try:
        for name in networks:
            getattr(learner, name).load_state_dict(state[name])
    except RuntimeError as error:
        raise DataError(
            f"learner state does not fit these networks ({str(error).splitlines()[0]}); build the "
            "learner with the config the state was saved with."
        ) from error
    for name in optimizers:
        getattr(learner, name).load_state_dict(state[name])
    learner.generator.set_state(state["generator"])
    learner.num_steps = int(state["num_steps"])
    # States saved before the count existed come from runs without the check: none counted yet.
    learner.nonfinite.consecutive = int(state.get("nonfinite_updates", 0))
