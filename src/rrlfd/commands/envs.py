"""``rrlfd envs``: list the tasks with their observation and action spaces."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rrlfd.envs import TASKS
from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """List the tasks rrlfd knows, with their observation and action spaces."""

    build: bool = True
    """Build each env to print its exact spaces (about a second per task); `--no-build` lists the registry."""
    image_size: int = 64
    """Camera resolution used when building the envs."""


def run(args: Args) -> dict[str, Any]:
    """Print one block per task, then the JSON summary."""
    from rrlfd.envs import make_env

    tasks = {}
    for name, spec in TASKS.items():
        entry: dict[str, Any] = {
            "gym_id": spec.gym_id,
            "suite": spec.suite,
            "image_key": spec.image_key,
            "proprio_keys": list(spec.proprio_keys),
            "full_state_keys": list(spec.full_state_keys),
            "action_dim": spec.action_dim,
            "max_episode_steps": spec.max_episode_steps,
        }
        print(f"{name:<9} {spec.gym_id:<22} {spec.description}")
        if args.build:
            env = make_env(name, image_size=args.image_size)
            try:
                obs_space = {k: f"{v.dtype}{list(v.shape)}" for k, v in env.observation_space.spaces.items()}
                act = env.action_space
                entry["observation_space"] = obs_space
                entry["action_space"] = {"shape": list(act.shape), "low": act.low, "high": act.high}
                print("          observation: " + ", ".join(f"{k} {v}" for k, v in obs_space.items()))
                print(
                    f"          action: Box{list(act.shape)} low={act.low.tolist()} high={act.high.tolist()}"
                )
            finally:
                env.close()
        tasks[name] = entry
    summary = {"tasks": sorted(tasks), "details": tasks}
    print_json_line({"tasks": sorted(tasks)})
    return summary
