"""Keras conventions of the original networks: the ``v1`` initializers and the BatchNorm settings.

docs/original.md §4.3 ("Init v1"): conv kernels are VarianceScaling(scale 2, fan_out, truncated normal), dense
kernels VarianceScaling(scale 1, fan_in, uniform) = U(±sqrt(3 / fan_in)), dense biases VarianceScaling(scale
1/3, uniform) applied to the bias vector itself (Keras takes fan_in = n_out for a 1-D shape) = U(±sqrt(1 /
n_out)). Conv biases (HandVilNet only; the ResNet's convs have none) start at zero (docs/original.md §4.7),
BatchNorm at γ = 1, β = 0.

BatchNorm (docs/original.md, pitfall 12): Keras' ``momentum=0.1`` means moving ← 0.1·moving + 0.9·batch,
which is PyTorch's ``momentum=0.9`` (PyTorch weights the *batch* statistic by ``momentum``), not PyTorch's
default 0.1; ε = 1e-5.
The residual agent's features depend on these moving statistics, so the value matters.

Shapes: conv weight [C_out, C_in, kH, kW], dense weight [F_out, F_in], bias [F_out].
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from rrlfd.nets.init import fans, variance_scaling_

BN_MOMENTUM = 0.9
"""PyTorch BatchNorm momentum equal to Keras' 0.1: running ← 0.1·running + 0.9·batch.

docs/original.md, pitfall 12.
"""
BN_EPS = 1e-5
"""BatchNorm epsilon of the original networks."""

CONV_KERNEL_SCALE = 2.0
"""VarianceScaling scale of the conv kernels (He init)."""
DENSE_KERNEL_SCALE = 1.0
"""VarianceScaling scale of the dense kernels."""
DENSE_BIAS_SCALE = 1.0 / 3.0
"""VarianceScaling scale of the dense biases."""


def conv_fan_out(weight: Tensor) -> int:
    """Return the Keras fan_out of a conv kernel: kernel height · width · output channels.

    Args:
        weight: [C_out, C_in, kH, kW] conv kernel.
    """
    return fans(weight)[1]


@torch.no_grad()
def conv_kernel_init_(weight: Tensor, scale: float = CONV_KERNEL_SCALE) -> Tensor:
    """Fill a conv kernel in place from VarianceScaling(scale, fan_out, truncated normal).

    The samples have std sqrt(scale / fan_out); the underlying normal is cut at two of its own stds.

    Args:
        weight: [C_out, C_in, kH, kW] conv kernel.
        scale: the variance scale.

    Returns:
        ``weight``.
    """
    return variance_scaling_(weight, scale=scale, mode="fan_out", distribution="truncated_normal")


@torch.no_grad()
def dense_kernel_init_(weight: Tensor, scale: float = DENSE_KERNEL_SCALE) -> Tensor:
    """Fill a dense kernel in place from VarianceScaling(scale, fan_in, uniform) = U(±sqrt(3·scale / fan_in)).

    Args:
        weight: [F_out, F_in] dense kernel (PyTorch layout; fan_in is the second axis).
        scale: the variance scale.

    Returns:
        ``weight``.
    """
    return variance_scaling_(weight, scale=scale, mode="fan_in", distribution="uniform")


@torch.no_grad()
def dense_bias_init_(bias: Tensor, scale: float = DENSE_BIAS_SCALE) -> Tensor:
    """Fill a dense bias in place from VarianceScaling(scale, uniform) on its own shape = U(±sqrt(1 / F_out)).

    Args:
        bias: [F_out] dense bias.
        scale: the variance scale.

    Returns:
        ``bias``.
    """
    # Keras gives a 1-D shape fan_in = fan_out = its length; an [F_out, 1] view has fan_out = F_out.
    variance_scaling_(bias.unsqueeze(1), scale=scale, mode="fan_out", distribution="uniform")
    return bias


def batch_norm_2d(num_features: int) -> nn.BatchNorm2d:
    """Build a BatchNorm2d with the original's Keras settings (``BN_MOMENTUM``, ``BN_EPS``).

    Args:
        num_features: the number of channels C.
    """
    return nn.BatchNorm2d(num_features, eps=BN_EPS, momentum=BN_MOMENTUM)


@torch.no_grad()
def init_v1_(module: nn.Module) -> nn.Module:
    """Apply the ``v1`` scheme to every conv, dense and BatchNorm layer inside ``module``, in place.

    Args:
        module: any module; its ``nn.Conv2d``, ``nn.Linear`` and ``nn.BatchNorm2d`` submodules are
            re-initialized, other parameters are left alone.

    Returns:
        ``module``.
    """
    for layer in module.modules():
        if isinstance(layer, nn.Conv2d):
            conv_kernel_init_(layer.weight)
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)
        elif isinstance(layer, nn.Linear):
            dense_kernel_init_(layer.weight)
            if layer.bias is not None:
                dense_bias_init_(layer.bias)
        elif isinstance(layer, nn.BatchNorm2d):
            layer.reset_parameters()  # γ = 1, β = 0, running mean 0 and variance 1
    return module
