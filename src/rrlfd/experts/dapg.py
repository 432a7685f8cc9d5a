"""Loading DAPG / mjrl expert policy pickles (hand_dapg ``dapg/policies/{task}-v0.pickle``) safely.

The pickles hold an ``mjrl.policies.gaussian_mlp.MLP`` whose ``model`` is an
``mjrl.utils.fc_network.FCNetwork`` (Rajeswaran et al. 2018), saved with a 2018 PyTorch. They name
old-PyTorch internals (``torch.nn.backends.thnn._get_thnn_function_backend``,
``torch._C._VariableFunctions`` for the nonlinearity) that current torch lacks, and unpickling can run
arbitrary code. :class:`RestrictedUnpickler` therefore resolves only the globals listed in
``_ALLOWED_GLOBALS``: the mjrl and ``torch.nn`` classes become plain attribute holders, tensors are rebuilt
by torch's own helpers, embedded storages are read with ``torch.load(..., weights_only=True)``, and numpy
arrays by numpy's. Any other global raises :class:`~rrlfd.errors.DataError`, so a tampered file cannot run
code. Neither mjrl nor an old torch is needed.

The policy's mean action is ``out_scale * MLP((obs - in_shift) / (in_scale + 1e-8)) + out_shift`` with the
pickled nonlinearity (tanh) between the Linear layers and none after the last; :func:`load_dapg_policy`
returns it as a :class:`~rrlfd.experts.state_policy.StatePolicy` that reads ``full_state`` (the v1 state
observation, laid out as the v0 one the policies were trained on) and clips to [-1, 1].
"""

from __future__ import annotations

import importlib
import io
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rrlfd.errors import DataError
from rrlfd.experts.state_policy import StateMLP, StatePolicy
from rrlfd.safe_pickle import SafeUnpickler

_SCALE_EPS = 1e-8  # mjrl FCNetwork.forward: (x - in_shift) / (in_scale + 1e-8)
_NONLINEARITIES = ("tanh", "relu")  # names an mjrl FCNetwork may take from torch


class _Pickled:
    """An attribute holder standing in for a pickled class (its state becomes its ``__dict__``)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        del args, kwargs

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


class MjrlGaussianMLP(_Pickled):
    """Stands in for ``mjrl.policies.gaussian_mlp.MLP`` (attributes ``model``, ``log_std``, ...)."""


class MjrlFCNetwork(_Pickled):
    """Stands in for ``mjrl.utils.fc_network.FCNetwork`` (``fc_layers``, ``in_shift``, ...)."""


class TorchModuleList(_Pickled):
    """Stands in for ``torch.nn.ModuleList`` (its children are in ``_modules``)."""


class TorchLinear(_Pickled):
    """Stands in for ``torch.nn.Linear`` (``weight`` and ``bias`` are in ``_parameters``)."""


class _TorchFunctions:
    """Stands in for old torch's ``torch._C._VariableFunctions``; only its nonlinearities can be looked up."""


class Nonlinearity:
    """The activation an FCNetwork was pickled with, by name."""

    def __init__(self, name: str) -> None:
        self.name = name


_TORCH_FUNCTIONS = _TorchFunctions()


def _torch_function(obj: Any, name: str) -> Nonlinearity:
    """``builtins.getattr`` as the pickles use it: ``getattr(torch._C._VariableFunctions, "tanh")`` only."""
    if obj is not _TORCH_FUNCTIONS or name not in _NONLINEARITIES:
        raise DataError(
            f"refusing getattr({type(obj).__name__}, {name!r}) in a DAPG policy pickle; only the "
            f"nonlinearities {', '.join(_NONLINEARITIES)} of torch are allowed."
        )
    return Nonlinearity(name)


def _load_storage(data: bytes) -> Any:
    """``torch.storage._load_from_bytes`` without executing code: torch's weights-only loader."""
    return torch.load(io.BytesIO(data), weights_only=True)


def _no_backend(*args: Any) -> None:
    """``torch.nn.backends.thnn._get_thnn_function_backend``: old modules stored it; it is not needed."""
    del args


def _numpy_multiarray(name: str) -> Callable[..., Any]:
    module = "numpy._core.multiarray" if hasattr(np, "_core") else "numpy.core.multiarray"
    return getattr(importlib.import_module(module), name)


_ALLOWED_GLOBALS: dict[tuple[str, str], Any] = {
    ("mjrl.policies.gaussian_mlp", "MLP"): MjrlGaussianMLP,
    ("mjrl.utils.fc_network", "FCNetwork"): MjrlFCNetwork,
    ("torch.nn.modules.container", "ModuleList"): TorchModuleList,
    ("torch.nn.modules.linear", "Linear"): TorchLinear,
    ("torch.nn.backends.thnn", "_get_thnn_function_backend"): _no_backend,
    ("torch._C", "_VariableFunctions"): _TORCH_FUNCTIONS,
    ("builtins", "getattr"): _torch_function,
    ("torch._utils", "_rebuild_tensor_v2"): torch._utils._rebuild_tensor_v2,
    ("torch._utils", "_rebuild_parameter"): torch._utils._rebuild_parameter,
    ("torch.storage", "_load_from_bytes"): _load_storage,
    ("collections", "OrderedDict"): OrderedDict,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    **{
        (module, name): _numpy_multiarray(name)
        for module in ("numpy.core.multiarray", "numpy._core.multiarray")
        for name in ("_reconstruct", "scalar")
    },
}


class RestrictedUnpickler(SafeUnpickler):
    """A ``SafeUnpickler`` that resolves only the globals a DAPG/mjrl policy pickle needs."""

    kind = "DAPG policy"
    missing = "DAPG policy {path} does not exist; check the path."
    read_errors = (RuntimeError,)

    def find_class(self, module: str, name: str) -> Any:
        """Return the stand-in for ``module.name``, or refuse it."""
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise DataError(
                f"refusing to unpickle the global {module}.{name}: a DAPG policy pickle holds only mjrl, "
                "torch and numpy objects, so this file is not one (only load pickles you trust)."
            ) from None


def read_dapg_network(path: Path) -> StateMLP:
    """Read the mean network of a DAPG/mjrl Gaussian MLP policy pickle.

    Args:
        path: the ``.pickle`` file.

    Returns:
        The network, with mjrl's input and output normalization.

    Raises:
        MissingFileError: the file does not exist.
        DataError: the file is not such a pickle (or names a forbidden global).
    """
    path = Path(path)
    policy = RestrictedUnpickler.load_file(path)
    if not isinstance(policy, MjrlGaussianMLP) or not isinstance(
        getattr(policy, "model", None), MjrlFCNetwork
    ):
        raise DataError(f"{path} does not hold an mjrl Gaussian MLP policy; got {type(policy).__name__}.")
    return _network_from_fc(policy.model, path)


def load_dapg_policy(path: Path) -> StatePolicy:
    """Load a DAPG/mjrl policy pickle as a deterministic policy on ``full_state`` (mean action, clipped).

    Args:
        path: the ``.pickle`` file.

    Returns:
        The policy.

    Raises:
        MissingFileError: the file does not exist.
        DataError: the file is not a DAPG policy pickle.
    """
    return StatePolicy(read_dapg_network(path))


def _network_from_fc(fc: MjrlFCNetwork, path: Path) -> StateMLP:
    try:
        layers = list(fc._modules["fc_layers"]._modules.values())
        weights = [
            (layer._parameters["weight"].detach(), layer._parameters["bias"].detach()) for layer in layers
        ]
        nonlinearity = fc.nonlinearity
        transforms = [getattr(fc, name) for name in ("in_shift", "in_scale", "out_shift", "out_scale")]
    except (AttributeError, KeyError, TypeError) as err:
        raise DataError(f"{path}: the FCNetwork lacks {err}; it is not an mjrl policy network.") from err
    name = nonlinearity.name if isinstance(nonlinearity, Nonlinearity) else nonlinearity
    if name not in _NONLINEARITIES:
        raise DataError(
            f"{path}: unsupported nonlinearity {name!r}; expected one of {list(_NONLINEARITIES)}."
        )
    in_shift, in_scale, out_shift, out_scale = (torch.as_tensor(t, dtype=torch.float32) for t in transforms)
    sizes = [weights[0][0].shape[1]] + [w.shape[0] for w, _ in weights]
    try:
        network = StateMLP(
            sizes,
            [name] * (len(weights) - 1) + ["none"],
            obs_mean=in_shift,
            obs_std=in_scale + _SCALE_EPS,
            action_scale=out_scale,
            action_shift=out_shift,
        )
        with torch.no_grad():
            for linear, (weight, bias) in zip(network.linears, weights, strict=True):
                linear.weight.copy_(weight)
                linear.bias.copy_(bias)
    except (ValueError, RuntimeError) as err:
        raise DataError(f"{path}: inconsistent network sizes ({err}).") from err
    return network


__all__ = ["RestrictedUnpickler", "SafeUnpickler", "load_dapg_policy", "read_dapg_network"]
