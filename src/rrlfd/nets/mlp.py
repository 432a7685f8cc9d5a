"""Multi-layer perceptrons: a plain ``MLP`` and Acme's ``LayerNormMLP``.

Shapes: B batch (any number of leading dims), F input features.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from rrlfd.nets.init import variance_scaling_

Activation = Callable[[Tensor], Tensor]
WeightInit = Callable[[Tensor], Tensor]

ACME_MLP_INIT_SCALE = 0.333
"""Acme's LayerNormMLP weights: VarianceScaling(0.333, fan_out, uniform)."""
LAYER_NORM_EPS = 1e-5
"""Sonnet's LayerNorm epsilon."""


def acme_mlp_init_(weight: Tensor) -> Tensor:
    """Initialize a weight in place as Acme's LayerNormMLP does: VarianceScaling(0.333, fan_out, uniform).

    Args:
        weight: [out, in] weight.

    Returns:
        ``weight``.
    """
    return variance_scaling_(weight, ACME_MLP_INIT_SCALE, mode="fan_out", distribution="uniform")


def _check_sizes(input_dim: int, hidden_sizes: Sequence[int]) -> None:
    if input_dim < 1:
        raise ValueError(f"an MLP needs a positive input size, got {input_dim}.")
    if len(hidden_sizes) == 0 or any(size < 1 for size in hidden_sizes):
        raise ValueError(
            f"an MLP needs at least one layer and positive layer sizes, got {list(hidden_sizes)}."
        )


def _make_linear(in_dim: int, out_dim: int, w_init: WeightInit) -> nn.Linear:
    linear = nn.Linear(in_dim, out_dim)
    w_init(linear.weight)
    nn.init.zeros_(linear.bias)
    return linear


class MLP(nn.Module):
    """Linear layers with an activation between them (Sonnet's ``snt.nets.MLP``).

    Biases start at zero; weights use ``w_init`` (default: Acme's VarianceScaling(0.333, fan_out, uniform)).

    Args:
        input_dim: F, the size of the input's last axis.
        hidden_sizes: output size of each linear layer; the last one is the output size.
        activation: applied after every layer but the last (and after the last too if ``activate_final``).
        activate_final: also apply the activation to the output.
        w_init: in-place weight initializer applied to each [out, in] weight.
    """

    def __init__(
        self,
        input_dim: int,
        hidden_sizes: Sequence[int],
        activation: Activation = torch.nn.functional.elu,
        activate_final: bool = False,
        w_init: WeightInit = acme_mlp_init_,
    ) -> None:
        super().__init__()
        _check_sizes(input_dim, hidden_sizes)
        sizes = [input_dim, *hidden_sizes]
        self.layers = nn.ModuleList(
            _make_linear(i, o, w_init) for i, o in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.activation = activation
        self.activate_final = activate_final
        self.output_dim = sizes[-1]

    def forward(self, x: Tensor) -> Tensor:
        """Apply the layers.

        Args:
            x: [B, F] input.

        Returns:
            [B, hidden_sizes[-1]] output.
        """
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < last or self.activate_final:
                x = self.activation(x)
        return x


class LayerNormMLP(nn.Module):
    """Acme 0.2.x ``LayerNormMLP``: Linear → LayerNorm → tanh → MLP(ELU) over the remaining sizes.

    Every weight uses VarianceScaling(0.333, fan_out, uniform) and every bias starts at zero; the LayerNorm
    (over the feature axis, with scale and offset, eps 1e-5) starts as the identity. There is no activation
    after the last layer unless ``activate_final``.

    Args:
        input_dim: F, the size of the input's last axis.
        hidden_sizes: output size of each linear layer; the last one is the output size.
        activate_final: apply ELU to the output too (Acme's JAX networks do; the TF 0.2.x ones RRLfD used
            do not).
    """

    def __init__(self, input_dim: int, hidden_sizes: Sequence[int], activate_final: bool = False) -> None:
        super().__init__()
        _check_sizes(input_dim, hidden_sizes)
        self.input_layer = _make_linear(input_dim, hidden_sizes[0], acme_mlp_init_)
        self.norm = nn.LayerNorm(hidden_sizes[0], eps=LAYER_NORM_EPS)
        self.hidden: MLP | None = None
        if len(hidden_sizes) > 1:
            self.hidden = MLP(hidden_sizes[0], hidden_sizes[1:], activate_final=activate_final)
        self.output_dim = hidden_sizes[-1]

    def forward(self, x: Tensor) -> Tensor:
        """Apply the network.

        Args:
            x: [B, F] input.

        Returns:
            [B, hidden_sizes[-1]] output.
        """
        return self.forward_from_input_layer(self.input_layer(x))

    def forward_from_input_layer(self, h: Tensor) -> Tensor:
        """Apply everything after the first linear layer (lets a caller compute that layer in parts).

        Args:
            h: [B, hidden_sizes[0]] output of ``input_layer``.

        Returns:
            [B, hidden_sizes[-1]] output.
        """
        h = torch.tanh(self.norm(h))
        return h if self.hidden is None else self.hidden(h)
