"""Turning a `--policy` argument (``expert`` or a run directory) into a policy factory and its env settings.

A run directory written by ``rrlfd train-bc`` or ``rrlfd train-residual`` holds ``run.json``:
``{"kind": "bc" | "residual", "task": ..., "env": {make_env keyword arguments}}``; the loaders of each kind
live with the code that trains it (``rrlfd.bc.policy``, ``rrlfd.rl.residual``) and are imported lazily.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

from rrlfd.envs import Policy, get_task
from rrlfd.errors import ConfigError, DataError, MissingFileError
from rrlfd.eval.protocol import PolicyFactory

RUN_FILE = "run.json"

_LOADERS = {
    "bc": "rrlfd.bc.policy:load_bc_policy",
    "residual": "rrlfd.rl.residual:load_residual_policy",
}


def read_run_info(run_dir: Path) -> dict[str, Any]:
    """Read ``run.json`` of a training run.

    Raises:
        MissingFileError: the directory or its ``run.json`` does not exist.
        DataError: ``run.json`` is not valid or names an unknown kind.
    """
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        raise MissingFileError(
            f"no training run at {run_dir} (missing {RUN_FILE}); pass a directory written by "
            "`rrlfd train-bc` or `rrlfd train-residual`, or `--policy expert`."
        )
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DataError(f"{path} is not valid JSON ({err}); the run directory is damaged.") from err
    if info.get("kind") not in _LOADERS:
        raise DataError(f"{path}: unknown run kind {info.get('kind')!r}; expected one of {sorted(_LOADERS)}.")
    return info


def load_run_policy(run_dir: Path, device: str = "cpu") -> Policy:
    """Load the deterministic policy of a BC or residual run (what ``rrlfd eval`` evaluates)."""
    import importlib

    info = read_run_info(run_dir)
    module_name, fn_name = _LOADERS[info["kind"]].split(":")
    loader = getattr(importlib.import_module(module_name), fn_name)
    return loader(Path(run_dir), device=device)


def resolve_policy(
    policy: str, task: str | None, expert: Path | None = None
) -> tuple[str, PolicyFactory, dict[str, Any]]:
    """Resolve a `--policy` argument.

    Args:
        policy: ``"expert"`` or the path of a run directory.
        task: the task (required for ``expert``; checked against the run's task otherwise).
        expert: the expert policy file (Adroit experts).

    Returns:
        (task, a picklable policy factory, the env keyword arguments the policy needs).
    """
    if policy == "expert":
        if task is None:
            raise ConfigError("`--policy expert` needs `--task`.")
        from rrlfd.experts import make_expert

        spec = get_task(task)
        make_expert(spec.name, expert)  # fail early (missing file, wrong task) before starting workers
        return spec.name, functools.partial(make_expert, spec.name, expert), {}
    run_dir = Path(policy)
    info = read_run_info(run_dir)
    run_task = info["task"]
    if task is not None and get_task(task).name != run_task:
        raise ConfigError(
            f"run {run_dir} was trained on task {run_task!r}, not {task!r}; drop `--task` or fix it."
        )
    return run_task, functools.partial(load_run_policy, run_dir), dict(info.get("env", {}))
