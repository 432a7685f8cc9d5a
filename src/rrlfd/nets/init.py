"""Weight initializers that match TensorFlow/Sonnet's, so that the networks start as Acme's do.

torch stores a linear weight as [out, in]; TensorFlow as [in, out]. Both call ``in`` the fan-in, so the
formulas below read the same as TensorFlow's. For a convolution weight [out, in, *kernel] the receptive field
size multiplies both fans, as in TensorFlow.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import Tensor

FanMode = Literal["fan_in", "fan_out", "fan_avg"]
Distribution = Literal["uniform", "truncated_normal", "untruncated_normal"]

_TRUNCATION_STDS = 2.0
"""TensorFlow's truncated normal redraws values beyond two standard deviations."""
_TRUNCATED_UNIT_NORMAL_STD = 0.87962566103423978
"""Standard deviation of a unit normal truncated to [-2, 2] (TensorFlow's VarianceScaling divides by it)."""
_UNIFORM_VARIANCE_FACTOR = 3.0
"""U[-l, l] has variance l**2 / 3."""


def fans(tensor: Tensor) -> tuple[int, int]:
    """Return (fan_in, fan_out) of a weight tensor.

    Args:
        tensor: [out, in] linear weight or [out, in, *kernel] convolution weight.

    Returns:
        The number of inputs and outputs of one unit, times the receptive field size for a convolution.

    Raises:
        ValueError: if the tensor has fewer than two dimensions.
    """
    if tensor.dim() < 2:
        raise ValueError(f"fans need a weight with at least 2 dimensions, got shape {list(tensor.shape)}.")
    receptive_field = math.prod(tensor.shape[2:])
    return tensor.shape[1] * receptive_field, tensor.shape[0] * receptive_field


@torch.no_grad()
def truncated_normal_(tensor: Tensor, std: float, generator: torch.Generator | None = None) -> Tensor:
    """Fill ``tensor`` in place with N(0, std²) truncated at ±2 std (TensorFlow's ``TruncatedNormal``).

    Args:
        tensor: any tensor.
        std: standard deviation of the normal before truncation.
        generator: random generator (default: torch's global one).

    Returns:
        ``tensor``.

    Raises:
        ValueError: if ``std`` is not positive.
    """
    if not std > 0:
        raise ValueError(f"truncated normal std must be positive, got {std}.")
    bound = _TRUNCATION_STDS * std
    return torch.nn.init.trunc_normal_(tensor, mean=0.0, std=std, a=-bound, b=bound, generator=generator)


@torch.no_grad()
def variance_scaling_(
    tensor: Tensor,
    scale: float = 1.0,
    mode: FanMode = "fan_in",
    distribution: Distribution = "truncated_normal",
    generator: torch.Generator | None = None,
) -> Tensor:
    """Fill ``tensor`` in place like TensorFlow/Sonnet's ``VarianceScaling(scale, mode, distribution)``.

    The variance of the weights is ``scale / n`` with ``n`` the fan-in, fan-out or their mean. Sonnet's own
    default is ``VarianceScaling(1.0, "fan_in", "truncated_normal")``; Acme's LayerNormMLP uses
    ``VarianceScaling(0.333, "fan_out", "uniform")``.

    Args:
        tensor: [out, in] or [out, in, *kernel] weight.
        scale: multiplier of the variance.
        mode: which fan divides the variance.
        distribution: ``uniform`` on [-l, l] with l = sqrt(3 scale / n); ``truncated_normal`` with
            std sqrt(scale / n) / 0.8796 truncated at ±2 std (so that the variance is scale / n);
            ``untruncated_normal`` with std sqrt(scale / n).
        generator: random generator (default: torch's global one).

    Returns:
        ``tensor``.

    Raises:
        ValueError: if ``scale`` is not positive or ``mode``/``distribution`` is unknown.
    """
    if not scale > 0:
        raise ValueError(f"variance scaling needs a positive scale, got {scale}.")
    fan_in, fan_out = fans(tensor)
    if mode == "fan_in":
        n = fan_in
    elif mode == "fan_out":
        n = fan_out
    elif mode == "fan_avg":
        n = (fan_in + fan_out) / 2.0
    else:
        raise ValueError(f"unknown fan mode {mode!r}; choose fan_in, fan_out or fan_avg.")
    variance = scale / max(1.0, n)
    if distribution == "uniform":
        limit = math.sqrt(_UNIFORM_VARIANCE_FACTOR * variance)
        return torch.nn.init.uniform_(tensor, -limit, limit, generator=generator)
    if distribution == "truncated_normal":
        return truncated_normal_(tensor, math.sqrt(variance) / _TRUNCATED_UNIT_NORMAL_STD, generator)
    if distribution == "untruncated_normal":
        return torch.nn.init.normal_(tensor, 0.0, math.sqrt(variance), generator=generator)
    raise ValueError(
        f"unknown distribution {distribution!r}; choose uniform, truncated_normal or untruncated_normal."
    )
