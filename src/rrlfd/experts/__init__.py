"""Experts that produce demonstrations: scripted UR5 controllers and state-based Adroit policies."""

from __future__ import annotations

from pathlib import Path

from rrlfd.envs import get_task
from rrlfd.envs.rollout import Policy
from rrlfd.errors import ConfigError
from rrlfd.experts.dapg import load_dapg_policy
from rrlfd.experts.loading import load_state_expert
from rrlfd.experts.state_policy import StateMLP, StatePolicy, save_state_policy


def make_expert(task: str, path: Path | None = None) -> Policy:
    """Build the expert of ``task``.

    Args:
        task: a task name (``pick``, ``door``, ...).
        path: for Adroit, the expert policy file (a DAPG/mjrl pickle or an rrlfd state-policy checkpoint);
            UR5 tasks use their scripted expert and take no path.

    Returns:
        A policy with ``reset(env)`` and ``act(obs)``.

    Raises:
        ConfigError: an Adroit task without ``path``, or a path given for a UR5 task.
    """
    spec = get_task(task)
    if spec.suite == "ur5":
        if path is not None:
            raise ConfigError(f"task {task!r} uses its scripted expert; drop `--expert {path}`.")
        from rrlfd.experts.scripted import make_scripted_expert

        return make_scripted_expert(spec.name)
    if path is None:
        raise ConfigError(
            f"task {task!r} needs an expert policy file; pass `--expert PATH` (for example a DAPG "
            f"`{spec.name}-v0.pickle`, or a state policy trained by rrlfd)."
        )
    return load_state_expert(Path(path), task=spec.name)


__all__ = [
    "StateMLP",
    "StatePolicy",
    "load_dapg_policy",
    "load_state_expert",
    "make_expert",
    "save_state_policy",
]
