"""``rrlfd rollout``: run a policy (an expert, a BC or residual run) for some episodes and report success."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rrlfd.utils import print_json_line


@dataclass(frozen=True)
class Args:
    """Run a policy for some episodes in one process and report success rate, episode length and speed."""

    task: str | None = None
    """Task name (see `rrlfd envs`); optional when `--policy` is a run directory."""
    policy: str = "expert"
    """`expert` (the task's scripted expert, or `--expert PATH` for Adroit) or a run directory."""
    expert: Path | None = None
    """Expert policy file for Adroit tasks (a DAPG pickle or an rrlfd state policy)."""
    episodes: int = 10
    """Number of episodes (seeds `seed` ... `seed + episodes - 1`)."""
    seed: int = 0
    """First reset seed."""
    image_size: int | None = None
    """Camera resolution (default: the task's, or the run's)."""
    video: Path | None = None
    """Write an MP4 of the first `video-episodes` episodes here."""
    video_episodes: int = 1
    """How many episodes go into the video."""


def run(args: Args) -> dict[str, Any]:
    """Run the episodes and print the summary line."""
    from tqdm import tqdm

    from rrlfd.envs import make_env, run_episode
    from rrlfd.errors import ConfigError
    from rrlfd.eval.video import write_video
    from rrlfd.policies import resolve_policy

    if args.episodes < 1:
        raise ConfigError(f"`--episodes` must be at least 1; got {args.episodes}.")
    task, policy_factory, env_kwargs = resolve_policy(args.policy, args.task, args.expert)
    if args.image_size is not None:
        env_kwargs["image_size"] = args.image_size
    if args.video is not None:
        env_kwargs["render_mode"] = "rgb_array"
    env = make_env(task, **env_kwargs)
    policy = policy_factory()
    results, frames = [], []
    start = time.perf_counter()
    try:
        for e in tqdm(range(args.episodes), desc=f"rollout {task}", unit="ep", leave=False):
            film = args.video is not None and e < args.video_episodes
            result = run_episode(env, policy, args.seed + e, record_frames=film)
            frames += result.frames
            results.append(result)
    finally:
        env.close()
    seconds = time.perf_counter() - start
    steps = sum(r.length for r in results)
    summary = {
        "task": task,
        "policy": args.policy,
        "episodes": len(results),
        "success_rate": float(np.mean([r.success for r in results])),
        "mean_length": float(np.mean([r.length for r in results])),
        "steps_per_s": round(steps / seconds, 1),
    }
    if args.video is not None:
        summary["video"] = str(write_video(args.video, frames))
    print_json_line(summary)
    return summary
