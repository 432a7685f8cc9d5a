"""Network building blocks (no training logic): the BC encoders, MLPs and initializers."""

from rrlfd.nets.conv_init import BN_EPS, BN_MOMENTUM, batch_norm_2d, init_v1_
from rrlfd.nets.handvil import HandVilNet
from rrlfd.nets.init import variance_scaling_
from rrlfd.nets.mlp import MLP, LayerNormMLP
from rrlfd.nets.resnet import ResNet18Narrow

__all__ = [
    "BN_EPS",
    "BN_MOMENTUM",
    "MLP",
    "HandVilNet",
    "LayerNormMLP",
    "ResNet18Narrow",
    "batch_norm_2d",
    "init_v1_",
    "variance_scaling_",
]
