"""An Adroit expert from a file of either kind: a DAPG/mjrl pickle or an rrlfd state-policy checkpoint."""

from __future__ import annotations

from pathlib import Path

from rrlfd import keys as rk
from rrlfd.envs import Policy, get_task
from rrlfd.errors import DataError, MissingFileError
from rrlfd.experts.dapg import read_dapg_network
from rrlfd.experts.state_policy import (
    CHECKPOINT_SUFFIXES,
    DAPG_SUFFIXES,
    StatePolicy,
    check_sizes,
    load_state_policy,
)


def load_state_expert(path: Path, task: str) -> Policy:
    """Load a state-based expert for an Adroit ``task``: a DAPG pickle or an rrlfd state-policy checkpoint.

    Args:
        path: a ``.pickle``/``.pkl`` DAPG/mjrl policy, or an rrlfd checkpoint (``NAME.safetensors``,
            ``NAME.json`` or ``NAME``).
        task: the task the expert will act in.

    Returns:
        A deterministic policy reading ``full_state``.

    Raises:
        MissingFileError: the file does not exist.
        DataError: the file is not a policy, or it does not fit ``task``.
    """
    path = Path(path)
    if path.suffix in DAPG_SUFFIXES:
        if not path.is_file():
            raise MissingFileError(f"expert policy {path} does not exist; check `--expert`.")
        network = read_dapg_network(path)
        check_sizes(network.layer_sizes, get_task(task).name, rk.FULL_STATE, path)
        return StatePolicy(network)
    if path.suffix in CHECKPOINT_SUFFIXES or path.with_suffix(".json").is_file():
        return load_state_policy(path, task)
    if not path.exists():
        raise MissingFileError(f"expert policy {path} does not exist; check `--expert`.")
    raise DataError(
        f"cannot tell what kind of policy {path} is; pass a DAPG `.pickle` or an rrlfd state policy "
        "(`NAME.safetensors` with `NAME.json`)."
    )
