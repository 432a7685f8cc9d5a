"""bf16 autocast's roundings on fp32 kernels: what bf16 does to training, measured where bf16 is not native.

``torch.autocast(dtype=torch.bfloat16)`` casts the operands of convolutions and matrix products to bf16, and
every activation after them stays bf16 (batch norm, ReLU, additions and pooling compute in fp32 internally
and round their result). On a CPU without AMX or AVX512-BF16 those kernels are emulated and 7-25x slower
than fp32 (benchmarks/bc_network_speed.md), too slow to train a BC policy to compare its success with an
fp32 one. ``SimulatedBf16`` applies the same roundings to fp32 kernels instead, at 85-90 % of fp32's speed:
inside it, the operands of convolutions and matrix products are rounded to bf16 and so is every
floating-point result, and since the roundings are casts, autograd rounds the gradients flowing back
through them to bf16 as well (what the bf16 backward kernels produce).

What it does not reproduce: how a bf16 kernel rounds inside (accumulation order, fused steps), so some
values differ by a bf16 ulp from real autocast's. On the BC ResNet the simulation is 3x closer to real
autocast than fp32 is at the head's output, and 9x closer in the gradient (tests/bc/test_bf16_simulation.py).

    with SimulatedBf16():
        output = network(image, proprio)
    loss = bc_loss(output, ...)  # fp32, as under autocast
    loss.backward()
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch.overrides import TorchFunctionMode

# The ops autocast runs in bf16 that a BC network uses (torch's CPU autocast "lower precision" list).
_BF16_OPERAND_OPS = frozenset(
    {
        torch.conv1d,
        torch.conv2d,
        torch.conv3d,  # F.conv1d/2d/3d are these same builtins
        F.linear,
        torch.matmul,
        torch.mm,
        torch.bmm,
        torch.addmm,
        torch.baddbmm,
        torch.Tensor.matmul,
        torch.Tensor.mm,
        torch.Tensor.__matmul__,
    }
)


def round_to_bf16(value: Any) -> Any:
    """An fp32 tensor rounded to the nearest bf16 value (kept in fp32); anything else unchanged."""
    if isinstance(value, torch.Tensor) and value.dtype == torch.float32:
        return value.to(torch.bfloat16).to(torch.float32)
    return value


def _round_all(value: Any) -> Any:
    """``round_to_bf16`` on every tensor in nested tuples (named ones too), lists and dicts."""
    if isinstance(value, torch.Tensor):
        return round_to_bf16(value)
    if isinstance(value, tuple):
        items = [_round_all(item) for item in value]
        return type(value)._make(items) if hasattr(value, "_fields") else tuple(items)
    if isinstance(value, list):
        return [_round_all(item) for item in value]
    if isinstance(value, dict):
        return {key: _round_all(item) for key, item in value.items()}
    return value


class SimulatedBf16(TorchFunctionMode):
    """Round what bf16 autocast would compute in bf16, computing in fp32 (see the module docstring)."""

    def __torch_function__(self, func, types, args=(), kwargs=None):  # noqa: ANN001 - torch's protocol
        kwargs = kwargs or {}
        name = getattr(func, "__name__", "")
        # Property reads (`.shape`, `.grad`) and in-place methods must keep returning the tensor itself.
        if name == "__get__" or name == "__set__" or name.endswith("_"):
            return func(*args, **kwargs)
        if func in _BF16_OPERAND_OPS:
            args, kwargs = _round_all(args), _round_all(kwargs)
        return _round_all(func(*args, **kwargs))
